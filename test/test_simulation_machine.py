"""The whole simulated machine against closed forms: free-motor speed under constant current,
the winding's L/R step, the designed current-loop bandwidth, energy balance, the encoder's
quantisation, the observer, CoreXY coupling and tracking, and the driver state machine
(watchdog, setpoint gap, over-current, bridge limit, HALT). Every simulator here shares one
compilation of the chunk loop (same machine shapes, same static options)."""
import math

import jax
import numpy as np
import pytest

from machine_models.config import load_machine, machine_from_parameters
from motor_driver_bridge import protocol
from motor_driver_bridge.protocol import Fault, State
from motor_driver_bridge.simulation import MachineSimulator, SimulationOptions, streams
from motor_driver_bridge.simulation import encoder as enc

COUNT = 2 * math.pi / 16384
QUIET = {"current_noise_a": 0.0, "encoder_error_deg": (0.0, 0.0)}


@pytest.fixture(scope="module")
def printer():
    return load_machine("corexy_printer")


@pytest.fixture(scope="module")
def bare_extruder(printer):
    """The printer with no Coulomb friction on the extruder motor (E has no axis load): a free
    motor with viscous damping only, where w = kt I / kd holds exactly."""
    parameters = dict(printer.parameters)
    parameters["machine.true_motors.coulomb_friction_nm"] = [0.004, 0.004, 0.004, 0.0]
    return machine_from_parameters(parameters)


def simulator(machine, **options):
    return MachineSimulator(machine, SimulationOptions(**options))


def stream_axes(sim, machine, points, speed=0.2, accel=3.0, dwell=0.05):
    """Enable every driver and stream rest-to-rest moves through points; returns the stream."""
    axes = streams.axis_moves(np.asarray(points, dtype=float), speed, accel, sim.period_s, dwell)
    actuators = streams.actuator_stream(machine, axes)
    for driver in range(sim.n_drivers):
        sim.enable(driver)
    for driver in range(sim.n_drivers):
        sim.push_setpoints(driver, 0, actuators.positions[:, driver], actuators.velocities[:, driver],
                           actuators.accelerations[:, driver], end_of_stream=True)
    return axes


@pytest.fixture(scope="module")
def square_run(printer):
    """A 50 x 40 mm triangle at 0.2 m/s and 3 m/s^2 on the CoreXY, with its telemetry and truth
    and the energy ledger on (the one compilation of its own in this module)."""
    sim = simulator(printer, energy_ledger=True)
    axes = stream_axes(sim, printer, [[0, 0, 0, 0], [0.05, 0, 0, 0], [0.05, 0.04, 0, 0], [0, 0, 0, 0]])
    energy_before = sim.truth()
    telemetry, truth = sim.advance_with_truth(len(axes.positions) * sim.period_s + 0.05)
    return sim, telemetry, truth, energy_before


def test_a_free_motor_under_constant_current_settles_at_kt_i_over_kd(bare_extruder):
    sim = simulator(bare_extruder, **QUIET)
    motors = bare_extruder.true_motors
    # the firmware's back-EMF feedforward with the true ke: a nominal ke leaves the current PI a
    # ramp to chase while the rotor accelerates (the current runs ~4 % high meanwhile)
    sim.configure("e", ke_v_s_per_rad=float(motors.ke_v_s_per_rad[3]))
    sim.enable("e")
    sim.command_current("e", 0.02, 1.5)
    telemetry, truth = sim.advance_with_truth(1.2)
    kt, kd, inertia = motors.kt_nm_per_a[3], motors.kd_nm_s_per_rad[3], motors.rotor_inertia_kg_m2[3]
    # steady state, averaged over 0.5 s: kd <w> = kt <i> - J (w_end - w_start) / T (the torque
    # ripples with the quantised commutation; the mean law is exact)
    window = slice(-501, None)
    torque_current = np.mean(truth.current_q_mean[window, 3][:-1])
    speed = truth.actuator_speed[window, 3]
    settling = inertia * (speed[-1] - speed[0]) / (500 * sim.period_s)
    assert np.mean((speed[:-1] + speed[1:]) / 2) == pytest.approx((kt * torque_current - settling) / kd, rel=2e-4)
    assert np.mean(telemetry.obsv_velocity[window, 3]) == pytest.approx(kt * torque_current / kd, rel=2e-3)
    # the sampled current is regulated to 20 mA; over each tick the stator-fixed PWM voltage lets
    # the rotating current sag (0.3 rad electrical per tick at 62 rad/s): the torque's is lower
    assert np.mean(telemetry.cur_q[window, 3]) == pytest.approx(0.02, rel=1e-2)
    assert torque_current == pytest.approx(0.02, rel=2e-2)
    # w(t) = w_ss (1 - exp(-t kd / J)): one time constant J / kd reaches 63 %
    tau = inertia / kd
    tick = round(tau / sim.period_s)
    expected = kt * torque_current / kd * (1 - math.exp(-tick * sim.period_s / tau))
    assert truth.actuator_speed[tick, 3] == pytest.approx(expected, rel=1e-2)


def test_a_d_axis_voltage_step_rises_with_the_winding_time_constant(printer):
    sim = simulator(printer, **QUIET)
    sim.command_voltage("e", 3.0, 0.0, 0.02)
    telemetry, truth = sim.advance_with_truth(0.012)
    r, l = printer.true_motors.resistance_ohm[3], printer.true_motors.inductance_h[3]
    t = np.arange(12) * sim.period_s
    expected = 3.0 / r * (1 - np.exp(-t * r / l))
    np.testing.assert_allclose(truth.current_d[:, 3], expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(telemetry.cur_d[:, 3], expected, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(truth.actuator_speed[:, 3])) == 0.0   # d-axis current makes no torque


def test_the_closed_current_loop_rises_at_its_designed_bandwidth(printer):
    sim = simulator(printer, **QUIET)
    sim.configure("e", current_bandwidth_hz=100.0)
    sim.enable("e")
    sim.command_current("e", 0.0, 0.05, id=1.0)
    telemetry = sim.advance(0.02)
    t = np.arange(20) * sim.period_s
    # kp = wc L, ki = wc R with the nominal R, L: first order at wc, within the 5 % R error
    np.testing.assert_allclose(telemetry.cur_d[:, 3], 1 - np.exp(-2 * np.pi * 100.0 * t), atol=0.03)


def test_energy_is_conserved_over_a_move(square_run):
    sim, _, _, before = square_run
    after = sim.truth()
    supplied = np.sum(after["energy_supplied"] - before["energy_supplied"])
    spent = (np.sum(after["energy_copper"] - before["energy_copper"])
             + after["energy_friction"] - before["energy_friction"]
             + after["energy_kinetic"] - before["energy_kinetic"]
             + after["energy_potential"] - before["energy_potential"]
             + after["energy_magnetic"] - before["energy_magnetic"])
    assert supplied > 1.0
    assert spent == pytest.approx(supplied, rel=2e-3)


def test_encoder_readings_are_counts_of_the_calibrated_angle(square_run):
    sim, telemetry, truth, _ = square_run
    with jax.enable_x64(True):
        error = np.stack([np.asarray(enc.calibration_error(sim.encoder, row)) for row in truth.actuator_angle[::7]])
    raw = telemetry.encoder_raw[::7].astype(float)
    reading = np.mod(truth.actuator_angle[::7] + error, 2 * np.pi)
    offset = np.mod(raw * COUNT - reading + np.pi, 2 * np.pi) - np.pi
    assert np.max(np.abs(offset)) <= COUNT / 2 + 1e-9
    assert np.max(np.abs(error)) > 5 * COUNT    # the calibration error is really there


def test_the_observer_stays_within_counts_in_steady_motion(bare_extruder):
    sim = simulator(bare_extruder)
    sim.enable("e")
    sim.command_current("e", 0.02, 1.5)
    telemetry, truth = sim.advance_with_truth(1.0)
    steady = slice(600, None)
    error = telemetry.obsv_position[steady, 3] - truth.actuator_angle[steady, 3]
    amplitude = np.sum(np.radians(SimulationOptions().encoder_error_deg))
    assert np.max(np.abs(error)) <= amplitude + 2 * COUNT
    assert np.max(np.abs(error)) > COUNT      # it does see the calibration error


def test_cur_q_avg_is_the_tick_mean_current_that_made_the_torque(square_run):
    """cur_q_avg (protocol 1.3) follows the q current averaged over the tick that starts at the
    sample (the truth's current_q_mean) to within the sensor noise averaged over the tick's
    readings; the single reading cur_q at the tick's start does not (the position loop has just
    moved the current target)."""
    _, telemetry, truth, _ = square_run
    moving = np.abs(truth.actuator_speed[:, :2]) > 1.0
    averaged = telemetry.cur_q_avg[:, :2][moving] - truth.current_q_mean[:, :2][moving]
    single = telemetry.cur_q[:, :2][moving] - truth.current_q_mean[:, :2][moving]
    rms = lambda x: float(np.sqrt(np.mean(x * x)))
    assert rms(averaged) < 0.01 and rms(averaged) < 0.5 * rms(single)


def test_a_smooth_move_is_tracked_within_tens_of_microns(square_run, printer):
    _, telemetry, truth, _ = square_run
    belt_m_per_rad = 1.0 / abs(printer.rads_per_m[0])
    error_m = np.abs(telemetry.maxl_position[:, :2] - truth.actuator_angle[:, :2]) * belt_m_per_rad
    print(f"CoreXY tracking, 0.2 m/s, 3 m/s^2: max {error_m.max() * 1e6:.1f} um, "
          f"rms {np.sqrt(np.mean(error_m ** 2)) * 1e6:.1f} um of belt")
    assert error_m.max() < 40e-6
    np.testing.assert_allclose(truth.axis_position[-1, :2], [0.0, 0.0], atol=5e-6)


def test_a_pure_x_move_turns_a_and_b_together(printer):
    sim = simulator(printer)
    axes = stream_axes(sim, printer, [[0, 0, 0, 0], [0.04, 0, 0, 0]])
    _, truth = sim.advance_with_truth(len(axes.positions) * sim.period_s + 0.05)
    turned = truth.actuator_angle[-1] - truth.actuator_angle[0]
    assert turned[0] == pytest.approx(printer.rads_per_m[0] * 0.04, rel=2e-3)
    assert turned[1] == pytest.approx(turned[0], rel=2e-3)
    assert np.max(np.abs(truth.axis_position[:, 1])) < 20e-6


def states_after(sim, driver, *durations):
    """(state, faults) of driver after advancing by each duration in turn."""
    seen = []
    for duration in durations:
        sim.advance(duration)
        seen.append((sim.state_of(driver), sim.faults_of(driver)))
    return seen


def test_the_watchdog_holds_then_disables(printer):
    sim = simulator(printer)
    sim.configure("e", watchdog_timeout_ms=20, hold_time_ms=30)
    sim.enable("e")
    assert states_after(sim, "e", 0.019, 0.002, 0.03) == [
        (State.IDLE, Fault(0)), (State.HOLDING, Fault.WATCHDOG_TIMEOUT), (State.DISABLED, Fault.WATCHDOG_TIMEOUT)]


def test_heartbeats_keep_the_watchdog_quiet(printer):
    sim = simulator(printer)
    sim.configure("e", watchdog_timeout_ms=20)
    sim.enable("e")
    for _ in range(10):
        sim.advance(0.01)
        sim.heartbeat("e")
    assert sim.state_of("e") == State.IDLE and not sim.faults_of("e")


def silenced_mid_move(printer, fault_line: bool):
    """A diagonal move (a and b at different speeds) whose b driver loses its host 0.1 s in
    (its watchdog: 20 ms) while the others keep theirs: (truth, the move's start and end)."""
    sim = simulator(printer, **QUIET)
    for driver in range(sim.n_drivers):
        sim.configure(driver, watchdog_timeout_ms=20, fault_line=fault_line)
    start, end = np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.06, 0.03, 0.0, 0.0])
    axes = stream_axes(sim, printer, [start, end])
    truths = []
    for step in range(round(len(axes.positions) * sim.period_s / 0.005)):
        for driver in range(sim.n_drivers):
            if driver != 1 or step * 0.005 < 0.1:
                sim.heartbeat(driver)
        truths.append(sim.advance_with_truth(0.005)[1])
    return sim, truths, start, end


def off_the_line_mm(truths, start, end) -> float:
    xy = np.concatenate([t.axis_position[:, :2] for t in truths])
    direction = (end - start)[:2] / np.linalg.norm((end - start)[:2])
    relative = xy - start[:2]
    return float(np.max(np.abs(relative[:, 0] * direction[1] - relative[:, 1] * direction[0]))) * 1e3


def test_a_driver_that_stops_by_itself_stops_the_others_over_the_fault_line(printer):
    """Protocol 1.4: b's host falls silent mid-move and b holds after its watchdog; over the
    fault line a, z and e hold within a tick, so the tool stays on its line. Unwired, a runs
    its stream on while b stands, and the CoreXY tool leaves the line by millimetres."""
    sim, truths, start, end = silenced_mid_move(printer, fault_line=True)
    assert sim.faults_of("b") & Fault.WATCHDOG_TIMEOUT
    assert sim.faults_of("a") == Fault.FAULT_LINE   # held, then disabled after its hold time
    wired = off_the_line_mm(truths, start, end)
    _, truths, _, _ = silenced_mid_move(printer, fault_line=False)
    unwired = off_the_line_mm(truths, start, end)
    print(f"off the line: {wired:.3f} mm wired, {unwired:.1f} mm unwired")
    assert wired <= 0.5 and unwired > 5.0, (wired, unwired)


def test_a_driver_at_rest_ignores_the_fault_line(printer):
    """Cleared and enabled while another driver is still faulted, a driver holds still without
    a fault; it holds on the line only once it moves."""
    sim = simulator(printer, **QUIET)
    for driver in range(sim.n_drivers):
        sim.configure(driver, watchdog_timeout_ms=20, fault_line=True)
        sim.enable(driver)
    for _ in range(10):               # b's host is silent: WATCHDOG_TIMEOUT, the line pulled
        for driver in (0, 2, 3):
            sim.heartbeat(driver)
        sim.advance(0.005)
    assert sim.faults_of("b") & Fault.WATCHDOG_TIMEOUT and not sim.faults_of("a")
    assert sim.state_of("a") == State.IDLE
    here = sim.truth()["actuator_angle"][0]
    sim.push_setpoints("a", 0, here + np.linspace(0.0, 0.5, 50), np.full(50, 10.0), np.zeros(50))
    sim.heartbeat(0)
    sim.advance(0.01)
    assert sim.faults_of("a") == Fault.FAULT_LINE and sim.state_of("a") == State.HOLDING


def test_a_starved_stream_is_a_setpoint_gap(printer):
    sim = simulator(printer)
    sim.configure("e", hold_time_ms=20)
    sim.enable("e")
    start = sim.truth()["actuator_angle"][3]
    sim.push_setpoints("e", 0, np.full(30, start), np.zeros(30), np.zeros(30))
    assert states_after(sim, "e", 0.02, 0.015, 0.025) == [
        (State.STREAMING, Fault(0)), (State.HOLDING, Fault.SETPOINT_GAP), (State.DISABLED, Fault.SETPOINT_GAP)]


def test_a_stream_ending_between_ticks_ends_cleanly_however_chunked(printer):
    """The final sample falls between two ticks: the tick after it executes it, also when a
    chunk ends just before that tick; then the stream is gone and a new one may start."""
    sim = simulator(printer)
    sim.enable("e")
    start = sim.truth()["actuator_angle"][3]
    sim.push_setpoints("e", 0, np.full(20, start), np.zeros(20), np.zeros(20),
                       start_time_us=sim.time_us + 1500, end_of_stream=True)
    final_us = sim.time_us + 1500 + 19 * 1000
    sim.advance(ticks=(final_us - sim.time_us) // sim.options.period_us + 1)   # up to the tick before it
    assert sim.state_of("e") == State.STREAMING
    sim.advance(ticks=3)
    assert sim.state_of("e") == State.IDLE and not sim.faults_of("e")
    assert sim.push_setpoints("e", 0, np.full(5, start), np.zeros(5), np.zeros(5), end_of_stream=True) == 5


def test_over_current_disables_at_once(printer):
    sim = simulator(printer)
    sim.configure("e", over_current_a=0.5)
    sim.enable("e")
    sim.command_current("e", 1.0, 0.1)
    _, truth = sim.advance_with_truth(0.005)
    assert sim.state_of("e") == State.DISABLED and sim.faults_of("e") == Fault.OVER_CURRENT
    assert truth.current_q[-1, 3] == 0.0
    with pytest.raises(ValueError, match="faults latched"):
        sim.enable("e")
    sim.clear_faults("e")
    sim.enable("e")
    assert sim.state_of("e") == State.IDLE


def test_the_bridge_holds_the_current_at_its_limit(printer):
    sim = simulator(printer, **QUIET)
    sim.configure("e", over_current_a=0.0)
    sim.command_voltage("e", 20.0, 0.0, 0.02)
    _, truth = sim.advance_with_truth(0.02)
    limit = 1.3 * printer.true_motors.current_limit_a[3]
    magnitude = np.hypot(truth.current_d[:, 3], truth.current_q[:, 3])
    assert magnitude.max() == pytest.approx(limit, rel=1e-9)
    assert magnitude[-1] == pytest.approx(limit, rel=1e-9)


def test_halt_ramps_the_target_down_and_idles(printer):
    sim = simulator(printer)
    sim.enable("e")
    start = sim.truth()["actuator_angle"][3]
    t = np.arange(300) * sim.period_s
    speed = 20.0 * np.minimum(t / 0.05, 1.0)     # up to 20 rad/s, then cruising
    positions = start + np.cumsum(speed) * sim.period_s
    sim.push_setpoints("e", 0, positions, speed, np.gradient(speed, sim.period_s))
    sim.advance(0.1)
    sim.halt("e")
    telemetry = sim.advance(0.03)
    assert sim.state_of("e") == State.IDLE
    decel = telemetry.maxl_accel[:9, 3]
    np.testing.assert_allclose(decel, -2000.0)    # the default halt_decel_rad_s2
    assert telemetry.maxl_velocity[-1, 3] == 0.0


def test_disabled_phases_carry_no_current_and_z_falls(printer):
    sim = simulator(printer)
    _, truth = sim.advance_with_truth(0.05)
    assert np.all(truth.current_q == 0.0) and np.all(truth.current_d == 0.0)
    assert truth.axis_velocity[-1, 2] < 0.0     # the bed's weight beats the screw's friction


def test_runs_repeat_exactly_however_they_are_chunked(printer):
    def run(pieces):
        sim = simulator(printer, current_noise_a=0.01)
        sim.enable("a")
        sim.command_current("a", 0.3, 0.1)
        return np.concatenate([sim.advance(ticks=n).cur_q for n in pieces])
    # across the end of the first block of noise (1000 ticks), inside a chunk or not
    whole = run([1010])
    np.testing.assert_array_equal(whole, run([995, 10, 5]))
    np.testing.assert_array_equal(whole, run([7, 1003]))
    assert np.std(whole[:, 1]) > 0.005     # the noise is there


def test_telemetry_packs_into_protocol_frames(square_run):
    _, telemetry, _, _ = square_run
    records = telemetry.records(1)[:protocol.MAX_TELEMETRY]
    frame = protocol.Telemetry(5, records)
    decoded = protocol.Telemetry.parse(frame.body())
    np.testing.assert_array_equal(decoded.samples, records)
    np.testing.assert_array_equal(records["timestamp_us"], np.arange(len(records)) * 1000)


def test_commands_in_the_wrong_state_are_refused(printer):
    sim = simulator(printer)
    with pytest.raises(ValueError, match="not allowed in DISABLED"):
        sim.push_setpoints("a", 0, [0.0], [0.0], [0.0])
    sim.enable("a")
    sim.push_setpoints("a", 0, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="setpoint gap"):
        sim.push_setpoints("a", 5, [0.0], [0.0], [0.0])
    assert sim.push_setpoints("a", 1, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]) == 3
