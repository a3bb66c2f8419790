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
    `radius` (a G64-style blend), smaller where the blend would take more than half of either
    segment beside it (so neighbouring blends never overlap)."""
    corners = np.asarray(corners, float)
    pieces, start = [], corners[0]
    for before, corner, after in zip(corners[:-2], corners[1:-1], corners[2:]):
        incoming = (corner - before) / np.linalg.norm(corner - before)
        outgoing = (after - corner) / np.linalg.norm(after - corner)
        cross = incoming[0] * outgoing[1] - incoming[1] * outgoing[0]
        turn = float(np.arctan2(cross, incoming @ outgoing))
        if abs(turn) < 1e-9:
            continue
        room = 0.5 * min(np.linalg.norm(corner - before), np.linalg.norm(after - corner))
        setback = min(radius * np.tan(abs(turn) / 2), room)
        radius_here = setback / np.tan(abs(turn) / 2)
        entry = corner - setback * incoming
        left = np.array([-incoming[1], incoming[0]])
        centre = entry + np.sign(turn) * radius_here * left
        start_angle = float(np.arctan2(*(entry - centre)[::-1]))
        if np.linalg.norm(entry - start) > 1e-12:
            pieces.append(Line(start, entry))
        pieces.append(Arc(centre, radius_here, start_angle, turn))
        start = corner + setback * outgoing
    if np.linalg.norm(corners[-1] - start) > 1e-12:
        pieces.append(Line(start, corners[-1]))
    return pieces


def grid_from_pieces(pieces, ds, n_points, n_axes, speed_limit, current_scale=1.0, didt_scale=1.0,
                     max_turn_rad=None) -> PathGrid:
    """Points every ~ds along the pieces (xy in axes 0 and 1), padded to n_points; on arcs at
    most max_turn_rad of turn per step if given (a tight blend needs a finer step than a line).
    The path starts and ends at rest (speed_limit 0 at its last point)."""
    lengths = np.array([piece.length for piece in pieces])
    offsets = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    s = [np.zeros(1)]
    for piece, offset in zip(pieces, offsets):
        step = ds
        if max_turn_rad is not None and isinstance(piece, Arc):
            step = min(ds, piece.radius * max_turn_rad)
        steps = max(1, int(np.ceil(piece.length / step - 1e-9)))
        s.append(offset + piece.length * np.arange(1, steps + 1) / steps)
    s = np.concatenate(s)
    count = len(s)
    if count > n_points:
        raise ValueError(f"path of {lengths.sum():.4f} m at ds {ds} needs {count} points, the grid has {n_points}")
    ends = np.cumsum(lengths)
    leaving = np.minimum(np.searchsorted(ends, s, side="right"), len(pieces) - 1)
    arriving = np.minimum(np.searchsorted(ends, s, side="left"), len(pieces) - 1)
    leaving[count - 1] = arriving[count - 1]
    grid = empty_grid(n_points, n_axes)._asdict()
    for index, piece in enumerate(pieces):
        rows = np.flatnonzero(leaving == index)
        position, tangent, curvature = piece.at(s[rows] - offsets[index])
        grid["position"][rows, :2], grid["tangent"][rows, :2], grid["curvature"][rows, :2] = position, tangent, curvature
        rows = np.flatnonzero(arriving == index)
        _, tangent, curvature = piece.at(s[rows] - offsets[index])
        grid["arriving_tangent"][rows, :2], grid["arriving_curvature"][rows, :2] = tangent, curvature
    grid["ds"][:count - 1] = np.diff(s)
    grid["speed_limit"][:count] = speed_limit
    grid["speed_limit"][count - 1] = 0.0
    grid["current_scale"][:count] = current_scale
    grid["didt_scale"][:count] = didt_scale
    grid["valid"][:count] = True
    return PathGrid(**grid)
