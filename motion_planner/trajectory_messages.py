"""TargetTrajectory <-> MoveBatch. Message types only; no rclpy, so it is tested directly."""
from __future__ import annotations

import numpy as np
from motion_control_msgs.msg import TargetTrajectory

from motion_planner.ingest.moves import AXES, MoveBatch


def to_message(moves: MoveBatch, job_id: str, sequence: int, end_of_job: bool,
               axis_names: tuple[str, ...]) -> TargetTrajectory:
    """A chunk as a polyline over the machine's axes (the e column only if the machine has one)."""
    columns = [AXES.index(name) for name in axis_names]
    message = TargetTrajectory(job_id=job_id, sequence=sequence, end_of_job=end_of_job)
    message.axis_names = list(axis_names)
    if len(moves):
        vertices = np.vstack([moves.start[:1], moves.end])[:, columns]
        message.points = vertices.ravel().tolist()
    message.feed_limit = moves.feed.tolist()
    message.rapid = moves.rapid.tolist()
    message.current_scale = moves.current_scale.tolist()
    message.didt_scale = moves.didt_scale.tolist()
    message.dwell_s = moves.dwell.tolist()
    message.source_line = moves.line.astype(np.uint32).tolist()
    return message


def from_message(message: TargetTrajectory) -> MoveBatch:
    n = len(message.feed_limit)
    if n == 0:
        return MoveBatch.empty()
    names = list(message.axis_names)
    unknown = [name for name in names if name not in AXES]
    if unknown:
        raise ValueError(f"TargetTrajectory axis names {unknown} are not among {AXES}")
    vertices = np.asarray(message.points, dtype=np.float64)
    if vertices.size != (n + 1) * len(names):
        raise ValueError(f"TargetTrajectory {message.sequence}: {vertices.size} point values for "
                         f"{n} segments over {len(names)} axes")
    full = np.zeros((n + 1, len(AXES)))
    full[:, [AXES.index(name) for name in names]] = vertices.reshape(n + 1, len(names))
    return MoveBatch.from_arrays(
        full[:-1], full[1:], np.asarray(message.feed_limit), rapid=list(message.rapid),
        dwell=list(message.dwell_s), line=list(message.source_line),
        current_scale=list(message.current_scale), didt_scale=list(message.didt_scale))
