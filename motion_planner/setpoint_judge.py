"""The planner-agnostic judge of published setpoints: what the motors are really asked for.

From actuator positions sampled every `interval_s` (what a planner publishes, whichever planner):
finite differences give actuator velocity (central) and acceleration (second difference); the
kinematics map them to axis velocity and acceleration; the inverse model gives the currents
they require; the exact dq bounds give what the drivers can deliver at that speed. The judge
reports, per interior sample and actuator, the share of the available current required
(machine_models.motor.current_use: 1 is at the bound), and the same for dI/dt between
consecutive samples against the back-EMF-aware rate bounds. Nothing here knows how the
setpoints were planned, so it judges the trapezoid's and the optimizer's plans alike, and what
the solver's own variables say does not enter.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from machine_models import kinematics
from machine_models.inverse_model import Plant, required_currents
from machine_models.motor import current_use, dq_current_bounds, dq_current_rate_bounds


class Judgement(NamedTuple):
    current_use: np.ndarray   # (n - 2, n_actuators) required / available current, samples 1 .. n - 2
    didt_use: np.ndarray      # (n - 3, n_actuators) required / available dI/dt between those samples
    peak_current_use: float
    peak_didt_use: float
    worst_sample: int         # index into the positions of the peak current use
    worst_actuator: int


@jax.jit
def _judge(plant: Plant, speed, accel, interval_s):
    axis_velocity = kinematics.forward_kinematics(plant.kinematics, speed)
    axis_accel = kinematics.forward_kinematics(plant.kinematics, accel)
    required = required_currents(plant, axis_velocity, axis_accel)
    lower, upper = dq_current_bounds(plant.motors, speed)
    rate = (required[1:] - required[:-1]) / interval_s
    rate_lower, rate_upper = dq_current_rate_bounds(plant.motors, speed[:-1], required[:-1])
    return current_use(required, lower, upper), current_use(rate, rate_lower, rate_upper)


def judge_setpoints(plant: Plant, positions, interval_s: float) -> Judgement:
    """Judge actuator positions (n, n_actuators) in rad sampled every interval_s seconds."""
    positions = np.asarray(positions, float)
    if positions.ndim != 2 or positions.shape[0] < 4:
        raise ValueError(f"positions must be (n >= 4, n_actuators), got shape {positions.shape}")
    n_actuators = np.shape(plant.kinematics.matrix)[0]
    if positions.shape[1] != n_actuators:
        raise ValueError(f"positions have {positions.shape[1]} actuators, the plant has {n_actuators}")
    if not (np.isfinite(interval_s) and interval_s > 0):
        raise ValueError(f"interval_s must be a finite number > 0, got {interval_s}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions hold non-finite values")
    # Differences in float64 before JAX's float32: positions of tens of rad, steps of microradians.
    speed = (positions[2:] - positions[:-2]) / (2.0 * interval_s)
    accel = (positions[2:] - 2.0 * positions[1:-1] + positions[:-2]) / (interval_s * interval_s)
    use, rate_use = (np.asarray(x, float) for x in _judge(plant, jnp.asarray(speed), jnp.asarray(accel), interval_s))
    worst = np.unravel_index(int(np.argmax(use)), use.shape)
    return Judgement(current_use=use, didt_use=rate_use, peak_current_use=float(use.max()),
                     peak_didt_use=float(rate_use.max()) if rate_use.size else 0.0,
                     worst_sample=int(worst[0]) + 1, worst_actuator=int(worst[1]))
