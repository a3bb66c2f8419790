"""trapezoid_planner: the classic baseline (junction deviation + look-ahead over per-axis limits)
on the planner node base (motion_planner/planner_node.py: topics, QoS, flow control, status)."""
from __future__ import annotations

from motion_control.ros.parameters import ParamSpec, at_least
from motion_control.ros.spin import run
from motion_planner.planner_node import PlannerNode


class TrapezoidPlannerNode(PlannerNode):
    node_name = "trapezoid_planner"
    planner_name = "trapezoid"
    planner_specs = (ParamSpec("buffer_blocks", 64, "look-ahead buffer, blocks", at_least(2)),)


def main(args=None) -> int:
    return run(TrapezoidPlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
