"""Arcs (G2/G3) in the G17/G18/G19 planes: centre, radius checks, chordal linearisation.

Coordinates are machine metres. A plane is (first, second, normal) column indices: G17 (x, y, z),
G18 (z, x, y), G19 (y, z, x); with that order G3 turns from the first axis towards the second
(counter-clockwise seen from the normal's positive end), as in LinuxCNC. The normal axis and e
change linearly with the angle (helices), and a centre-form arc whose start and end radii differ
within tolerance becomes a spiral from one radius to the other, so the last segment ends exactly
at the programmed end point.

Tolerances are LinuxCNC's (tests/interp/bad/README.arc-radius-tolerance, interp_arc.cc): radii
under RADIUS_TOLERANCE are zero, and an R-form |R| may fall short of half the chord by at most
that much; a centre-form arc is refused when |r_end - r_start| exceeds 100 times the absolute
threshold, or exceeds it and is more than 0.1 % of the larger radius.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from motion_planner.ingest.codes import INCH_M, MM_M

PLANES = {17: (0, 1, 2), 18: (2, 0, 1), 19: (1, 2, 0)}
CENTRE_WORDS = {17: ("I", "J"), 18: ("K", "I"), 19: ("J", "K")}
OFF_PLANE_WORD = {17: "K", 18: "J", 19: "I"}

RADIUS_TOLERANCE_M = 0.00005 * INCH_M            # LinuxCNC RADIUS_TOLERANCE_INCH; _MM equals it
SPIRAL_ABS_TOLERANCE_M = {INCH_M: 2 * 0.001 * math.sqrt(2) * INCH_M,
                          MM_M: 2 * 0.01 * math.sqrt(2) * MM_M}
SPIRAL_REL_TOLERANCE = 0.001
MAX_SEGMENT_ANGLE = math.pi / 2   # even a radius below the chordal tolerance keeps its shape
FULL_CIRCLE_EPS = 1e-12           # rad: a sweep this small is a full circle (start == end)
MAX_SEGMENTS = 10_000_000         # per arc: a sane bound on one line's work


class ArcError(ValueError):
    """An arc that cannot be made; the message says why."""


def centre_from_radius(start, end, radius: float, clockwise: bool) -> tuple[float, float]:
    """Centre of the R-form arc from start to end (in-plane pairs, m); R < 0 is the long arc."""
    (s1, s2), (e1, e2) = start, end
    if s1 == e1 and s2 == e2:
        raise ArcError("R-form arc ends where it starts; give I/J/K for a full circle")
    size = abs(radius)
    half = math.hypot(e1 - s1, e2 - s2) / 2
    if size < RADIUS_TOLERANCE_M or half - size > RADIUS_TOLERANCE_M:
        raise ArcError(f"R is too small to reach the end point (|R| = {size:.6g} m, "
                       f"half the chord = {half:.6g} m)")
    ratio = min(half / size, 1.0)
    turn_right = clockwise == (radius > 0)
    direction = math.atan2(e2 - s2, e1 - s1) + (-math.pi / 2 if turn_right else math.pi / 2)
    offset = size * math.sqrt(max(0.0, 1.0 - ratio * ratio))
    return ((s1 + e1) / 2 + offset * math.cos(direction), (s2 + e2) / 2 + offset * math.sin(direction))


def check_radii(r_start: float, r_end: float, unit: float) -> None:
    """Refuse a centre-form arc whose end is not on its circle (LinuxCNC's rule)."""
    if r_start < RADIUS_TOLERANCE_M or r_end < RADIUS_TOLERANCE_M:
        raise ArcError(f"zero-radius arc (r_start = {r_start:.6g} m, r_end = {r_end:.6g} m)")
    abs_tol = SPIRAL_ABS_TOLERANCE_M[unit]
    error = abs(r_start - r_end)
    relative = error / max(r_start, r_end)
    if error > 100 * abs_tol or (error > abs_tol and relative > SPIRAL_REL_TOLERANCE):
        raise ArcError(f"radius to end of arc differs from radius to start: r_start = {r_start:.6g} m, "
                       f"r_end = {r_end:.6g} m (difference {error:.3g} m, {100 * relative:.3g} %)")


@dataclass(frozen=True)
class Arc:
    start: tuple   # x, y, z, e (m)
    end: tuple
    plane: int     # 17, 18 or 19
    centre: tuple  # in-plane (first, second), m
    clockwise: bool
    turns: int = 1

    @property
    def axes(self) -> tuple[int, int, int]:
        return PLANES[self.plane]

    def radii(self) -> tuple[float, float]:
        a1, a2, _ = self.axes
        c1, c2 = self.centre
        return (math.hypot(self.start[a1] - c1, self.start[a2] - c2),
                math.hypot(self.end[a1] - c1, self.end[a2] - c2))

    def start_angle(self) -> float:
        a1, a2, _ = self.axes
        return math.atan2(self.start[a2] - self.centre[1], self.start[a1] - self.centre[0])

    def sweep(self) -> float:
        """Signed angle from start to end (rad): negative for G2; a full turn when they meet."""
        a1, a2, _ = self.axes
        end_angle = math.atan2(self.end[a2] - self.centre[1], self.end[a1] - self.centre[0])
        delta = (self.start_angle() - end_angle) if self.clockwise else (end_angle - self.start_angle())
        delta %= 2 * math.pi
        if delta <= FULL_CIRCLE_EPS or 2 * math.pi - delta <= FULL_CIRCLE_EPS:
            delta = 2 * math.pi
        delta += 2 * math.pi * (self.turns - 1)
        return -delta if self.clockwise else delta

    def length(self) -> float:
        """Path length in xyz (m): the spiral's mean radius over the sweep, with the helix rise."""
        _, _, normal = self.axes
        mean_radius = sum(self.radii()) / 2
        return math.hypot(abs(self.sweep()) * mean_radius, self.end[normal] - self.start[normal])

    def segment_count(self, chordal_tolerance: float) -> int:
        """Fewest chords whose sagitta r (1 - cos(step / 2)) = 2 r sin^2(step / 4) stays within the
        tolerance (this form keeps its precision when the tolerance is tiny against r)."""
        radius = max(self.radii())
        step = 4 * math.asin(math.sqrt(min(chordal_tolerance / (2 * radius), 1.0)))
        step = min(step, MAX_SEGMENT_ANGLE)
        return max(1, math.ceil(abs(self.sweep()) / step - 1e-9))

    def chunks(self, count: int, chunk: int) -> Iterator[np.ndarray]:
        """The count segment end points, (k, 4) arrays of at most chunk rows; the last is `end`."""
        a1, a2, normal = self.axes
        r_start, r_end = self.radii()
        theta, sweep = self.start_angle(), self.sweep()
        start, end = np.asarray(self.start, float), np.asarray(self.end, float)
        for first in range(1, count + 1, chunk):
            t = np.arange(first, min(first + chunk, count + 1)) / count
            radius = r_start + (r_end - r_start) * t
            angle = theta + sweep * t
            points = np.empty((len(t), 4))
            points[:, a1] = self.centre[0] + radius * np.cos(angle)
            points[:, a2] = self.centre[1] + radius * np.sin(angle)
            for axis in (normal, 3):
                points[:, axis] = start[axis] + (end[axis] - start[axis]) * t
            if first + len(t) > count:
                points[-1] = end
            yield points
