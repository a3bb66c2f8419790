"""MotorState <-> telemetry records: the one converter of the telemetry data contract.

The driver protocol's TELEMETRY_DTYPE owns the field list; MotorState.msg has one array per
field, of the same element type. Everything that builds or reads a MotorState (the driver
bridge, the simulated recordings, the fitting) goes through here, with rclpy messages and
rosbags ones alike (same field names). No rclpy import.
"""
from __future__ import annotations

import array

import numpy as np

from motor_driver_bridge.protocol import TELEMETRY_DTYPE

FIELDS = TELEMETRY_DTYPE.names          # MotorState's per-sample arrays, in protocol order
# array.array type codes of the element types (rclpy's sequence fields are array.array)
_TYPECODES = {np.dtype("<u8"): "Q", np.dtype("<u2"): "H", np.dtype("<f8"): "d", np.dtype("<f4"): "f"}


def state_columns(records: np.ndarray, python_arrays: bool = False) -> dict:
    """Every MotorState array of TELEMETRY_DTYPE records: numpy arrays (rosbags messages) or,
    with python_arrays, array.array (what an rclpy message takes without a per-element copy)."""
    columns = {}
    for name in FIELDS:
        kind = TELEMETRY_DTYPE.fields[name][0]
        column = np.ascontiguousarray(records[name], dtype=kind)
        columns[name] = array.array(_TYPECODES[kind], column.tobytes()) if python_arrays else column
    return columns


def telemetry_records(message) -> np.ndarray:
    """The TELEMETRY_DTYPE records of one MotorState (rclpy or rosbags). A recording made before
    a field existed (cur_q_avg) reads with that field NaN."""
    present = [name for name in FIELDS if hasattr(message, name)]
    lengths = {name: len(getattr(message, name)) for name in present}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"MotorState of {message.actuator_name!r}: arrays differ in length: {lengths}")
    records = np.zeros(lengths[FIELDS[0]], dtype=TELEMETRY_DTYPE)
    for name in FIELDS:
        records[name] = np.asarray(getattr(message, name)) if name in lengths else np.nan
    return records


def clock_offset_ns(message) -> int | None:
    """ROS time minus driver time of the message's samples (ns), None while the bridge had no
    stream mapping; None too for a recording made before MotorState carried it."""
    if not getattr(message, "clock_offset_known", False):
        return None
    return int(message.clock_offset_ns)


def sample_times_ns(message, received_ns: int) -> np.ndarray:
    """ROS time (ns) of each sample of one MotorState: driver time plus the bridge's clock
    offset where it is known (exact); else counted back by driver time from received_ns, when
    the last sample was received (off by the batch's delivery delay, which differs per bridge:
    on CoreXY, x and y from two bridges' receipt times left the path by 0.6 mm while a halt kept
    the bridges busy)."""
    times = np.asarray(message.timestamp_us, dtype=np.int64)
    offset = clock_offset_ns(message)
    if offset is not None:
        return times * 1000 + offset
    return received_ns - (times[-1] - times) * 1000 if len(times) else times
