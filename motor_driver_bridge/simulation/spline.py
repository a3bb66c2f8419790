"""The driver's setpoint interpolator (the MAXL spline of seed 5.4): position, velocity,
acceleration and jerk targets between streamed samples.

The host streams position, velocity and acceleration at a fixed interval h. Between two samples
the driver follows the quintic Hermite polynomial that matches all three at both ends, so the
position, velocity and acceleration targets are continuous (C2) and honour every streamed value;
a cubic Hermite would ignore the streamed accelerations and step its acceleration at every
sample. Jerk is the polynomial's third derivative: continuous inside an interval, stepping at
samples. Samples taken from a smooth trajectory are reproduced to O(h^6).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class Reference(NamedTuple):
    """Targets at one instant, per driver: rad, rad/s, rad/s^2, rad/s^3."""
    position: jnp.ndarray
    velocity: jnp.ndarray
    accel: jnp.ndarray
    jerk: jnp.ndarray


def hermite_coefficients(p0, v0, a0, p1, v1, a1, interval):
    """c1..c5 of p(t) = p0 + c1 t + ... + c5 t^5 in the normalised time t in [0, 1]."""
    step = p1 - p0
    hv0, hv1 = interval * v0, interval * v1
    ha0, ha1 = interval ** 2 * a0, interval ** 2 * a1
    c3 = 10.0 * step - 6.0 * hv0 - 4.0 * hv1 - 1.5 * ha0 + 0.5 * ha1
    c4 = -15.0 * step + 8.0 * hv0 + 7.0 * hv1 + 1.5 * ha0 - ha1
    c5 = 6.0 * step - 3.0 * hv0 - 3.0 * hv1 - 0.5 * ha0 + 0.5 * ha1
    return hv0, 0.5 * ha0, c3, c4, c5


def evaluate(p0, coefficients, t, interval) -> Reference:
    """Targets at normalised time t of the interval starting at p0 (p0 kept apart from the
    polynomial so that large unwrapped positions lose no precision)."""
    c1, c2, c3, c4, c5 = coefficients
    offset = t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    slope = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    curvature = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    third = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)
    return Reference(p0 + offset, slope / interval, curvature / interval ** 2, third / interval ** 3)


def interpolate(positions, velocities, accelerations, segment, t, interval) -> Reference:
    """Targets of every driver at (segment, t): samples (window, n_drivers), segment (n_drivers,)
    the index of each driver's interval start in its window, t in [0, 1), interval in s."""
    def at(samples, offset):
        return jnp.take_along_axis(samples, (segment + offset)[None, :], axis=0)[0]
    coefficients = hermite_coefficients(at(positions, 0), at(velocities, 0), at(accelerations, 0),
                                        at(positions, 1), at(velocities, 1), at(accelerations, 1),
                                        interval)
    return evaluate(at(positions, 0), coefficients, t, interval)
