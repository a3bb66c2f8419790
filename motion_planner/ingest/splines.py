"""G5 (cubic) and G5.1 (quadratic) B-splines in the XY plane, as LinuxCNC defines them,
linearised within the chordal tolerance.

G5.1 X Y I J: a quadratic Bezier from the current point to X Y with its control point at the
start plus (I, J). G5 X Y I J P Q: a cubic Bezier whose first control point is the start plus
(I, J) and second the end plus (P, Q); a G5 right after another may leave out I J, which then
continue the previous curve smoothly (I, J = -P, -Q of the one before), as LinuxCNC.

Segments: for a Bezier B with second derivative bounded by D, a chord over a parameter step h
strays at most D h^2 / 8 from the curve, so n = ceil(sqrt(D / (8 tolerance))) uniform steps keep
within the tolerance. Z and E change linearly along the parameter.
"""
from __future__ import annotations

import math

import numpy as np


def quadratic_points(start, control, end, tolerance: float) -> np.ndarray:
    """(n, 2) points after the start, the last at end."""
    p0, p1, p2 = (np.asarray(p, float) for p in (start, control, end))
    bound = 2 * np.linalg.norm(p0 - 2 * p1 + p2)
    t = _parameters(bound, tolerance)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2


def cubic_points(start, first, second, end, tolerance: float) -> np.ndarray:
    """(n, 2) points after the start, the last at end."""
    p0, p1, p2, p3 = (np.asarray(p, float) for p in (start, first, second, end))
    bound = 6 * max(np.linalg.norm(p0 - 2 * p1 + p2), np.linalg.norm(p1 - 2 * p2 + p3))
    t = _parameters(bound, tolerance)[:, None]
    return ((1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3)


def _parameters(bound: float, tolerance: float) -> np.ndarray:
    count = max(1, math.ceil(math.sqrt(bound / (8 * tolerance)))) if bound > 0 else 1
    t = np.arange(1, count + 1) / count
    t[-1] = 1.0
    return t
