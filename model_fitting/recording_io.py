"""What a characterisation recording holds, beside the machine configuration: the routine (a
JSON record on /characterisation/routine: kind, parameters, and at the end what the drivers
reported) and the motors' telemetry on /motors/<name>/state, as the driver bridges publish it.

The same layout comes from the ROS runner (raw MotorState messages from the bridges) and from
an in-process simulated run (MotorState messages built here from the simulator's telemetry), so
one reader and one set of fits serve both. A chirp's recording also holds the SetpointChunks it
streamed: the stream each driver followed is what puts the motors' clocks on one time base.
"""
from __future__ import annotations

import json

import numpy as np

from motion_control.setpoint_messages import chunk_arrays
from motion_control.telemetry_messages import state_columns
from recording.writer import LATCHED_QOS, STRING_TYPE, BagWriter

ROUTINE_TOPIC = "/characterisation/routine"
SETPOINTS_TOPIC = "/planner/setpoints"
MOTOR_STATE_TYPE = "motion_control_msgs/msg/MotorState"
SETPOINT_TYPE = "motion_control_msgs/msg/SetpointChunk"
CHUNK_SAMPLES = 50                      # setpoint samples per SetpointChunk (the planner's 50 ms)
BATCH_SAMPLES = 10                      # what the bridges send per MotorState at 1 kHz


def state_topic(motor: str) -> str:
    return f"/motors/{motor}/state"


def write_routine(writer: BagWriter, record: dict, stamp_ns: int) -> None:
    """One routine record (the last one in a bag is the complete one)."""
    writer.add_topic(ROUTINE_TOPIC, STRING_TYPE, [LATCHED_QOS])
    text = writer.typestore.types[STRING_TYPE](data=json.dumps(record, sort_keys=True))
    writer.write_message(ROUTINE_TOPIC, text, stamp_ns)


def read_routine(reader) -> dict:
    """The last routine record of an open recording.BagReader; ValueError when there is none."""
    if ROUTINE_TOPIC not in reader.topics():
        raise ValueError(f"{reader.path}: not a characterisation recording (no {ROUTINE_TOPIC})")
    record = None
    for message in reader.messages([ROUTINE_TOPIC]):
        record = json.loads(message.message.data)
    return record


def motor_state_message(store, motor: str, sequence: int, stamp_ns: int, records: np.ndarray,
                        clock_offset_ns: int | None = None):
    """A rosbags MotorState of telemetry records (protocol.TELEMETRY_DTYPE fields)."""
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    return types[MOTOR_STATE_TYPE](header=header, actuator_name=motor, sequence=sequence,
                                   clock_offset_known=clock_offset_ns is not None,
                                   clock_offset_ns=clock_offset_ns or 0, **state_columns(records))


def write_motor_states(writer: BagWriter, motor: str, records: np.ndarray, host_offset_ns: int = 0) -> None:
    """A motor's telemetry records as MotorState batches, each stamped with its last sample's
    time (driver time plus host_offset_ns: an in-process simulator's host and driver share a clock)."""
    topic = state_topic(motor)
    writer.add_topic(topic, MOTOR_STATE_TYPE)
    for sequence, start in enumerate(range(0, len(records), BATCH_SAMPLES)):
        batch = records[start:start + BATCH_SAMPLES]
        stamp = int(batch["timestamp_us"][-1]) * 1000 + host_offset_ns
        message = motor_state_message(writer.typestore, motor, sequence, stamp, batch, host_offset_ns)
        writer.write_message(topic, message, stamp)


def _time(store, stamp_ns: int):
    return store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def setpoint_chunk_messages(store, job_id: str, start_ns: int, interval_s: float, names, positions, velocities,
                            accelerations) -> list[tuple[int, object]]:
    """(start ns, rosbags SetpointChunk) of a whole stream, (n, n_actuators) arrays, sample 0 due
    at start_ns; CHUNK_SAMPLES samples per chunk, the last one end_of_job."""
    chunk_type, header_type = store.types[SETPOINT_TYPE], store.types["std_msgs/msg/Header"]
    total = len(positions)
    messages = []
    for sequence, first in enumerate(range(0, total, CHUNK_SAMPLES)):
        rows = slice(first, first + CHUNK_SAMPLES)
        stamp = start_ns + round(first * interval_s * 1e9)
        count = min(first + CHUNK_SAMPLES, total) - first
        messages.append((stamp, chunk_type(
            header=header_type(stamp=_time(store, stamp), frame_id=""), job_id=job_id, sequence=sequence,
            start_time=_time(store, stamp), sample_interval_s=interval_s, actuator_names=list(names),
            positions=np.ascontiguousarray(positions[rows], dtype=np.float64).ravel(),
            velocities=np.ascontiguousarray(velocities[rows], dtype=np.float64).ravel(),
            accelerations=np.ascontiguousarray(accelerations[rows], dtype=np.float64).ravel(),
            source_line=np.zeros(count, dtype=np.uint32), end_of_job=first + CHUNK_SAMPLES >= total,
            replace_from_start=False)))
    return messages


def read_setpoint_stream(reader):
    """(sample 0 due time s, interval s, actuator names, positions (n, n_actuators)) of the
    last job streamed in an open recording.BagReader, or None when it streamed none."""
    if SETPOINTS_TOPIC not in reader.topics():
        return None
    chunks = [chunk_arrays(message.message) for message in reader.messages([SETPOINTS_TOPIC])]
    job = chunks[-1].job_id
    chunks = sorted((c for c in chunks if c.job_id == job), key=lambda c: c.sequence)
    positions = np.concatenate([c.positions for c in chunks])
    return chunks[0].start_s, chunks[0].interval_s, list(chunks[0].actuator_names), positions
