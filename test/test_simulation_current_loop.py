"""The simulated driver's current loop at the edge of its supply: direct current steps on the
flywheel bench of the motor test (seed 5.5.1) run up to the back-EMF-limited terminal speed and
reverse there, with and without the d-q decoupling feedforward, without tripping OVER_CURRENT;
a genuinely broken loop still trips. Then the loop's pieces on their own: the q target held to
what the supply drives, and an anti-windup that cannot run away.

Before the fix the loop gave the d voltage priority in the supply clamp and fed the decoupling
forward from the measured q current: at terminal speed a dip of i_q raised -w_e L i_q, d took
the whole supply, q was left nothing against the back-EMF and i_q fell further, until the
winding rang into the trip (within 80 ms of a 2.5 A step with decoupling on). The integrators'
back-calculation, in full every tick, had meanwhile settled on minus the proportional term
(-50 V) and slammed the voltage the other way whenever the error moved."""
import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine
from model_fitting.flywheel_bench import flywheel_bench
from motor_driver_bridge.protocol import Fault, State
from motor_driver_bridge.simulation import MachineSimulator
from motor_driver_bridge.simulation import firmware as fw

PRINTER = load_machine("corexy_printer")
LIMIT = float(PRINTER.motors.current_limit_a[0])
TRIP = fw.OVER_CURRENT_RATIO * LIMIT
TRUE_NO_LOAD = float(PRINTER.true_motors.supply_voltage_v[0] / PRINTER.true_motors.ke_v_s_per_rad[0])


def bench(inertia: float, **changes) -> MachineSimulator:
    sim = MachineSimulator(flywheel_bench(PRINTER, "a", inertia))
    if changes:
        sim.configure("a", **changes)
    sim.enable("a")
    sim.advance(0.05)
    return sim


def step(sim: MachineSimulator, iq: float, seconds: float):
    """CURRENT iq for seconds; (telemetry records of driver a, its true speed at the end)."""
    sim.command_current("a", iq, seconds + 0.1)
    records = sim.advance(seconds).records(0)
    return records, float(sim.truth()["actuator_speed"][0])


def peak_current(records) -> float:
    return float(np.max(np.hypot(records["cur_d"], records["cur_q"])))


# (flywheel kg m^2, level A, reversed level A, decoupling): the reported trip at the terminal
# speed (decoupling on), and reversals that tripped with decoupling off
CASES = [(2e-5, 2.5, -2.5, True), (5e-5, 2.5, -1.25, False), (5e-5, 1.5, -0.75, False), (2e-5, 2.5, -2.5, False)]


@pytest.mark.parametrize("inertia, level, reverse, decoupling", CASES)
def test_a_flywheel_runs_up_to_its_terminal_speed_and_reverses_there_without_a_trip(inertia, level, reverse,
                                                                                    decoupling):
    sim = bench(inertia, decoupling=decoupling)
    up, speed = step(sim, level, 0.5)
    assert sim.state_of("a") == State.CURRENT and sim.faults_of("a") == Fault(0)
    # back-EMF-limited: the firmware's nominal ke (8% high) and its 5% voltage headroom stop
    # the rotor some 13% short of the true no-load speed
    assert 0.8 * TRUE_NO_LOAD < speed < TRUE_NO_LOAD
    settled = up[-200:]
    assert np.ptp(settled["obsv_velocity"]) < 0.03 * speed            # terminal: steady
    assert np.sqrt(np.mean(settled["cur_d"] ** 2)) < 0.1               # d held at 0
    assert np.all(np.hypot(settled["vcc_d"], settled["vcc_q"]) <= settled["vcc_rails"] * (1 + 1e-9))
    down, speed = step(sim, reverse, 0.6)
    assert sim.state_of("a") == State.CURRENT and sim.faults_of("a") == Fault(0)
    assert -TRUE_NO_LOAD < speed < -0.8 * TRUE_NO_LOAD
    assert max(peak_current(up), peak_current(down)) < LIMIT + 0.15 < TRIP   # the limit, plus sensor noise


def test_a_loop_that_loses_the_current_still_trips_over_current():
    """A current sense wired backwards (the same as negative PI gains): the loop pushes the
    current away from its target, up to the H-bridge's limit, and the trip disables the
    driver at once."""
    kp, ki = driver_config().current_kp, driver_config().current_ki
    sim = MachineSimulator(flywheel_bench(PRINTER, "a", 2e-5))
    sim.configure("a", current_kp=-float(kp[0]), current_ki=-float(ki[0]))
    sim.enable("a")                                   # holding still is enough
    records = sim.advance(0.02).records(0)
    assert sim.state_of("a") == State.DISABLED and sim.faults_of("a") == Fault.OVER_CURRENT
    assert peak_current(records) > TRIP


def test_the_over_current_trip_sits_above_the_limit_and_below_the_bridge():
    settings = fw.default_settings(plant_from_machine(PRINTER), 40.0, 1000.0, 1000)
    assert all(s.over_current_a == pytest.approx(1.25 * s.current_limit_a) for s in settings)
    assert MachineSimulator(PRINTER).options.bridge_limit_ratio > fw.OVER_CURRENT_RATIO


def driver_config() -> fw.FirmwareConfig:
    nominal = PRINTER.motors
    settings = fw.DriverSettings(resistance_ohm=float(nominal.resistance_ohm[0]),
                                 inductance_h=float(nominal.inductance_h[0]),
                                 ke_v_s_per_rad=float(nominal.ke_v_s_per_rad[0]), pole_pairs=50)
    return fw.firmware_config([settings], 1e-3)


def test_the_q_target_is_held_to_what_the_supply_can_drive_and_the_feedforward_follows_it():
    config = driver_config()
    supply = np.array([24.0])
    at_rest, _, _ = fw.current_references(config, np.zeros(1), np.array([2.5]), np.zeros(1), supply)
    assert float(at_rest[0]) == pytest.approx(2.5)
    target, feed_d, feed_q = fw.current_references(config, np.zeros(1), np.array([2.5]), np.array([100.0]), supply)
    assert 0.2 < float(target[0]) < 1.5
    reactance = 50 * 100.0 * 0.003
    assert float(feed_d[0]) == pytest.approx(-reactance * float(target[0]))
    assert float(feed_q[0]) == pytest.approx(0.17 * 100.0)
    # the steady voltage of the held target is 95% of the supply
    v_d, v_q = -reactance * float(target[0]), 1.5 * float(target[0]) + 0.17 * 100.0   # i_d = 0
    assert np.hypot(v_d, v_q) == pytest.approx(fw.VOLTAGE_HEADROOM * 24.0, rel=1e-6)
    braking, _, _ = fw.current_references(config, np.zeros(1), np.array([-2.5]), np.array([100.0]), supply)
    assert -2.5 < float(braking[0]) < -0.5


def test_a_saturated_loop_cannot_wind_up_and_lets_go_at_once():
    """Asked for a current the supply cannot drive (a q feedforward beyond the supply), the
    voltage stays on the supply circle and the integrators on it less the feedforward, within
    the supply. Once the error is gone the loop writes the voltage it wrote last (bumpless;
    a back-calculation in full every tick had settled the q integrator on -kp e: -53 V here,
    which then wrote -23 V), and less as soon as the current overshoots."""
    config = driver_config()
    one = np.ones(1)
    plan = fw.TickPlan(target_d=0 * one, target_q=2.5 * one, held_q=2.5 * one, bridges_on=one, open_loop=0 * one, open_d=0 * one,
                       open_q=0 * one, feed_d=-5.0 * one, feed_q=30.0 * one, brake_on=0 * one,
                       brake_angle=0 * one)
    integral_d = integral_q = 0 * one
    for _ in range(500):
        v_d, v_q, integral_d, integral_q = fw.current_loop(config, plan, 0 * one, 0 * one, integral_d, integral_q,
                                                           24.0, one, 1e-4)
        assert float(np.hypot(v_d, v_q)[0]) <= 24.0 * (1 + 1e-6)   # float32
        assert abs(float(integral_d[0])) <= 24.0 and abs(float(integral_q[0])) <= 24.0
    assert float(v_q[0]) > 23.0                       # the q error has the voltage, d has its share
    assert float(integral_q[0]) == pytest.approx(float(v_q[0]) - 30.0, abs=0.5)
    released = plan._replace(target_q=0 * one, held_q=0 * one)
    held_d, held_q, _, _ = fw.current_loop(config, released, 0 * one, 0 * one, integral_d, integral_q, 24.0, one, 1e-4)
    assert float(held_q[0]) == pytest.approx(float(v_q[0]), abs=0.5)
    assert float(held_d[0]) == pytest.approx(float(v_d[0]), abs=0.5)
    _, lower_q, _, _ = fw.current_loop(config, released, 0 * one, 0.1 * one, integral_d, integral_q, 24.0, one, 1e-4)
    assert 0.0 < float(lower_q[0]) < 24.0 * 0.95
