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
"""
from motion_planner.trapezoid.lookahead import TrapezoidPlanner, plan_moves
from motion_planner.trapezoid.profile import Blocks
from motion_planner.trapezoid.sampler import SampleChunk, SetpointSampler, sample_blocks
from motion_planner.trapezoid.settings import PlannerSettings

__all__ = ["Blocks", "PlannerSettings", "SampleChunk", "SetpointSampler", "TrapezoidPlanner",
           "plan_moves", "sample_blocks"]
