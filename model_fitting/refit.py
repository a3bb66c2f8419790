"""A refit from messages: MotorState batches and SetpointChunks, however they arrived (live on
the topics in model_fitter, from a bag in `motion-control fit`, or replayed by bag_replay or
`ros2 bag play`). One path, so a refit from a recording runs the code that fits live data.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from machine_models.config import MachineConfig
from machine_models.inverse_model import Plant
from motion_control.setpoint_messages import ChunkArrays, chunk_arrays
from model_fitting.job_fit import FitSettings, JobFit, fit_job
from model_fitting.job_samples import JobSamples, PlanSamples, job_samples, stream_of
from model_fitting.recording_io import SETPOINTS_TOPIC
from model_fitting.telemetry import STATE_TOPIC, series_from_batches

JOB_GAP_S = 1.0         # time put between jobs (or recordings) fitted together: no held-out block spans two


@dataclass
class Messages:
    """What a refit reads: per motor (host stamp ns, MotorState) batches, and every setpoint chunk."""
    states: dict[str, list]
    chunks: list[ChunkArrays]

    def add_state(self, motor: str, stamp_ns: int, message) -> None:
        self.states.setdefault(motor, []).append((stamp_ns, message))

    def add_chunk(self, message) -> None:
        self.chunks.append(chunk_arrays(message))


def messages_from_bag(reader) -> Messages:
    """Every MotorState and SetpointChunk of an open recording.BagReader."""
    found = Messages({}, [])
    topics = [t for t in reader.topics() if STATE_TOPIC.match(t) or t == SETPOINTS_TOPIC]
    for message in reader.messages(topics) if topics else ():
        if message.topic == SETPOINTS_TOPIC:
            found.add_chunk(message.message)
        else:
            stamp = message.message.header.stamp
            found.add_state(STATE_TOPIC.match(message.topic).group(1), stamp.sec * 10**9 + stamp.nanosec,
                            message.message)
    return found


def samples_of(machine: MachineConfig, messages: Messages, source: str) -> JobSamples:
    """Every job's samples, jobs in the order they started, put JOB_GAP_S apart."""
    names = list(machine.actuator_names)
    series = {motor: series_from_batches(motor, batches) for motor, batches in messages.states.items()}
    jobs = sorted({c.job_id for c in messages.chunks}, key=lambda j: min(c.start_ns for c in messages.chunks
                                                                       if c.job_id == j))
    if not jobs:
        raise ValueError("no setpoints: a refit needs the setpoint stream the motors followed")
    parts = [job_samples(names, series, stream_of(messages.chunks, job), source) for job in jobs]
    return concatenate(parts)


def concatenate(parts: list[JobSamples]) -> JobSamples:
    if len(parts) == 1:
        return parts[0]
    # a kernel's length of unknown rows between jobs: the fit's filtered friction never reaches across
    pad = len(parts[0].kernel)
    with_plan = all(part.plan is not None for part in parts)
    times, columns, offset = [], {key: [] for key in ("speed", "acceleration", "current")}, 0.0
    plan_columns = {key: [] for key in ("speed", "acceleration", "commanded")} if with_plan else {}
    for number, part in enumerate(parts):
        gap = np.full((pad, len(part.actuator_names)), np.nan)
        if number:
            times.append(offset - JOB_GAP_S + np.linspace(0.0, JOB_GAP_S, pad + 2)[1:-1])
            for values in (*columns.values(), *plan_columns.values()):
                values.append(gap)
        times.append(part.time_s - part.time_s[0] + offset)
        for key, values in columns.items():
            values.append(getattr(part, key))
        for key, values in plan_columns.items():
            values.append(getattr(part.plan, key))
        offset = times[-1][-1] + JOB_GAP_S
    stacked = {key: np.concatenate(values) for key, values in columns.items()}
    plan = PlanSamples(*(np.concatenate(plan_columns[key]) for key in ("speed", "acceleration", "commanded"))) \
        if with_plan else None
    return JobSamples(parts[0].actuator_names, np.concatenate(times), stacked["speed"], stacked["acceleration"],
                      stacked["current"], parts[0].source, " and ".join(sorted({p.clock for p in parts})),
                      parts[0].kernel, " and ".join(sorted({p.current_source for p in parts})), plan)


def refit(machine: MachineConfig, prior: Plant, messages: Messages, source: str = "encoder",
          settings: FitSettings = FitSettings(), prior_std: dict[str, float] | None = None) -> tuple[JobFit, JobSamples]:
    samples = samples_of(machine, messages, source)
    fit = fit_job(prior, machine.actuator_names, machine.axis_names, samples, settings, prior_std)
    return fit, samples
