"""Limits and settings that reproduce pyGCodeDecode's `junction_deviation` firmware model.

What pyGCodeDecode (planner_block.py, junction_handling.py) does, and how it maps here:
- one acceleration p_acc along the path of every move, e-only moves included: a path
  acceleration cap, with the per-axis limits out of the way;
- its per-axis maximum speeds (vX..vE) are parsed but never applied: unlimited axes here
  unless axis_max_velocity_mm_s is given;
- junction deviation d = 0.414 * jerk^2 / p_acc (its `jerk` is Klipper's square corner
  velocity, with sqrt(2) - 1 rounded), v^2 = p_acc * d * sin(theta/2) / (1 - sin(theta/2)),
  theta from the xyz directions only (so a junction with an e-only move is a stop), direction
  changes under 18 degrees at full speed and over 162 degrees a stop;
- the whole file is its look-ahead: a large buffer here.
"""
from __future__ import annotations

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.trapezoid.limits import replace_limits
from motion_planner.trapezoid.settings import PlannerSettings

MM = 1e-3
PYGCD_JD_FACTOR = 0.414
PYGCD_STRAIGHT_DEG = 18.0
UNLIMITED_M_S = 1e3        # axis limits that never bind
UNLIMITED_M_S2 = 1e6


def matched_settings(machine: MachineConfig, p_acc_mm_s2: float, jerk_mm_s: float,
                     axis_max_velocity_mm_s=None, buffer_size: int = 10_000,
                     ) -> tuple[MachineConfig, PlannerSettings]:
    """(machine, settings) planning like pyGCodeDecode with a preset's p_acc and jerk."""
    n = machine.n_axes
    velocity = (np.full(n, UNLIMITED_M_S) if axis_max_velocity_mm_s is None
                else np.asarray(axis_max_velocity_mm_s, float)[:n] * MM)
    machine = replace_limits(
        machine, max_velocity_m_s=velocity, max_accel_m_s2=np.full(n, UNLIMITED_M_S2),
        actuator_max_velocity_rad_s=np.zeros(machine.n_actuators),
        actuator_max_accel_rad_s2=np.zeros(machine.n_actuators),
        junction_deviation_m=PYGCD_JD_FACTOR * jerk_mm_s ** 2 / p_acc_mm_s2 * MM,
        square_corner_velocity_m_s=0.0)
    settings = PlannerSettings(
        buffer_size=buffer_size, path_accel_m_s2=p_acc_mm_s2 * MM, junction_with_e=False,
        straight_below_deg=PYGCD_STRAIGHT_DEG, reversal_above_deg=180.0 - PYGCD_STRAIGHT_DEG)
    return machine, settings
