"""optimizing_planner: the model-based planner of seed 5.6 (motion_planner/optimizer/) on the
planner node base (motion_planner/planner_node.py: topics, QoS, flow control, status, model
adoption). It re-plans a receding horizon at replan_period_s (10 Hz) in the base's worker
thread; the solver compiles at start-up, before the node reports `ready`."""
from __future__ import annotations

from motion_control.ros.parameters import ParamSpec, above, at_least, one_of, within
from motion_control.ros.spin import run
from motion_planner.optimizer.settings import SolverSettings
from motion_planner.planner_node import PlannerNode

_SOLVER = SolverSettings()


class OptimizingPlannerNode(PlannerNode):
    node_name = "optimizing_planner"
    planner_name = "optimizer"
    default_overrides = {"replan_period_s": 0.1}
    planner_specs = (
        ParamSpec("horizon_m", 0.0, "path per receding horizon, m (0: the machine's "
                  "limits.optimizer_horizon_m)", at_least(0.0)),
        ParamSpec("n_points", 1536, "grid points per horizon (fixed shape: one compile)", at_least(16)),
        ParamSpec("max_ds_m", 5e-4, "longest grid step on lines, m", above(0.0)),
        ParamSpec("max_turn_deg", 3.0, "most an arc turns within one grid step, degrees", within(0.1, 90.0)),
        ParamSpec("commit_fraction", 0.8, "most of a horizon committed per solve", within(0.01, 1.0)),
        ParamSpec("solver.iterations", _SOLVER.iterations, "Adam steps per solve", at_least(1)),
        ParamSpec("solver.learning_rate", _SOLVER.learning_rate, "Adam learning rate", above(0.0)),
        ParamSpec("solver.saturation", _SOLVER.saturation, "smooth current bound: softplus (sharp) or "
                  "tanh (the seed's eq. 5.6)", one_of("softplus", "tanh")),
    )


def main(args=None) -> int:
    return run(OptimizingPlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
