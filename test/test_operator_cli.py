"""motion-control estop / reset find every bridge: a bridge node seen before its services is
waited for (on a loaded machine DDS shows a node's services seconds after the node)."""
from __future__ import annotations

import pytest
import rclpy

from motor_driver_bridge import operator_cli

TRIGGER = ["std_srvs/srv/Trigger"]


@pytest.fixture
def clock(monkeypatch):
    """A clock that moves only when the search spins: [seconds]."""
    now = [0.0]
    monkeypatch.setattr(operator_cli.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(rclpy, "spin_once", lambda node, timeout_sec: now.__setitem__(0, now[0] + timeout_sec))
    return now


class SlowGraph:
    """Bridges a, b and z from the start; a's reset service shows only from the 40th look."""

    def __init__(self):
        self.looks = 0

    def get_node_names_and_namespaces(self):
        return [("driver_bridge_a", "/"), ("driver_bridge_b", "/"), ("driver_bridge_z", "/"), ("gcode_ingest", "/")]

    def get_service_names_and_types(self):
        self.looks += 1
        motors = ["b", "z"] + (["a"] if self.looks >= 40 else [])
        return [(f"/motors/{m}/reset", TRIGGER) for m in motors] + [("/motors/b/estop", TRIGGER)]


def test_a_bridge_node_whose_service_shows_late_is_not_left_out(clock):
    graph = SlowGraph()
    assert operator_cli.bridge_motors(graph, None, "reset") == ["a", "b", "z"]
    assert graph.looks >= 40 + operator_cli.STABLE_S / 0.1 - 1     # then stable for STABLE_S
    assert operator_cli.bridge_motors(SlowGraph(), "z", "reset") == ["z"]   # a named one at once


def test_without_every_bridge_the_search_ends_at_the_discovery_limit(clock):
    assert operator_cli.bridge_motors(SlowGraph(), None, "estop") == ["b"]
    assert clock[0] >= operator_cli.DISCOVERY_S


class UnnamedBridges(SlowGraph):
    """Three bridges started without a node name (all driver_bridge), a's service late."""

    def get_node_names_and_namespaces(self):
        return [("driver_bridge", "/")] * 3


def test_unnamed_bridge_nodes_are_counted(clock):
    assert operator_cli.bridge_motors(UnnamedBridges(), None, "reset") == ["a", "b", "z"]
