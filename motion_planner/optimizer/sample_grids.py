"""PathGrids built by hand from straight lines and circle arcs in the xy plane: the solver's
tests and benchmark use them to exercise it on exact geometry (tangent and curvature known in
closed form), independently of the path builder that turns G-code moves into grids (path.py).
"""
from __future__ import annotations

import numpy as np

from motion_planner.optimizer.grid import PathGrid, empty_grid


class Line:
    def __init__(self, start, end):
        self.start, self.end = np.asarray(start, float), np.asarray(end, float)
        self.length = float(np.linalg.norm(self.end - self.start))
        self.direction = (self.end - self.start) / self.length

    def at(self, s):
        """(position, tangent, curvature) in the xy plane at arc length s (k,)."""
        position = self.start + s[:, None] * self.direction
        return position, np.broadcast_to(self.direction, position.shape), np.zeros_like(position)


class Arc:
    def __init__(self, centre, radius, start_angle, sweep):
        """sweep > 0 turns left (counter-clockwise)."""
        self.centre, self.radius = np.asarray(centre, float), float(radius)
        self.start_angle, self.sweep = float(start_angle), float(sweep)
        self.length = self.radius * abs(self.sweep)

    def at(self, s):
        turn = np.sign(self.sweep)
        angle = self.start_angle + turn * s / self.radius
        radial = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        tangent = turn * np.stack([-np.sin(angle), np.cos(angle)], axis=1)
        return self.centre + self.radius * radial, tangent, -radial / self.radius


def rounded_polyline(corners, radius):
    """Lines through the corner points (k, 2), each inner corner replaced by a tangent arc of
    `radius` (a G64-style blend)."""
    corners = np.asarray(corners, float)
    pieces, start = [], corners[0]
    for before, corner, after in zip(corners[:-2], corners[1:-1], corners[2:]):
        incoming = (corner - before) / np.linalg.norm(corner - before)
        outgoing = (after - corner) / np.linalg.norm(after - corner)
        cross = incoming[0] * outgoing[1] - incoming[1] * outgoing[0]
        turn = float(np.arctan2(cross, incoming @ outgoing))
        if abs(turn) < 1e-9:
            continue
        setback = radius * np.tan(abs(turn) / 2)
        entry = corner - setback * incoming
        left = np.array([-incoming[1], incoming[0]])
        centre = entry + np.sign(turn) * radius * left
        start_angle = float(np.arctan2(*(entry - centre)[::-1]))
        pieces += [Line(start, entry), Arc(centre, radius, start_angle, turn)]
        start = corner + setback * outgoing
    pieces.append(Line(start, corners[-1]))
    return pieces


def grid_from_pieces(pieces, ds, n_points, n_axes, speed_limit, current_scale=1.0, didt_scale=1.0) -> PathGrid:
    """Points every ~ds along the pieces (xy in axes 0 and 1), padded to n_points; the path
    starts and ends at rest (speed_limit 0 at its last point)."""
    lengths = np.array([piece.length for piece in pieces])
    total = float(lengths.sum())
    count = int(np.ceil(total / ds)) + 1
    if count > n_points:
        raise ValueError(f"path of {total:.4f} m at ds {ds} needs {count} points, the grid has {n_points}")
    s = np.linspace(0.0, total, count)
    which = np.minimum(np.searchsorted(np.cumsum(lengths), s, side="right"), len(pieces) - 1)
    offsets = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    grid = empty_grid(n_points, n_axes)._asdict()
    for index, piece in enumerate(pieces):
        rows = np.flatnonzero(which == index)
        position, tangent, curvature = piece.at(s[rows] - offsets[index])
        grid["position"][rows, :2], grid["tangent"][rows, :2], grid["curvature"][rows, :2] = position, tangent, curvature
    grid["ds"][:count - 1] = np.diff(s)
    grid["speed_limit"][:count] = speed_limit
    grid["speed_limit"][count - 1] = 0.0
    grid["current_scale"][:count] = current_scale
    grid["didt_scale"][:count] = didt_scale
    grid["valid"][:count] = True
    return PathGrid(**grid)
