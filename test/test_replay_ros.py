"""bag_replay as a process: every message on its recorded topic, in order, with its recorded
spacing divided by the rate, each topic offered with its recorded QoS. Timing is checked only
in the direction load cannot break: a message never goes out before its time."""
import time

import numpy as np
import pytest
from motion_control_msgs.msg import SetpointChunk
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import String
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

from motion_control.ros import qos
from model_fitting.recording_io import SETPOINT_TYPE, setpoint_chunk_messages
from recording.reader import BagReader
from recording.replay import recorded_qos
from recording.writer import INFINITE, MACHINE_TOPIC, BagWriter
from ros_helpers import WAIT_S, RosNode, fresh_domain_id, start_node, stop_process

REPLAY = "recording.bag_replay_node"
SPACING_S = 0.1
CHUNKS = 12
START_NS = 1_700_000_000 * 10**9
RELIABLE_QOS = Qos(QosHistory.KEEP_LAST, 64, QosReliability.RELIABLE, QosDurability.VOLATILE, INFINITE, INFINITE,
                   QosLiveliness.AUTOMATIC, INFINITE, False)


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "bag"
    with BagWriter(path) as writer:
        writer.store_machine("machine: replayed", "replayed", "test", START_NS)    # a latched topic
        writer.add_topic("/planner/setpoints", SETPOINT_TYPE, [RELIABLE_QOS])
        zeros = np.zeros((CHUNKS * 50, 1))
        chunks = setpoint_chunk_messages(writer.typestore, "replayed", START_NS, 0.002, ["a"], zeros, zeros, zeros)
        for k, (_, chunk) in enumerate(chunks):
            writer.write_message("/planner/setpoints", chunk, START_NS + int((k + 1) * SPACING_S * 1e9))
    return path


def test_recorded_qos_is_what_the_publishers_offered(short_bag):
    with BagReader(short_bag) as reader:
        found = recorded_qos(reader)
    assert found[MACHINE_TOPIC].transient_local and found[MACHINE_TOPIC].reliable
    assert not found["/planner/setpoints"].transient_local and found["/planner/setpoints"].depth == 64


@pytest.mark.parametrize("rate", [1.0, 3.0])
def test_replay_keeps_order_spacing_and_qos(short_bag, tmp_path, rate):
    domain = fresh_domain_id()
    with RosNode(domain, "replay_listener") as ros:
        arrivals, statuses = [], []
        ros.node.create_subscription(SetpointChunk, "/planner/setpoints",
                                     lambda m: arrivals.append((m.sequence, time.monotonic())), qos.SETPOINTS)
        process = start_node(REPLAY, {"bag": str(short_bag), "rate": rate, "start_delay_s": 5.0}, domain,
                             tmp_path / "replay.log")
        try:
            ros.wait_for_topic(MACHINE_TOPIC)
            # a late joiner gets the latched text: the topic is offered transient local, as recorded
            info = ros.node.get_publishers_info_by_topic(MACHINE_TOPIC)[0].qos_profile
            assert info.durability == DurabilityPolicy.TRANSIENT_LOCAL
            assert ros.node.get_publishers_info_by_topic("/planner/setpoints")[0].qos_profile.reliability \
                == ReliabilityPolicy.RELIABLE
            ros.node.create_subscription(String, MACHINE_TOPIC, lambda m: statuses.append(m.data), qos.LATCHED)
            ros.spin_until(lambda: len(arrivals) == CHUNKS and statuses, "every replayed chunk")
            assert process.wait(timeout=WAIT_S) == 0
        finally:
            stop_process(process)
    assert [sequence for sequence, _ in arrivals] == list(range(CHUNKS))
    assert statuses == ["machine: replayed"]
    times = np.array([t for _, t in arrivals])
    expected = np.arange(CHUNKS) * SPACING_S / rate
    # never early: each chunk at least its recorded spacing (over the rate) after the first,
    # less the first one's own delivery jitter
    assert np.all(times - times[0] >= expected - 0.02)
    assert "played 13 messages" in (tmp_path / "replay.log").read_text()


def test_replay_refuses_a_missing_bag(tmp_path):
    domain = fresh_domain_id()
    process = start_node(REPLAY, {"bag": str(tmp_path / "none")}, domain, tmp_path / "replay.log")
    assert process.wait(timeout=WAIT_S) == 2
    assert "bag: " in (tmp_path / "replay.log").read_text()
