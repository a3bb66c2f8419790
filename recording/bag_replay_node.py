"""bag_replay: plays a recording back onto its topics, with its original timing.

Every message of the bag (or of `topics`) goes out on its recorded topic, in its recorded type
(the CDR bytes as recorded, never re-encoded), at its recorded time offset divided by `rate`,
each topic offered with the QoS its recorded publishers offered (recording.replay). With
`publish_clock`, /clock (rosgraph_msgs/Clock) carries each message's recorded receive time
just before it goes out, so nodes with use_sim_time see the recording's time. The node exits
(code 0) when the recording is played, or at SIGINT/SIGTERM.

What it offers is what `ros2 bag play` offers (same topics, types, QoS and timing), so that
model_fitter, fed by either, runs the same refit as on live data.
"""
from __future__ import annotations

import re
import sys
import threading
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from motion_control.ros.message_types import message_class
from motion_control.ros.parameters import ParameterError, ParamSpec, above, at_least, declare, non_empty
from motion_control.ros.spin import spin_until, stop_on_signals
from recording.reader import BagReader, NotABagError
from recording.replay import due_s, recorded_qos, schedule
from recording.topics import TopicFilter

SPECS = [
    ParamSpec("bag", "", "the recording to play (a rosbag2 directory)", non_empty, True),
    ParamSpec("rate", 1.0, "playback speed factor (2.0: twice as fast)", above(0.0), True),
    ParamSpec("publish_clock", False, "publish /clock with the recorded times", None, True),
    ParamSpec("topics", ["/**"], "topics to play: names, globs (* = one name segment, ** = any) or re:<regex>",
              None, True),
    ParamSpec("start_delay_s", 1.0, "wait before the first message, s: lets subscribers match", at_least(0.0), True),
]


def _check(values: dict) -> str | None:
    try:
        with BagReader(values["bag"]) as reader:
            known = list(reader.topics())
    except (NotABagError, OSError) as error:
        return f"bag: {error}"
    try:
        chosen = TopicFilter(values["topics"])
    except (ValueError, re.error) as error:
        return f"topics: {error}"
    return None if any(chosen.matches(t) for t in known) else f"topics: {values['topics']} match no topic of the recording"


def qos_profile(recorded) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=recorded.depth,
                      reliability=ReliabilityPolicy.RELIABLE if recorded.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if recorded.transient_local
                      else DurabilityPolicy.VOLATILE)


class BagReplayNode(Node):
    def __init__(self):
        super().__init__("bag_replay")
        self.values = declare(self, SPECS, extra_check=_check)
        self.reader = BagReader(self.values["bag"]).open()
        chosen = TopicFilter(self.values["topics"])
        self.topics = [topic for topic in self.reader.topics() if chosen.matches(topic)]
        qos = recorded_qos(self.reader)
        types = self.reader.topics()
        self.publishers_by_topic = {topic: self.create_publisher(message_class(types[topic].msgtype), topic,
                                                                 qos_profile(qos[topic])) for topic in self.topics}
        self.clock_publisher = self.create_publisher(Clock, "/clock", 10) if self.values["publish_clock"] else None
        self.finished = threading.Event()
        self.stopping = threading.Event()
        self.latest_s = 0.0             # how late the latest message went out, s
        self.played = 0
        self.thread = threading.Thread(target=self._play, daemon=True)
        self.thread.start()

    def _play(self) -> None:
        rate = self.values["rate"]
        if self.stopping.wait(self.values["start_delay_s"]):
            return
        start = time.monotonic()
        last_clock = None
        worst = 0.0
        for entry in schedule(self.reader, self.topics):
            wait = start + due_s(entry, rate) - time.monotonic()
            if wait > 0.0 and self.stopping.wait(wait):
                break
            if self.stopping.is_set():
                break
            if self.clock_publisher is not None and entry.timestamp_ns != last_clock:
                stamp = Clock()
                stamp.clock.sec, stamp.clock.nanosec = divmod(entry.timestamp_ns, 10**9)
                self.clock_publisher.publish(stamp)
                last_clock = entry.timestamp_ns
            self.publishers_by_topic[entry.topic].publish(entry.data)
            self.played += 1
            worst = max(worst, time.monotonic() - start - due_s(entry, rate))
        self.get_logger().info(f"played {self.played} messages at rate {rate:g} in {time.monotonic() - start:.2f} s; "
                               f"latest message {worst * 1e3:.1f} ms behind its time")
        self.finished.set()

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=5.0)
        self.reader.close()


def main(args=None) -> int:
    """Like motion_control.ros.spin.run, but done when the recording is played."""
    stop = stop_on_signals()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = BagReplayNode()
        spin_until(node, lambda: stop.is_set() or node.finished.is_set())
        if node.finished.is_set():
            time.sleep(0.5)     # let the last messages leave before the publishers go
    except ParameterError as error:
        print(f"refused parameter: {error}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
