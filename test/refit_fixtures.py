"""Synthetic jobs for the refit tests, made with the shared models: smooth motion of every axis,
the currents the simulator's TRUE plant (config true_motors / true_axes) requires for it, plus
sensor noise, as telemetry records and setpoint chunks, and as a recording.
"""
from __future__ import annotations

import numpy as np

from machine_models import kinematics
from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine
from model_fitting.job_fit import predict
from model_fitting.job_samples import JobSamples
from model_fitting.recording_io import SETPOINT_TYPE, SETPOINTS_TOPIC, setpoint_chunk_messages, write_motor_states
from motor_driver_bridge.protocol import ENCODER_COUNTS
from motor_driver_bridge.protocol import TELEMETRY_DTYPE
from recording.writer import BagWriter

MACHINE = "corexy_printer"
INTERVAL_S = 0.001
DRIVER_START_US = 5_000_000
HOST_START_NS = 1_800_000_000 * 10**9
NOISE_A = 0.01
AMPLITUDES_M = (0.04, 0.04, 0.006, 0.01)      # per axis x, y, z, e
ENCODER_STEP_RAD = 2 * np.pi / ENCODER_COUNTS  # the 14-bit encoder's quantum


def axis_motion(duration_s: float, seed: int = 1, amplitudes=AMPLITUDES_M, frequencies_hz=(0.4, 3.0)):
    """(t, position, velocity, acceleration) (n, n_axes): sums of four sines per axis."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration_s / INTERVAL_S))) * INTERVAL_S
    columns = [np.zeros((len(t), len(amplitudes))) for _ in range(3)]
    for axis, amplitude in enumerate(amplitudes):
        for f in rng.uniform(*frequencies_hz, 4):
            w, phase = 2 * np.pi * f, rng.uniform(0, 2 * np.pi)
            columns[0][:, axis] += amplitude / 4 * np.sin(w * t + phase)
            columns[1][:, axis] += amplitude / 4 * w * np.cos(w * t + phase)
            columns[2][:, axis] += -amplitude / 4 * w * w * np.sin(w * t + phase)
    return (t, *columns)


def synthetic_samples(duration_s: float = 8.0, seed: int = 1, noise_a: float = NOISE_A, amplitudes=AMPLITUDES_M,
                      machine_name: str = MACHINE) -> tuple[JobSamples, object]:
    """Samples straight on the grid (the fit's input) and the machine."""
    machine = load_machine(machine_name)
    t, _, velocity, acceleration = axis_motion(duration_s, seed, amplitudes[:machine.n_axes])
    speed = np.asarray(kinematics.inverse_kinematics(machine.kinematic_params, velocity))
    accel = np.asarray(kinematics.inverse_kinematics(machine.kinematic_params, acceleration))
    names = tuple(machine.actuator_names)
    motion = JobSamples(names, t, speed, accel, np.zeros_like(speed), "setpoint", "synthetic")
    current = predict(plant_from_machine(machine, truth=True), motion)
    current += np.random.default_rng(seed + 100).normal(0.0, noise_a, current.shape)
    return JobSamples(names, t, speed, accel, current, "setpoint", "synthetic"), machine


def write_synthetic_bag(path, duration_s: float = 8.0, seed: int = 1) -> object:
    """A recording of a synthetic job as the graph makes one: MotorState batches (with the clock
    offset), SetpointChunks and the machine YAML. Returns the machine."""
    machine = load_machine(MACHINE)
    t, position, velocity, acceleration = axis_motion(duration_s, seed)
    params = machine.kinematic_params
    theta, speed, accel = (np.asarray(kinematics.inverse_kinematics(params, v)) for v in (position, velocity, acceleration))
    names = tuple(machine.actuator_names)
    motion = JobSamples(names, t, speed, accel, np.zeros_like(speed), "setpoint", "synthetic")
    current = predict(plant_from_machine(machine, truth=True), motion)
    current += np.random.default_rng(seed + 100).normal(0.0, NOISE_A, current.shape)
    offset_ns = HOST_START_NS - DRIVER_START_US * 1000
    with open(machine.source, encoding="utf-8") as handle:
        machine_yaml = handle.read()
    with BagWriter(path) as writer:
        writer.store_machine(machine_yaml, machine.name, machine.source, HOST_START_NS - 10**9)
        writer.add_topic(SETPOINTS_TOPIC, SETPOINT_TYPE)
        # chunks go out ahead of their time, as the planner's lead_s
        for stamp, chunk in setpoint_chunk_messages(writer.typestore, "synthetic-job", HOST_START_NS, INTERVAL_S,
                                                    names, theta, speed, accel):
            writer.write_message(SETPOINTS_TOPIC, chunk, stamp - 300_000_000)
        for k, motor in enumerate(names):
            records = np.zeros(len(t), dtype=TELEMETRY_DTYPE)
            records["timestamp_us"] = DRIVER_START_US + np.arange(len(t)) * 1000
            for field, values in (("maxl_position", theta[:, k]), ("obsv_position", theta[:, k]),
                                  ("maxl_velocity", speed[:, k]), ("obsv_velocity", speed[:, k]),
                                  ("maxl_accel", accel[:, k]), ("obsv_accel", accel[:, k]),
                                  ("cur_cmd", current[:, k]), ("cur_q", current[:, k])):
                records[field] = values
            # the mean over the tick that starts at sample k: the current at k + 1/2
            records["cur_q_avg"] = 0.5 * (current[:, k] + np.append(current[1:, k], current[-1, k]))
            records["encoder_raw"] = np.mod(np.rint(theta[:, k] / ENCODER_STEP_RAD), ENCODER_COUNTS)
            records["vcc_rails"] = 24.0
            write_motor_states(writer, motor, records, offset_ns)
    return machine
