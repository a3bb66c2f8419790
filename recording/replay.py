"""Playing a recording back: the schedule (when each message goes out) and the QoS each topic
was offered with, apart from the node that publishes (bag_replay_node), so both are tested
without ROS.

Timing: message i of the bag (receive time t_i) goes out at start + (t_i - t_0) / rate on the
replaying host's monotonic clock; never earlier (a replay that ran early would squeeze the
stream); when the host falls behind, messages go out as fast as it can until it catches up,
in their recorded order.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

from rosbags.interfaces import QosDurability, QosReliability

from recording.reader import BagReader

DEFAULT_DEPTH = 10          # what rosbag2 play offers a topic recorded without QoS profiles


@dataclass(frozen=True)
class TopicQos:
    reliable: bool
    transient_local: bool
    depth: int


@dataclass(frozen=True)
class Scheduled:
    offset_s: float             # after the replay's start, at rate 1
    topic: str
    msgtype: str
    timestamp_ns: int           # receive time in the recording
    data: bytes                 # CDR, as recorded


def recorded_qos(reader: BagReader) -> dict[str, TopicQos]:
    """The QoS to offer per topic: reliable only if every recorded publisher offered it, transient
    local likewise (as rosbag2 play adapts); depth at least the recorded history depth."""
    qos = {}
    for topic, profiles in reader.offered_qos().items():
        if not profiles:
            qos[topic] = TopicQos(True, False, DEFAULT_DEPTH)
            continue
        qos[topic] = TopicQos(all(p.reliability == QosReliability.RELIABLE for p in profiles),
                              all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles),
                              max(DEFAULT_DEPTH, *(int(p.depth) for p in profiles)))
    return qos


def schedule(reader: BagReader, topics=None) -> Iterator[Scheduled]:
    """Every message (of topics, or all) with its offset from the bag's first, in recorded
    order, read as it is needed (a long recording is never all in memory)."""
    first = reader.start_ns
    for topic, msgtype, stamp, data in reader.raw_messages(topics):
        yield Scheduled((stamp - first) * 1e-9, topic, msgtype, stamp, bytes(data))


def due_s(entry: Scheduled, rate: float) -> float:
    """When (s after the start, on the replaying host's clock) the entry goes out."""
    return entry.offset_s / rate
