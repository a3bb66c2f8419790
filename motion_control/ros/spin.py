"""Run a node until SIGINT or SIGTERM, then shut down cleanly (exit code 0).

rclpy installs its own SIGINT handler; SIGTERM (what process managers and `motion-control run`
send) is routed to the same path so that nodes close files and stop timers either way.
"""
from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from motion_control.ros.parameters import ParameterError


def run(node_factory, args=None) -> int:
    rclpy.init(args=args)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    try:
        node = node_factory()
        rclpy.spin(node)
    except ParameterError as error:
        print(f"refused parameter: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
