"""The stop evidence read from a recording (motion_control.fault_evidence), on synthetic
messages whose answers are known: a move along x that stops on its path after a fault."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from machine_models.config import load_machine
from motion_control.fault_evidence import commanded, distance_to_path, evidence, uncommanded_travel
from motion_planner import job_states

NS = 1_000_000_000
T0 = 1_800_000_000 * NS          # an epoch time, as ROS time on the system clock
FAULT = T0 + 2 * NS
DETECTED = FAULT + 20_000_000    # 20 ms later the job goes STOPPING
STOP_S = 0.15                    # then a linear ramp to rest
SPEED = 0.1                      # m/s along x
Z_HEIGHT = 0.01


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


def stamp(ns: int):
    return SimpleNamespace(sec=ns // NS, nanosec=ns % NS)


def x_of(t_ns: np.ndarray) -> np.ndarray:
    """Constant speed, then a linear ramp to rest from DETECTED over STOP_S."""
    t = (t_ns - T0) * 1e-9
    td = (DETECTED - T0) * 1e-9
    ramp = np.clip(t - td, 0.0, STOP_S)
    return SPEED * np.minimum(t, td) + SPEED * (ramp - ramp ** 2 / (2 * STOP_S))


def x_speed(t_ns: np.ndarray) -> np.ndarray:
    ramp = np.clip((t_ns - DETECTED) * 1e-9, 0.0, STOP_S)
    return SPEED * (1 - ramp / STOP_S)


def axis_to_actuators(machine, axes: np.ndarray) -> np.ndarray:
    return axes @ np.asarray(machine.kinematic_params.matrix).T


def telemetry(machine, end_ns: int, z_offset=lambda t: 0.0, skip=()):
    """MotorState batches of 10 samples at 1 kHz; the stamp is the last sample's time."""
    t = np.arange(T0, end_ns, 1_000_000, dtype=np.int64)
    axes = np.zeros((len(t), len(machine.axis_names)))
    axes[:, 0] = x_of(t)
    axes[:, 2] = Z_HEIGHT + np.vectorize(z_offset)(t)
    velocities = np.zeros_like(axes)
    velocities[:, 0] = x_speed(t)
    q, qd = axis_to_actuators(machine, axes), axis_to_actuators(machine, velocities)
    messages = []
    for i, name in enumerate(machine.actuator_names):
        if name in skip:
            continue
        for start in range(0, len(t) - 9, 10):
            part = slice(start, start + 10)
            messages.append(SimpleNamespace(
                actuator_name=name, header=SimpleNamespace(stamp=stamp(int(t[start + 9]))),
                timestamp_us=(t[part] - T0) // 1000, obsv_position=q[part, i], obsv_velocity=qd[part, i]))
    return messages


def chunk(machine, sequence: int, start_ns: int, n: int, published_ns: int, replace=False, z=Z_HEIGHT):
    t = start_ns + np.arange(n) * 1_000_000
    axes = np.zeros((n, len(machine.axis_names)))
    axes[:, 0], axes[:, 2] = x_of(t), z
    return SimpleNamespace(sequence=sequence, actuator_names=list(machine.actuator_names),
                           positions=axis_to_actuators(machine, axes).ravel(), sample_interval_s=0.001,
                           start_time=stamp(start_ns), header=SimpleNamespace(stamp=stamp(published_ns)),
                           replace_from_start=replace, job_id="job")


def trajectory():
    points = np.array([[0.0, 0.0, Z_HEIGHT, 0.0], [1.0, 0.0, Z_HEIGHT, 0.0]])
    return SimpleNamespace(axis_names=["x", "y", "z", "e"], points=points.ravel(), feed_limit=[SPEED])


def status(state: int, at_ns: int, fault=""):
    return SimpleNamespace(state=state, header=SimpleNamespace(stamp=stamp(at_ns)), reason="test", fault=fault)


def groups(machine, end_ns, stale_chunk=False, **telemetry_options):
    chunks = [chunk(machine, 0, T0, int((end_ns - T0) / 1e6), T0 - NS)]
    if stale_chunk:
        chunks.append(chunk(machine, 1, end_ns, 50, end_ns + NS))
    return {"telemetry": telemetry(machine, end_ns, **telemetry_options), "setpoints": chunks,
            "trajectory": [trajectory()], "faults": [],
            "status": [status(job_states.RUNNING, T0), status(job_states.STOPPING, DETECTED, "b"),
                       status(job_states.FAILED, DETECTED + 200_000_000, "b")]}


def test_detection_rest_deviation_and_z_of_a_stop_on_the_path(machine):
    found = evidence(machine, FAULT, groups(machine, FAULT + NS))
    assert found.detection_ms == pytest.approx(20.0)
    assert "state 6" in found.detected_by
    # Below 1 mm/s once the ramp has 1 % of its speed left: 0.99 * 150 ms, +- the smoothing.
    assert found.rest_ms == pytest.approx(0.99 * STOP_S * 1e3, abs=5.0)
    assert found.deviation_mm < 1e-6
    assert found.z_drift_mm < 1e-6
    assert found.stale_samples == 0
    assert found.final_state == job_states.FAILED and found.job_fault == "b"
    assert found.measured_axes == tuple(machine.axis_names)


def test_setpoints_published_after_the_failure_are_stale(machine):
    found = evidence(machine, FAULT, groups(machine, FAULT + NS, stale_chunk=True))
    assert found.stale_samples == 50
    assert found.stale_executed == 0     # due after the telemetry: nobody can have followed them


def test_a_stale_sample_is_executed_only_when_a_driver_followed_it_away_from_rest(machine):
    data = groups(machine, FAULT + NS)
    resting = chunk(machine, 1, DETECTED + 400_000_000, 50, DETECTED + 300_000_000)   # at rest already
    data["setpoints"].append(resting)
    assert evidence(machine, FAULT, data).stale_executed == 0
    moving = chunk(machine, 2, T0 + NS // 2, 50, DETECTED + 300_000_000)   # the path, followed back then
    data["setpoints"].append(moving)
    assert evidence(machine, FAULT, data).stale_executed == 50


def test_z_falling_without_a_command_is_its_drift(machine):
    def drop(t_ns):   # 2 mm down, 0.5 s after the fault (the command stays at Z_HEIGHT)
        return -0.002 if t_ns > FAULT + NS // 2 else 0.0
    found = evidence(machine, FAULT, groups(machine, FAULT + NS, z_offset=drop))
    assert found.z_drift_mm == pytest.approx(2.0, abs=1e-6)


def test_a_held_z_whose_commands_went_on_has_no_drift(machine):
    """The drivers faulted before a 5 mm lift they had been sent: Z held, the commands moved on."""
    data = groups(machine, FAULT + NS)
    lift = chunk(machine, 1, DETECTED + 10_000_000, 500, T0, replace=True, z=Z_HEIGHT + 0.005)
    data["setpoints"].append(lift)
    assert evidence(machine, FAULT, data).z_drift_mm < 1e-6


def test_uncommanded_travel_is_the_excursion_outside_the_commanded_range():
    z_cmd = np.array([0.0, 0.001, 0.002, 0.002, 0.002])
    assert uncommanded_travel(np.array([0.0, 0.0, 0.0, 0.0, 0.0]), z_cmd) == 0.0   # held short of the command
    assert uncommanded_travel(np.array([0.0, 0.001, 0.002, 0.0025, 0.002]), z_cmd) == pytest.approx(0.0005)
    assert uncommanded_travel(np.array([0.0, 0.0, -0.001, -0.003, -0.003]), z_cmd) == pytest.approx(0.003)


def test_a_silent_actuator_leaves_the_axes_it_moves_unmeasured(machine):
    found = evidence(machine, FAULT, groups(machine, FAULT + NS, skip=("b",)))
    assert found.measured_axes == ("z", "e")          # CoreXY: x and y need a and b
    assert math.isnan(found.deviation_mm)
    assert found.detection_ms == pytest.approx(20.0)


def test_no_reaction_recorded_is_not_a_detection(machine):
    data = groups(machine, FAULT + NS)
    data["status"] = [status(job_states.RUNNING, T0)]
    found = evidence(machine, FAULT, data)
    assert math.isnan(found.detection_ms) and found.detected_by == "nothing recorded"


def test_a_replacing_chunk_supersedes_what_was_sent_from_its_start(machine):
    first = chunk(machine, 0, T0, 100, T0, z=0.0)
    halt = chunk(machine, 1, T0 + 50_000_000, 10, T0, replace=True, z=0.005)
    times, axes = commanded([halt, first], machine)
    assert len(times) == 60
    assert np.all(axes[:50, 2] == pytest.approx(0.0)) and np.all(axes[50:, 2] == pytest.approx(0.005))


def test_distance_to_a_polyline():
    segments = np.array([[[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [1, 1, 0]]], float)
    points = np.array([[0.5, 0.1, 0], [1.2, 0.5, 0], [2, 2, 0]], float)
    assert distance_to_path(points, segments) == pytest.approx([0.1, 0.2, math.sqrt(2)])
