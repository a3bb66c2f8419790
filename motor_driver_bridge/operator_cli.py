"""`motion-control estop` and `motion-control reset`: the operator's stop and acknowledgement.

estop publishes true on /emergency_stop (latched: a bridge that starts while this publisher
lives stops too) and calls every bridge's /motors/<m>/estop, so the stop does not depend on
the publisher outliving the command; estop --motor M calls only that bridge's service. reset publishes false on /emergency_stop, then calls
/motors/<m>/reset of every bridge (or of --motor M): each sets its driver up again; a holding
gravity-loaded driver keeps its position. --release-hold calls /motors/<m>/release_hold
instead: the held driver lets go (a Z bed without a brake falls). Exit 0 when every bridge
accepted, 1 when one refused or none answered.
"""
from __future__ import annotations

import argparse
import sys
import time

DISCOVERY_S = 20.0         # the graph's services become visible within this
# No new bridge this long: all are found. Longer than Fast DDS's 3 s participant announcement
# period: a bridge that missed this process's first announcements shows only at its next one.
STABLE_S = 5.0
CALL_TIMEOUT_S = 5.0
LATCH_CLEAR_RETRIES = 10   # a bridge may get the reset before the false on /emergency_stop
RETRY_S = 0.2


def bridge_motors(node, wanted: str | None, service: str) -> list[str]:
    """Motors whose bridge offers /motors/<m>/<service> (std_srvs/srv/Trigger): the named one
    as soon as it shows, else every one found once the set stayed the same for STABLE_S
    (discovery brings the bridges in one by one) and there are as many as bridge nodes seen
    (driver_bridge_<m>, or unnamed driver_bridge ones), within DISCOVERY_S: on a loaded machine a
    node's services can show seconds after the node, and a reset must not leave one bridge out."""
    import rclpy
    from motion_control.graph import BRIDGE_NODE
    start = changed = time.monotonic()
    found: list[str] = []
    while True:
        now_found = sorted(name.split("/")[2] for name, types in node.get_service_names_and_types()
                           if name.startswith("/motors/") and name.endswith(f"/{service}")
                           and "std_srvs/srv/Trigger" in types and name.count("/") == 3)
        if wanted is not None:
            now_found = [m for m in now_found if m == wanted]
            if now_found:
                return now_found
        bridges = [name for name, _ in node.get_node_names_and_namespaces() if name.startswith(BRIDGE_NODE)]
        now = time.monotonic()
        if now_found != found:
            found, changed = now_found, now
        if (found and len(found) >= len(bridges) and now - changed >= STABLE_S) or now - start >= DISCOVERY_S:
            return found
        rclpy.spin_once(node, timeout_sec=0.1)


def call(node, motor: str, service: str):
    """The Trigger response of /motors/<motor>/<service>, None when it did not answer."""
    import rclpy
    from std_srvs.srv import Trigger
    client = node.create_client(Trigger, f"/motors/{motor}/{service}")
    try:
        if not client.wait_for_service(timeout_sec=CALL_TIMEOUT_S):
            return None
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future, timeout_sec=CALL_TIMEOUT_S)
        return future.result()
    finally:
        node.destroy_client(client)


def publish_estop(node, value: bool) -> None:
    """Latched: the node keeps the publisher (and its last value) until it is destroyed."""
    from std_msgs.msg import Bool
    from motion_control.ros import qos
    node.create_publisher(Bool, "/emergency_stop", qos.LATCHED).publish(Bool(data=value))


def run(args, what: str) -> int:
    import rclpy
    rclpy.init()
    node = rclpy.create_node(f"motion_control_{what}")
    try:
        service = {"estop": "estop", "reset": "reset", "release": "release_hold"}[what]
        # the topic is the fast path (every bridge that hears it stops, no discovery of services
        # needed); estop --motor stops that motor only; a release leaves the latch as it is
        if what == "reset" or (what == "estop" and args.motor is None):
            publish_estop(node, what == "estop")
        motors = bridge_motors(node, args.motor, service)
        if not motors:
            target = f"motor {args.motor}" if args.motor else "any motor"
            print(f"motion-control {args.command}: no driver bridge offers /motors/<m>/{service} for {target}",
                  file=sys.stderr)
            return 1
        failed = 0
        for motor in motors:
            response = call(node, motor, service)
            for _ in range(LATCH_CLEAR_RETRIES if what == "reset" else 0):
                if response is None or response.success or "/emergency_stop" not in response.message:
                    break
                rclpy.spin_once(node, timeout_sec=RETRY_S)
                response = call(node, motor, service)
            if response is None:
                print(f"{motor}: no answer from /motors/{motor}/{service}")
                failed += 1
                continue
            print(f"{motor}: {'ok' if response.success else 'refused'}: {response.message}")
            failed += not response.success
        return 1 if failed else 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main_estop(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="motion-control estop", description=__doc__.split("\n\n")[0])
    parser.add_argument("--motor", help="only this motor's bridge, through its service (default: every "
                                        "bridge, through /emergency_stop and the services)")
    args = parser.parse_args(argv)
    args.command = "estop"
    return run(args, "estop")


def main_reset(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="motion-control reset",
        description="acknowledge a fault or an emergency stop: the drivers are set up again")
    parser.add_argument("--motor", help="only this motor's bridge (default: every bridge found)")
    parser.add_argument("--release-hold", action="store_true",
                        help="let a driver that holds after a fault go instead (DISABLE: a Z bed without a brake falls)")
    args = parser.parse_args(argv)
    args.command = "reset"
    return run(args, "release" if args.release_hold else "reset")
