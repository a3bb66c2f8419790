"""The motors' figures of a run summary, on messages built here (the same fields rosbags gives),
and the wiring of the drivers for `motion-control run --driver sim|serial`."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from machine_models import kinematics
from machine_models.config import load_machine
from machine_models.motor import current_bounds, dq_current_bounds
from motion_control.graph import NodeSpec
from motion_control.run_drivers import parse_ports, wire_drivers
from motion_control.run_motors import format_motor_summary, motor_summary
from motion_control.run_summary import SetpointSeries

MACHINE = load_machine("corexy_printer")
START_NS = 1_797_000_000_123_456_789
EPOCH_US = 4_321_000                    # driver time of sample 0


def series(samples: int = 500) -> SetpointSeries:
    t = np.arange(samples) * 1e-3
    positions = np.stack([np.sin(t * (k + 1)) for k in range(4)], axis=1)
    return SetpointSeries(t, MACHINE.actuator_names, positions, np.cos(positions), np.zeros_like(positions),
                          samples // 50, 0, START_NS)


def states(series_, k: int, error: float, cur_cmd, speed) -> list:
    """Telemetry of actuator k, 1 ms apart from the stream's epoch, in batches of 50."""
    n = len(series_.time_s)
    stamps = EPOCH_US + np.arange(n) * 1000
    batches = []
    for first in range(0, n, 50):
        part = slice(first, first + 50)
        batches.append(SimpleNamespace(timestamp_us=stamps[part], obsv_position=series_.positions[part, k] + error,
                                       obsv_velocity=speed[part], cur_cmd=cur_cmd[part],
                                       cur_d=np.zeros_like(speed[part])))
    return batches


def diagnostics(motor: str, **values):
    figures = dict(motor=motor, crc_errors=3, drops=1, retransmissions=5, latency_mean_ms=0.8, buffer_fill=120,
                   connections=1, faults=0, state="ready", clock_offset_ns=START_NS - EPOCH_US * 1000)
    items = [SimpleNamespace(key=key, value=str(value)) for key, value in {**figures, **values}.items()]
    return SimpleNamespace(status=[SimpleNamespace(name=f"driver_bridge_{motor}", message="ready", values=items)])


def summary_of(errors, cur_cmd=None, speed=None):
    run = series()
    n = len(run.time_s)
    cur_cmd = np.zeros(n) if cur_cmd is None else cur_cmd
    speed = np.zeros(n) if speed is None else speed
    recorded = {m: states(run, k, errors[k], cur_cmd, speed) for k, m in enumerate(MACHINE.actuator_names)}
    fault = SimpleNamespace(name="z", message="link lost", values=[SimpleNamespace(key="job_id", value="j"),
                                                                    SimpleNamespace(key="kind", value="fault")])
    return motor_summary(run, MACHINE, recorded, [diagnostics(m) for m in MACHINE.actuator_names], [fault])


def test_tracking_error_is_the_forward_kinematics_of_the_actuator_errors():
    errors = [0.01, -0.02, 0.005, 0.0]
    summary = summary_of(errors)
    expected = np.asarray(kinematics.forward_kinematics(MACHINE.kinematic_params, np.array(errors)))
    for i, axis in enumerate(MACHINE.axis_names):
        assert summary["tracking_error_rms_m"][axis] == pytest.approx(abs(expected[i]), rel=1e-5, abs=1e-12)
        assert summary["tracking_error_max_m"][axis] == pytest.approx(abs(expected[i]), rel=1e-5, abs=1e-12)
    assert summary["tracking_error_rms_m"]["x"] > 0 and summary["tracking_error_rms_m"]["e"] < 1e-15


def test_telemetry_on_time_shows_no_error_and_a_shifted_clock_does():
    assert max(summary_of([0.0] * 4)["tracking_error_max_m"].values()) < 1e-12
    run = series()
    recorded = {m: states(run, k, 0.0, np.zeros(500), np.zeros(500)) for k, m in enumerate(MACHINE.actuator_names)}
    late = [diagnostics(m, clock_offset_ns=START_NS - EPOCH_US * 1000 + 1_000_000) for m in MACHINE.actuator_names]
    shifted = motor_summary(run, MACHINE, recorded, late, [])
    assert shifted["tracking_error_max_m"]["x"] > 1e-6      # each sample compared with the next one's setpoint


def test_peak_current_is_compared_with_the_exact_dq_bound_at_that_speed_and_samples_at_it_counted():
    speed = np.full(500, 50.0)
    lower, upper = dq_current_bounds(MACHINE.motors, np.full(4, 50.0))
    cur_cmd = np.zeros(500)
    cur_cmd[123] = -1.7
    cur_cmd[200:203] = float(upper[0])          # three samples at what the winding can hold
    peaks = summary_of([0.0] * 4, cur_cmd, speed)["motor_current_peak"]
    assert peaks["a"]["required_a"] == pytest.approx(max(1.7, float(upper[0])), rel=1e-6)
    assert peaks["a"]["ratio_max"] == pytest.approx(max(1.7 / -float(lower[0]), 1.0), rel=1e-6)
    assert peaks["a"]["samples_at_limit"] == 3 + (1.7 >= 0.99 * -float(lower[0]))
    assert peaks["a"]["samples"] == 500
    # The seed's amplitude bound is optimistic braking at speed: the exact one allows less.
    seed_lower, _ = current_bounds(MACHINE.motors, np.full(4, 50.0))
    assert -float(lower[0]) <= -float(seed_lower[0]) + 1e-9


def test_samples_at_the_limit_are_the_drivers_own_not_interpolated_between_them():
    """Telemetry half a period off the setpoint grid: a saturated sample is counted once, not
    averaged with its neighbour into a value below the limit; telemetry outside the job is not."""
    run = series()
    speed = np.full(500, 50.0)
    _, upper = dq_current_bounds(MACHINE.motors, np.full(4, 50.0))
    cur_cmd = np.zeros(500)
    cur_cmd[250] = float(upper[0])
    cur_cmd[499] = float(upper[0])              # half a period past the job's last sample: still the job's
    recorded = {m: states(run, k, 0.0, cur_cmd, speed) for k, m in enumerate(MACHINE.actuator_names)}
    recorded["a"].append(SimpleNamespace(timestamp_us=np.array([EPOCH_US + 600_000]), obsv_position=np.zeros(1),
                                         obsv_velocity=np.full(1, 50.0), cur_cmd=np.full(1, 2.5), cur_d=np.zeros(1)))
    half = [diagnostics(m, clock_offset_ns=START_NS - EPOCH_US * 1000 - 500_000) for m in MACHINE.actuator_names]
    peaks = motor_summary(run, MACHINE, recorded, half, [])["motor_current_peak"]
    assert peaks["a"]["samples_at_limit"] == 2 and peaks["a"]["samples"] == 500


def test_link_figures_and_faults_are_listed_and_printed():
    summary = summary_of([0.0] * 4)
    assert summary["link_stats"]["a"]["crc_errors"] == 3 and summary["link_stats"]["a"]["buffer_fill_max"] == 120
    assert summary["faults"] == [{"motor": "z", "kind": "fault", "job_id": "j", "reason": "link lost"}]
    assert summary["motor_state_samples"] == {m: 500 for m in MACHINE.actuator_names}
    lines = "\n".join(format_motor_summary(summary))
    assert "tracking error" in lines and "z: link lost" in lines and "3 crc" in lines


def bridges():
    return [NodeSpec("sim_machine", "sim_machine")] + [
        NodeSpec("driver_bridge", f"driver_bridge_{m}", parameters={"motor": m}) for m in ("a", "b")]


def test_sim_drivers_point_every_bridge_at_the_simulated_machine():
    specs = wire_drivers(bridges(), "sim", {}, "/run/sim")
    assert specs[0].parameters == {"port_dir": "/run/sim"}
    assert all(s.parameters["mode"] == "sim" and s.parameters["sim_port_dir"] == "/run/sim" for s in specs[1:])


def test_serial_drivers_get_their_ports_and_no_simulated_machine():
    specs = wire_drivers(bridges(), "serial", parse_ports("a=/dev/ttyACM0, b=/dev/ttyACM1"), "/run/sim")
    assert [s.executable for s in specs] == ["driver_bridge", "driver_bridge"]
    assert [(s.parameters["mode"], s.parameters["port"]) for s in specs] == [
        ("serial", "/dev/ttyACM0"), ("serial", "/dev/ttyACM1")]


@pytest.mark.parametrize("ports, problem", [("a=/dev/ttyACM0", "missing b"), ("a=x,b=y,q=z", "no bridge for q"),
                                            ("a", "not motor=port"), ("a=x,a=y", "twice")])
def test_serial_ports_that_do_not_fit_are_refused(ports, problem):
    with pytest.raises(ValueError, match=problem):
        wire_drivers(bridges(), "serial", parse_ports(ports), "/run/sim")


def test_ports_are_for_serial_drivers_only():
    with pytest.raises(ValueError, match="--driver serial"):
        wire_drivers(bridges(), "sim", {"a": "/dev/ttyACM0"}, "/run/sim")
