"""Running the routines on an in-process MachineSimulator (no ROS, faster than real time), and
recording them in the layout of recording_io, for tests and for `characterise --simulate`.

Each runner commands the simulator as a bridge would command a driver: CURRENT steps, a
setpoint stream, or the MEASURE_RL procedure of the simulated firmware (sim_measure), and
returns every motor's telemetry records of the whole run.
"""
from __future__ import annotations

import numpy as np

from machine_models.config import MachineConfig
from model_fitting.characterisation import RLRequest
from model_fitting.chirp_program import ChirpTest
from model_fitting.motor_program import MotorTest
from model_fitting.recording_io import (SETPOINT_TYPE, SETPOINTS_TOPIC, setpoint_chunk_messages, write_motor_states,
                                        write_routine)
from motor_driver_bridge.protocol import MeasureRL, Phase
from motor_driver_bridge.sim_measure import Measurement
from motor_driver_bridge.simulation import MachineSimulator
from recording.writer import BagWriter

SETTLE_S = 0.05          # at rest before and after a routine
STREAM_LEAD_S = 0.1      # the first setpoint is due this long after it is sent
RL_STEP_VOLTAGE_FRACTION = 0.5   # L steps at half the ramp's voltage limit
RL_STEP_CYCLES = 20


class SimRun:
    """Telemetry records per driver, accumulated over the advances of one run."""

    def __init__(self, sim: MachineSimulator):
        self.sim = sim
        self.records = [[] for _ in range(sim.n_drivers)]

    def advance(self, seconds: float | None = None, ticks: int | None = None) -> None:
        telemetry = self.sim.advance(seconds, ticks)
        for k in range(self.sim.n_drivers):
            self.records[k].append(telemetry.records(k))

    def by_motor(self) -> dict[str, np.ndarray]:
        names = self.sim.machine.actuator_names
        return {name: np.concatenate(self.records[k]) for k, name in enumerate(names)}


def run_motor_test(sim: MachineSimulator, test: MotorTest) -> dict[str, np.ndarray]:
    """The current steps on an enabled driver, each right after the one before."""
    run = SimRun(sim)
    sim.enable(test.motor)
    run.advance(SETTLE_S)
    for step in test.steps:
        sim.command_current(test.motor, step.iq_a, step.duration_s)
        run.advance(step.duration_s)
    return run.by_motor()


def run_chirp(sim: MachineSimulator, chirp: ChirpTest) -> tuple[dict[str, np.ndarray], int]:
    """The chirp's setpoints streamed to every driver, due from STREAM_LEAD_S on, then rest;
    (records, the driver time in us when sample 0 was due)."""
    run = SimRun(sim)
    names = sim.machine.actuator_names
    for name in names:
        sim.enable(name)
    run.advance(SETTLE_S)
    due = sim.time_us + int(STREAM_LEAD_S * 1e6)
    for k, name in enumerate(names):
        sim.push_setpoints(name, 0, chirp.actuator_positions[:, k], chirp.actuator_velocities[:, k],
                           chirp.actuator_accelerations[:, k], start_time_us=due, end_of_stream=True)
    run.advance(STREAM_LEAD_S + chirp.times_s[-1] + SETTLE_S)
    return run.by_motor(), due


def measure_request(request: RLRequest) -> MeasureRL:
    """The protocol's MEASURE_RL for a service request (what a bridge would send)."""
    return MeasureRL(target_current_a=request.target_current_a, max_voltage_v=request.max_voltage_v,
                     step_voltage_v=RL_STEP_VOLTAGE_FRACTION * request.max_voltage_v,
                     step_cycles=RL_STEP_CYCLES, phases=int(Phase.A | Phase.B))


def run_rl(sim: MachineSimulator, request: RLRequest) -> tuple[dict[str, np.ndarray], dict]:
    """The simulated firmware's MEASURE_RL, step by step; (records, the driver's result)."""
    run = SimRun(sim)
    index = sim.driver_index(request.motor)
    run.advance(SETTLE_S)
    limit = sim.settings[index].current_limit_a
    measurement = Measurement(measure_request(request), 0, limit, sim.period_s)
    while measurement.step is not None:
        step = measurement.step
        sim.disable(index)     # the simulator takes a new voltage from DISABLED only
        sim.command_voltage(index, step.voltage_v, 0.0, step.ticks * sim.period_s)
        before = len(run.records[index])
        run.advance(ticks=step.ticks)
        measurement.take(np.concatenate(run.records[index][before:]))
    sim.disable(index)
    run.advance(SETTLE_S)
    result = measurement.result
    reported = {"ok": result.status == 0, "status": int(result.status),
                "resistance_ohm": float(np.mean([result.resistance_a_ohm, result.resistance_b_ohm])),
                "inductance_h": float(np.mean([result.inductance_a_h, result.inductance_b_h]))}
    return run.by_motor(), reported


def write_run(path, machine: MachineConfig, machine_yaml: str, record: dict, records: dict[str, np.ndarray],
              motors=None, storage: str = "mcap", chirp: ChirpTest | None = None, stream_due_us: int = 0) -> None:
    """A recording of a simulated run: the machine, the routine record, the chosen motors'
    telemetry and, for a chirp, its setpoint stream (host and driver share the simulator's clock)."""
    with BagWriter(path, storage) as writer:
        writer.store_machine(machine_yaml, machine.name, machine.source, 0)
        write_routine(writer, record, 0)
        for name in motors or records:
            write_motor_states(writer, name, records[name])
        if chirp is not None:
            writer.add_topic(SETPOINTS_TOPIC, SETPOINT_TYPE)
            for stamp, message in setpoint_chunk_messages(
                    writer.typestore, "simulated-chirp", stream_due_us * 1000, chirp.sample_interval_s,
                    machine.actuator_names, chirp.actuator_positions, chirp.actuator_velocities,
                    chirp.actuator_accelerations):
                writer.write_message(SETPOINTS_TOPIC, message, stamp)
