"""The optimizing planner (seed 5.6): speeds along the path chosen so that the motor currents
the models require stay inside what the motors and drivers deliver."""

from motion_planner.optimizer.planner import load_planner  # the planner registry's entry

__all__ = ["load_planner"]
