"""`motion-control status`, `pause`, `resume`, `cancel` and `feed PCT`: operating a job.

status prints the job's JobStatus (/job/status, latched: the current one arrives at once) and the
driver bridges' states from /diagnostics, once or, with --watch, again on every change until
Ctrl-C. pause, resume and cancel call the ingest's /gcode_ingest/<command> (std_srvs/Trigger);
feed PCT calls /gcode_ingest/set_feed_override with PCT/100 (0-200 %: the planners keep every
limit, so a feed beyond reach is simply not reached). Exit 0 when the request was accepted (or
the status was read), 1 when it was refused or nobody answered, 2 for a bad argument.

The text is made by plain functions (status_text, percent_factor), tested without ROS.
"""
from __future__ import annotations

import argparse
import sys
import time

from motion_planner import job_states

INGEST = "/gcode_ingest"
WAIT_S = 30.0           # the latched status and the services show within this on a busy machine (10 s was short)
BRIDGE_WAIT_S = 2.5     # bridges publish /diagnostics every 1 s (and on a change): heard within this
WATCH_PERIOD_S = 0.2


def status_text(status: dict, bridges: dict[str, str]) -> str:
    """The lines `status` prints. status: JobStatus fields (state, job_id, source, progress,
    current_line, total_lines, feed_override, reason, fault); bridges: motor -> service state."""
    state = job_states.NAMES.get(status["state"], str(status["state"]))
    lines = [f"job       {status['job_id'] or '(none)'}: {state}"]
    if status.get("source"):
        lines.append(f"source    {status['source']}")
    line_part = f", line {status['current_line']} of {status['total_lines']}" if status.get("total_lines") else ""
    lines.append(f"progress  {status['progress'] * 100:.1f}%{line_part}")
    lines.append(f"feed      {status['feed_override'] * 100:.0f}%")
    if status.get("reason"):
        label = "paused" if status["state"] == job_states.PAUSED else "reason"
        lines.append(f"{label:<9} {status['reason']}")
    if status.get("fault"):
        lines.append(f"fault     {status['fault']}")
    if bridges:
        lines.append("bridges   " + "  ".join(f"{motor}: {bridges[motor]}" for motor in sorted(bridges)))
    else:
        lines.append("bridges   none heard")
    return "\n".join(lines)


def percent_factor(text: str) -> float:
    """`feed`'s argument: a percentage 0-200 ('150' or '150%') -> the factor 1.5."""
    try:
        percent = float(text.rstrip("%"))
    except ValueError:
        raise ValueError(f"PCT must be a number of percent, got {text!r}") from None
    if not 0.0 <= percent <= 200.0:
        raise ValueError(f"PCT must be within 0 to 200 (percent), got {percent:g}")
    return percent / 100.0


def _fields(message) -> dict:
    return {name: getattr(message, name) for name in
            ("state", "job_id", "source", "progress", "current_line", "total_lines", "feed_override",
             "reason", "fault")}


class _Session:
    """An rclpy node for one command, its context shut down on close."""

    def __init__(self, name: str):
        import rclpy
        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node(name)

    def spin(self, seconds: float) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=seconds)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _watch_status(session: _Session, watch: bool, wait_s: float) -> int:
    from diagnostic_msgs.msg import DiagnosticArray
    from motion_control_msgs.msg import JobStatus
    from motion_control.ros import qos
    heard: dict = {}
    bridges: dict[str, str] = {}

    def on_status(message):
        heard["status"] = _fields(message)

    def on_diagnostics(array):
        for status in array.status:
            values = {item.key: item.value for item in status.values}
            if "motor" in values and status.name.startswith("driver_bridge"):
                bridges[values["motor"]] = status.message

    session.node.create_subscription(JobStatus, "/job/status", on_status, qos.LATCHED)
    session.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    deadline = time.monotonic() + wait_s
    while "status" not in heard and time.monotonic() < deadline:
        session.spin(0.1)
    if "status" not in heard:
        print(f"motion-control status: no /job/status within {wait_s:g} s (is gcode_ingest running?)",
              file=sys.stderr)
        return 1
    end = time.monotonic() + BRIDGE_WAIT_S
    while time.monotonic() < end:
        session.spin(0.1)
    shown = status_text(heard["status"], bridges)
    print(shown, flush=True)
    while watch:
        session.spin(WATCH_PERIOD_S)
        now = status_text(heard["status"], bridges)
        if now != shown:
            print("", now, sep="\n", flush=True)
            shown = now
    return 0


def _call(session: _Session, service: str, service_type, request, wait_s: float):
    client = session.node.create_client(service_type, service)
    if not client.wait_for_service(timeout_sec=wait_s):
        return None
    future = client.call_async(request)
    session.rclpy.spin_until_future_complete(session.node, future, timeout_sec=wait_s)
    return future.result()


def _request(session: _Session, command: str, factor: float | None, wait_s: float) -> int:
    if command == "feed":
        from motion_control_msgs.srv import SetFeedOverride
        response = _call(session, f"{INGEST}/set_feed_override", SetFeedOverride,
                         SetFeedOverride.Request(factor=factor), wait_s)
        accepted = response is not None and response.accepted
    else:
        from std_srvs.srv import Trigger
        response = _call(session, f"{INGEST}/{command}", Trigger, Trigger.Request(), wait_s)
        accepted = response is not None and response.success
    if response is None:
        print(f"motion-control {command}: no answer from {INGEST} within {wait_s:g} s (is the job's graph running?)",
              file=sys.stderr)
        return 1
    print(f"{'ok' if accepted else 'refused'}: {response.message}")
    return 0 if accepted else 1


def _parser(command: str) -> argparse.ArgumentParser:
    descriptions = {"status": "print the job's status and the driver bridges' states",
                    "pause": "feed hold: stop on the path and hold there until resume",
                    "resume": "go on from where the job is paused (an operator's pause or a pause point)",
                    "cancel": "halt on the path, then end the job (CANCELLED)",
                    "feed": "set the feed override, 0-200 % of the program's feeds, within the machine's limits"}
    parser = argparse.ArgumentParser(prog=f"motion-control {command}", description=descriptions[command])
    if command == "status":
        parser.add_argument("--watch", action="store_true", help="print again on every change, until Ctrl-C")
    if command == "feed":
        parser.add_argument("percent", metavar="PCT", help="percent of the program's feeds, 0-200")
    parser.add_argument("--wait", type=float, default=WAIT_S, help=f"seconds to wait for the graph ({WAIT_S:g})")
    return parser


def main(command: str, argv: list[str]) -> int:
    args = _parser(command).parse_args(argv)
    factor = None
    if command == "feed":
        try:
            factor = percent_factor(args.percent)
        except ValueError as error:
            print(f"motion-control feed: {error}", file=sys.stderr)
            return 2
    session = _Session(f"motion_control_{command}")
    try:
        if command == "status":
            return _watch_status(session, args.watch, args.wait)
        return _request(session, command, factor, args.wait)
    except KeyboardInterrupt:
        return 0 if command == "status" else 130
    finally:
        session.close()


def main_status(argv: list[str]) -> int:
    return main("status", argv)


def main_pause(argv: list[str]) -> int:
    return main("pause", argv)


def main_resume(argv: list[str]) -> int:
    return main("resume", argv)


def main_cancel(argv: list[str]) -> int:
    return main("cancel", argv)


def main_feed(argv: list[str]) -> int:
    return main("feed", argv)
