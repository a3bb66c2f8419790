"""Corner speeds by junction deviation (GRBL, Marlin) or square corner velocity (Klipper).

GRBL's model: a circle of radius R = d * sin(theta/2) / (1 - sin(theta/2)) is tangent to both
moves and deviates d from the corner, and the corner is taken at the centripetal limit
v^2 = a * R. theta is the angle between the reversed incoming and the outgoing direction
(180 degrees: straight on, 0: full reversal), and a is the junction acceleration, limited per
axis (and per actuator) along the unit vector of the velocity change, as GRBL's
limit_value_by_axis_maximum does. Klipper sets d = scv^2 * (sqrt(2) - 1) / a, so that a
90 degree corner is taken at exactly scv, and adds that the circle must touch each move no
further out than its middle: v^2 <= a * L/2 * tan(theta/2).

Beyond xyz (the extruder) a junction turns no corner: where the extrusion per mm changes, the
extruder's velocity steps by v * |de/ds out - de/ds in| within one sample, whatever the corner
angle. With PlannerSettings.setpoint_interval_s the junction speed caps that step at what the
axis's acceleration limit does in one interval, as Klipper caps it by its extruder's
instantaneous_corner_velocity.
"""
from __future__ import annotations

import math

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.trapezoid.limits import DirectionLimits, component_limit, junction_velocity_steps
from motion_planner.trapezoid.settings import PlannerSettings


def normalise(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length; zero rows stay zero."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norm, out=np.zeros_like(vectors), where=norm > 0.0)


class JunctionModel:
    """Maximum speed squared at the junctions of consecutive moves."""

    def __init__(self, machine: MachineConfig, settings: PlannerSettings, limits: DirectionLimits):
        self.limits = limits
        self.with_e = settings.junction_with_e
        if settings.junction_deviation_m is not None:
            self.deviation_m, self.corner_velocity = settings.junction_deviation_m, 0.0
        else:
            self.deviation_m = machine.limits.junction_deviation_m
            self.corner_velocity = machine.limits.square_corner_velocity_m_s
        # cos of the direction change (0 degrees: straight on)
        self.cos_straight = math.cos(math.radians(settings.straight_below_deg))
        self.cos_reversal = math.cos(math.radians(settings.reversal_above_deg))
        self.steps = None   # per axis, the most its velocity may step at a junction (0: no cap)
        if settings.setpoint_interval_s is not None:
            self.steps = junction_velocity_steps(machine, settings.setpoint_interval_s)
            self.steps[:3] = 0.0

    def angle_vectors(self, unit: np.ndarray) -> np.ndarray:
        """Unit vectors of the space the corner angle is measured in (xyz, or xyz and e)."""
        if self.with_e:
            return normalise(unit)
        vectors = unit.copy()
        vectors[:, 3:] = 0.0
        return normalise(vectors)

    def max_speed2(self, unit_in, unit_out, length_in, length_out, accel_in, accel_out) -> np.ndarray:
        """v^2 limit (m^2/s^2) per junction from the incoming to the outgoing move, (n,).

        Where either direction is undefined in the angle space (e-only moves when the angle is
        xyz-only, zero-length moves) the junction is a stop. Nominal speeds are not applied here."""
        come, go = self.angle_vectors(unit_in), self.angle_vectors(unit_out)
        defined = come.any(axis=1) & go.any(axis=1)
        cos_change = np.clip(np.einsum("ij,ij->i", come, go), -1.0, 1.0)
        sin_half = np.sqrt(0.5 * (1.0 + cos_change))  # sin(theta/2), theta = pi - change
        accel = self.limits.accel(normalise(go - come))
        with np.errstate(divide="ignore", invalid="ignore"):
            speed2 = accel * self.deviation(accel) * sin_half / (1.0 - sin_half)
            if self.corner_velocity > 0.0:
                tan_half = sin_half / np.sqrt(0.5 * (1.0 - cos_change))
                speed2 = np.minimum(speed2, np.minimum(0.5 * length_in * tan_half * accel_in,
                                                       0.5 * length_out * tan_half * accel_out))
        speed2 = np.where(cos_change >= self.cos_straight, np.inf, speed2)
        speed2 = np.where(cos_change <= self.cos_reversal, 0.0, speed2)
        if self.steps is not None:
            speed2 = np.minimum(speed2, component_limit(self.steps, unit_out - unit_in) ** 2)
        return np.where(defined, speed2, 0.0)

    def deviation(self, accel: np.ndarray) -> np.ndarray | float:
        if self.corner_velocity > 0.0:
            return self.corner_velocity ** 2 * (math.sqrt(2.0) - 1.0) / accel
        return self.deviation_m
