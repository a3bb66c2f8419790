"""`motion-control echo TOPIC`: print a topic's messages as YAML, `---` after each, like
`ros2 topic echo` (ros2cli is not on PyPI, and rosidl_runtime_py, its YAML converter, is not in
the venv either, hence the small converter here).

Waits for the topic to appear, takes its type from the graph, subscribes with a QoS every
publisher can serve (so latched topics deliver their last value), and stops after --count
messages, on SIGINT (exit 0) or when --timeout seconds pass with nothing new (exit 1).
"""
from __future__ import annotations

import argparse
import array
import os
import re
import sys
import time

import numpy as np
import yaml

_ELEMENT_TYPE = re.compile(r"^sequence<(.+?)(?:, \d+)?>$|^(.+?)\[\d*\]$")


def element_type(type_name: str) -> str:
    """'sequence<double>' -> 'double', 'double[3]' -> 'double'; other names unchanged."""
    match = _ELEMENT_TYPE.match(type_name)
    return next((group for group in match.groups() if group), type_name) if match else type_name


def _is_message(value) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _plain(value, type_name: str, no_arr: bool):
    if _is_message(value):
        return message_to_plain(value, no_arr)
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        if no_arr:
            return f"<sequence type: {element_type(type_name)}, length: {len(value)}>"
        return [_plain(item, element_type(type_name), no_arr) for item in value]
    if isinstance(value, bytes):  # byte / char fields come as 1-byte bytes
        return int.from_bytes(value, "little") if len(value) == 1 else list(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def message_to_plain(message, no_arr: bool = False) -> dict:
    """A generated ROS message as nested dicts and lists of plain values, in field order."""
    return {name: _plain(getattr(message, name), type_name, no_arr)
            for name, type_name in message.get_fields_and_field_types().items()}


def message_to_yaml(message, no_arr: bool = False, flow_style: bool = False) -> str:
    """YAML text of a message; flow_style puts lists and mappings of plain values on one line."""
    return yaml.safe_dump(message_to_plain(message, no_arr), sort_keys=False, allow_unicode=True,
                          default_flow_style=None if flow_style else False, width=100)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="motion-control echo",
                                     description="Print a topic's messages as YAML, like ros2 topic echo.")
    parser.add_argument("topic", help="topic name, e.g. /job/status")
    parser.add_argument("--count", type=int, help="exit after this many messages")
    parser.add_argument("--timeout", type=float,
                        help="exit 1 when this many s pass without the topic appearing or a new message")
    parser.add_argument("--no-arr", action="store_true", help="print arrays as their type and length")
    parser.add_argument("--flow-style", action="store_true", help="print short lists inline: [1.0, 2.0]")
    args = parser.parse_args(argv)
    if args.count is not None and args.count < 1:
        parser.error("--count must be at least 1")
    if args.timeout is not None and args.timeout <= 0:
        parser.error("--timeout must be > 0")
    if not args.topic.startswith("/"):
        args.topic = "/" + args.topic
    return args


class _Echo:
    """Prints messages and keeps the stop conditions."""

    def __init__(self, args, stop):
        self.args = args
        self.stop = stop
        self.received = 0
        self.deadline = None
        self.timed_out = False
        self.renew_deadline()

    def renew_deadline(self) -> None:
        if self.args.timeout is not None:
            self.deadline = time.monotonic() + self.args.timeout

    def done(self) -> bool:
        if self.deadline is not None and time.monotonic() > self.deadline:
            self.timed_out = True
        counted = self.args.count is not None and self.received >= self.args.count
        return self.stop.is_set() or counted or self.timed_out

    def print_message(self, message) -> None:
        text = message_to_yaml(message, self.args.no_arr, self.args.flow_style)
        sys.stdout.write(f"{text}---\n")
        sys.stdout.flush()
        self.received += 1
        self.renew_deadline()


def _echo(node, args, echo: _Echo) -> int:
    from motion_control.ros.message_types import message_class
    from motion_control.ros.qos import subscription_qos
    from motion_control.ros.spin import spin_until

    offers = []

    def appeared() -> bool:
        offers[:] = node.get_publishers_info_by_topic(args.topic)
        return bool(offers) or echo.done()

    spin_until(node, appeared)
    if not offers:
        return _finish(echo, f"{args.topic} did not appear")
    msgtype = offers[0].topic_type
    if len({offer.topic_type for offer in offers}) > 1:
        print(f"echo: {args.topic} has several types; using {msgtype}", file=sys.stderr)
    try:
        msg_class = message_class(msgtype)
    except (ImportError, AttributeError, ValueError) as error:
        print(f"echo: cannot import {msgtype}: {error}", file=sys.stderr)
        return 1
    qos = subscription_qos([offer.qos_profile for offer in offers])
    node.create_subscription(msg_class, args.topic, echo.print_message, qos)
    echo.renew_deadline()
    spin_until(node, echo.done)
    return _finish(echo, f"no message on {args.topic}")


def _finish(echo: _Echo, what: str) -> int:
    if echo.timed_out and not echo.stop.is_set():
        print(f"echo: {what} within {echo.args.timeout:g} s", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from motion_control.ros.spin import stop_on_signals

    echo = _Echo(args, stop_on_signals())
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"motion_control_echo_{os.getpid()}")
    try:
        return _echo(node, args, echo)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
