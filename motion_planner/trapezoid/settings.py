"""Planner settings beyond the machine's limits (machine.limits holds the physical ones)."""
from __future__ import annotations

import math
from dataclasses import dataclass

# GRBL treats |cos| > 0.999999 as exactly straight or exactly reversed.
GRBL_STRAIGHT_DEG = math.degrees(math.acos(0.999999))


@dataclass(frozen=True)
class PlannerSettings:
    """buffer_size: look-ahead blocks (GRBL 16-36, Marlin 16-64).

    junction_deviation_m: None takes machine.limits (square_corner_velocity_m_s when > 0,
    else junction_deviation_m); a number overrides both.
    path_accel_m_s2: cap on the acceleration along the path (Marlin's M204), on top of the
    per-axis and per-actuator limits.
    junction_with_e: the e axis takes part in the corner angle (Marlin does when extruding);
    False measures the angle in xyz only, so a junction with an e-only move is a stop.
    straight_below_deg / reversal_above_deg: direction changes below / above these pass at full
    speed / stop (GRBL: about 0.08 and 179.92 degrees; pyGCodeDecode: 18 and 162).
    setpoint_interval_s: where set, a junction's speed is capped so that the velocity of each
    axis beyond xyz (the extruder) steps by at most what its acceleration limit does in one
    setpoint interval (limits.junction_velocity_steps, as the optimizing planner's path): where
    the extrusion per mm changes, junction deviation alone steps the extruder's speed within
    one sample (Klipper bounds the same step by its extruder's instantaneous_corner_velocity).
    None: no such cap (pyGCodeDecode's model).
    """
    buffer_size: int = 64
    junction_deviation_m: float | None = None
    path_accel_m_s2: float = math.inf
    junction_with_e: bool = True
    straight_below_deg: float = GRBL_STRAIGHT_DEG
    reversal_above_deg: float = 180.0 - GRBL_STRAIGHT_DEG
    setpoint_interval_s: float | None = None

    def __post_init__(self):
        if self.buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {self.buffer_size}")
        if self.junction_deviation_m is not None and self.junction_deviation_m < 0.0:
            raise ValueError(f"junction_deviation_m must be >= 0, got {self.junction_deviation_m}")
        if not self.path_accel_m_s2 > 0.0:
            raise ValueError(f"path_accel_m_s2 must be > 0, got {self.path_accel_m_s2}")
        if self.setpoint_interval_s is not None and not (math.isfinite(self.setpoint_interval_s)
                                                         and self.setpoint_interval_s > 0.0):
            raise ValueError(f"setpoint_interval_s must be None or a finite number > 0, got {self.setpoint_interval_s}")
        if not 0.0 <= self.straight_below_deg <= self.reversal_above_deg <= 180.0:
            raise ValueError("need 0 <= straight_below_deg <= reversal_above_deg <= 180")
