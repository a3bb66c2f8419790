"""bag_recorder: records the stack's topics into a rosbag2 bag (what `ros2 bag record` does, which
the PyPI ROS wheels lack), with the machine configuration stored in the bag.

    bag_recorder --ros-args -p output:=runs/x/bag -p machine:=corexy_printer

Topics are found in the graph every discovery_period_s; each is subscribed raw (CDR bytes go
straight into the bag) with a QoS its publishers can serve (transient_local for latched ones).
SIGINT or SIGTERM closes the bag and exits 0. The bag is flushed once a second, so after a
SIGKILL `python -m recording.recover` rescues everything up to the last second.
"""
from __future__ import annotations

import functools
import os
import sys

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from machine_models.config import ConfigError, load_machine
from motion_control.ros.diagnostics import OK, DiagnosticsPublisher
from motion_control.ros.message_types import message_class
from motion_control.ros.parameters import ParamSpec, declare, non_empty, one_of, within
from motion_control.ros.qos import served_by_all, subscription_qos
from motion_control.ros.spin import run
from recording.topics import DEFAULT_TOPICS, TopicFilter
from recording.writer import DESCRIPTION_KEY, MACHINE_TOPIC, STORAGES, BagWriter

NODE_NAME = "bag_recorder"
REPORT_PERIOD_S = 1.0  # diagnostics and flush to disk


def _new_directory(value) -> str | None:
    if non_empty(value):
        return "required: the bag directory to create"
    if os.path.exists(value):
        return f"{value} exists already; a recording never overwrites"
    return None


def _topic_patterns(value) -> str | None:
    try:
        TopicFilter(value)
    except ValueError as error:
        return str(error)
    return None


def _machine(value) -> str | None:
    if not isinstance(value, str):
        return f"must be a machine name or YAML path, got {value!r}"
    if not value:
        return None
    try:
        load_machine(value)
    except ConfigError as error:
        return str(error)
    return None


SPECS = (
    ParamSpec("output", "", "bag directory to create (must not exist)", _new_directory, read_only=True),
    ParamSpec("storage", "mcap", "bag storage: mcap | sqlite3", one_of(*STORAGES), read_only=True),
    ParamSpec("topics", list(DEFAULT_TOPICS),
              "topics to record: names, globs (* = one name segment, ** = any) or re:<regex>",
              _topic_patterns),
    ParamSpec("machine", "", "machine name or YAML path, stored in the bag ('' = none)", _machine,
              read_only=True),
    ParamSpec("description", "", "a line for the bag's metadata (default: made from the parameters)",
              read_only=True),
    ParamSpec("discovery_period_s", 0.5, "how often the graph is searched for new topics, s",
              within(0.05, 60.0)),
)


def describe_qos(profile: QoSProfile) -> str:
    return f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}"


def _qos_time(duration) -> QosTime:
    return QosTime(*divmod(duration.nanoseconds, 10**9))


def rosbags_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags writes it into the bag (the enum values are rmw's)."""
    return Qos(QosHistory(int(profile.history)), profile.depth, QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), _qos_time(profile.deadline),
               _qos_time(profile.lifespan), QosLiveliness(int(profile.liveliness)),
               _qos_time(profile.liveliness_lease_duration), profile.avoid_ros_namespace_conventions)


class BagRecorder(Node):
    def __init__(self):
        super().__init__(NODE_NAME)
        self.settings = declare(self, SPECS)
        self.filter = TopicFilter(self.settings["topics"])
        self.recording: dict[str, object] = {}  # topic: raw subscription
        self.recording_qos: dict[str, QoSProfile] = {}
        self.ignored: set[str] = set()  # topics whose type cannot be recorded (warned once)
        self.writer = BagWriter(self.settings["output"], self.settings["storage"]).open()
        self._store_machine_and_description()
        self.diagnostics = DiagnosticsPublisher(self)
        self.add_post_set_parameters_callback(self._apply)
        self.discovery_timer = self.create_timer(self.settings["discovery_period_s"], self.discover)
        self.create_timer(REPORT_PERIOD_S, self.report)
        self.discover()

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _store_machine_and_description(self) -> None:
        name = "none"
        if self.settings["machine"]:
            machine = load_machine(self.settings["machine"])
            with open(machine.source, encoding="utf-8") as stream:
                self.writer.store_machine(stream.read(), machine.name, machine.source, self._now_ns())
            name = machine.name
        description = self.settings["description"] or (
            f"motion_control recording; machine {name}; topics {', '.join(self.filter.patterns)}")
        self.writer.set_custom_data(DESCRIPTION_KEY, description)
        self.get_logger().info(
            f"recording to {self.writer.path} ({self.writer.storage}), machine {name}, "
            f"topics {', '.join(self.filter.patterns)}")

    def _apply(self, parameters) -> None:
        """Take accepted run-time changes of topics and discovery_period_s."""
        for parameter in parameters:
            if parameter.name == "topics":
                self.filter = TopicFilter(parameter.value)
                self.ignored.clear()
                for topic in [t for t in self.recording if not self.filter.matches(t)]:
                    self.destroy_subscription(self.recording.pop(topic))
                    self.get_logger().info(f"no longer recording {topic}")
            elif parameter.name == "discovery_period_s":
                self.destroy_timer(self.discovery_timer)
                self.discovery_timer = self.create_timer(parameter.value, self.discover)

    def discover(self) -> None:
        """Subscribe to every new matching topic that has a publisher."""
        for topic, _types in self.get_topic_names_and_types():
            if topic in self.ignored or topic == MACHINE_TOPIC or not self.filter.matches(topic):
                continue
            offers = self.get_publishers_info_by_topic(topic)
            if not offers:
                continue  # only subscribers so far: no publisher QoS to match yet
            if topic in self.recording:
                self._keep_compatible(topic, offers)
            else:
                self._start(topic, offers)

    def _start(self, topic: str, offers) -> None:
        msgtype = offers[0].topic_type
        if len({offer.topic_type for offer in offers}) > 1:
            self.get_logger().warning(f"{topic} is published with several types; recording {msgtype}")
        try:
            msg_class = message_class(msgtype)
            self.writer.add_topic(topic, msgtype, [rosbags_qos(offer.qos_profile) for offer in offers])
        except (ImportError, AttributeError, LookupError, ValueError) as error:
            self.get_logger().warning(f"not recording {topic} ({msgtype}): {error}")
            self.ignored.add(topic)
            return
        self._subscribe(topic, msg_class, subscription_qos([offer.qos_profile for offer in offers]))
        self.get_logger().info(f"recording {topic} ({msgtype}; {describe_qos(self.recording_qos[topic])})")

    def _keep_compatible(self, topic: str, offers) -> None:
        """A new publisher that cannot serve our QoS (best effort, or volatile on a latched
        topic) would never reach us: subscribe again with what all publishers offer."""
        profiles = [offer.qos_profile for offer in offers]
        if served_by_all(self.recording_qos[topic], profiles):
            return
        self.destroy_subscription(self.recording.pop(topic))
        msg_class = message_class(self.writer.stats[topic].msgtype)
        self._subscribe(topic, msg_class, subscription_qos(profiles))
        self.get_logger().warning(f"{topic}: a publisher offers less; now {describe_qos(self.recording_qos[topic])}")

    def _subscribe(self, topic: str, msg_class, qos: QoSProfile) -> None:
        callback = functools.partial(self._on_message, topic)
        self.recording[topic] = self.create_subscription(msg_class, topic, callback, qos, raw=True)
        self.recording_qos[topic] = qos

    def _on_message(self, topic: str, data: bytes) -> None:
        # Stamped with the node clock on arrival, as rosbag2's recorder does. (The middleware's
        # receive time would need a MessageInfo callback, which rclpy 7.1.5's EventsExecutor,
        # the one motion_control.ros.spin uses, fails on with a SystemError.)
        self.writer.write(topic, data, self._now_ns())

    def report(self) -> None:
        """Once a second: flush the bag to disk and publish what was written."""
        self.writer.flush()
        values = {"output": str(self.writer.path), "storage": self.writer.storage,
                  "messages": self.writer.message_count,
                  "bytes": sum(stats.bytes for stats in self.writer.stats.values())}
        for topic, stats in self.writer.stats.items():
            values[f"{topic} messages"] = stats.messages
            values[f"{topic} bytes"] = stats.bytes
        message = f"{self.writer.message_count} messages on {len(self.writer.stats)} topics"
        self.diagnostics.publish(OK, message, values)

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml); the node can still be destroyed afterwards."""
        if not self.writer.is_open:
            return
        self.writer.close()
        self.get_logger().info(f"closed {self.writer.path}: {self.writer.message_count} messages "
                               f"on {len(self.writer.stats)} topics")


def main(argv: list[str] | None = None) -> int:
    return run(BagRecorder, argv)


if __name__ == "__main__":
    sys.exit(main())
