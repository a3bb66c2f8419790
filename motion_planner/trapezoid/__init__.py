"""ROS-free trapezoid planner: junction deviation, bounded streaming look-ahead, closed-form
profiles and a streaming setpoint sampler.

    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=64))
    sampler = SetpointSampler(machine, interval_s=0.001)
    for batch in moves:
        planner.add(batch)
        sampler.add(planner.pop_final())
    planner.finish()
    sampler.add(planner.pop_final())
    while (chunk := sampler.take(50)) is not None:
        ...

load_planner() is this module's entry in the planner registry (motion_planner.planners).
"""
from typing import Mapping

from machine_models.config import MachineConfig
from motion_planner.trapezoid.lookahead import TrapezoidPlanner, plan_moves
from motion_planner.trapezoid.profile import Blocks
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.trapezoid.sampler import SetpointSampler, sample_blocks
from motion_planner.trapezoid.settings import PlannerSettings

__all__ = ["Blocks", "PlannerSettings", "SampleChunk", "SetpointSampler", "TrapezoidPlanner",
           "load_planner", "plan_moves", "sample_blocks"]


def load_planner(machine: MachineConfig, options: Mapping) -> tuple[TrapezoidPlanner, SetpointSampler]:
    """A planner and its sampler for one job. options: sample_interval_s (s, required) and
    buffer_blocks (look-ahead blocks, default PlannerSettings.buffer_size); others are ignored."""
    if "sample_interval_s" not in options:
        raise ValueError("trapezoid planner options: sample_interval_s is required")
    buffer_blocks = options.get("buffer_blocks", PlannerSettings.buffer_size)
    if isinstance(buffer_blocks, bool) or not isinstance(buffer_blocks, int):
        raise ValueError(f"trapezoid planner options: buffer_blocks must be an integer, got {buffer_blocks!r}")
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=buffer_blocks,
                                                        setpoint_interval_s=options["sample_interval_s"]))
    return planner, SetpointSampler(machine, options["sample_interval_s"])
