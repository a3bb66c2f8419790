"""What a characterisation recording holds, beside the machine configuration: the routine (a
JSON record on /characterisation/routine: kind, parameters, and at the end what the drivers
reported) and the motors' telemetry on /motors/<name>/state, as the driver bridges publish it.

The same layout comes from the ROS runner (raw MotorState messages from the bridges) and from
an in-process simulated run (MotorState messages built here from the simulator's telemetry), so
one reader and one set of fits serve both.
"""
from __future__ import annotations

import json

import numpy as np

from recording.writer import LATCHED_QOS, STRING_TYPE, BagWriter

ROUTINE_TOPIC = "/characterisation/routine"
MOTOR_STATE_TYPE = "motion_control_msgs/msg/MotorState"
BATCH_SAMPLES = 10                      # what the bridges send per MotorState at 1 kHz
STATE_DTYPES = {"timestamp_us": np.uint64, "encoder_raw": np.uint16, "maxl_position": np.float64,
                "obsv_position": np.float64}   # the rest are float32, as in MotorState.msg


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


def motor_state_message(store, motor: str, sequence: int, stamp_ns: int, records: np.ndarray):
    """A rosbags MotorState of telemetry records (protocol.TELEMETRY_DTYPE fields)."""
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    columns = {name: np.ascontiguousarray(records[name], dtype=STATE_DTYPES.get(name, np.float32))
               for name in records.dtype.names}
    return types[MOTOR_STATE_TYPE](header=header, actuator_name=motor, sequence=sequence, **columns)


def write_motor_states(writer: BagWriter, motor: str, records: np.ndarray, host_offset_ns: int = 0) -> None:
    """A motor's telemetry records as MotorState batches, each stamped with its last sample's
    time (driver time plus host_offset_ns: an in-process simulator's host and driver share a clock)."""
    topic = state_topic(motor)
    writer.add_topic(topic, MOTOR_STATE_TYPE)
    for sequence, start in enumerate(range(0, len(records), BATCH_SAMPLES)):
        batch = records[start:start + BATCH_SAMPLES]
        stamp = int(batch["timestamp_us"][-1]) * 1000 + host_offset_ns
        writer.write_message(topic, motor_state_message(writer.typestore, motor, sequence, stamp, batch), stamp)
