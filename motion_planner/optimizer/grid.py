"""The path as the optimizer sees it: a fixed-size grid of points along the blended path.

One owner for the contract between the path geometry (path.py, which builds grids from moves)
and the solver (solver.py, reference.py, which choose a speed at every point). Fixed shapes: a
horizon always has `n_points` rows, the rows past `count` are padding (valid False, ds 0), so the
jitted solver never recompiles while running.

Conventions (all SI):
- point i sits at path parameter s_i; step i joins point i and point i + 1 and has length ds[i]
  (m of path parameter: xyz arc length, or |de| on an extruder-only move). ds of the last valid
  point and of padding is 0.
- tangent[i] = dx/ds and curvature[i] = d2x/ds2 at point i, per axis (x, y, z[, e]), on the
  piece step i lies on: a straight line has curvature 0, a blend arc of radius r has
  |curvature_xyz| = 1/r. With path speed v and path acceleration a the axis velocity is
  tangent * v and the axis acceleration tangent * a + curvature * v**2.
- arriving_tangent[i] and arriving_curvature[i]: the same at point i on the piece step i - 1
  lies on. Every piece boundary is a grid point, so each step lies on one piece and is judged
  with its geometry at both ends. The two sides differ where pieces meet: the curvature steps
  where a line meets an arc, and the e column's de/ds where moves of different extrusion meet.
  Judging such a point with one side only is not safe either way: the centripetal term is a
  vector, and on some motor it cancels part of the tangential demand (a line's end judged with
  the arc's curvature passed at 0.8 of a motor's current while the line itself asked 1.17).
- within a step the path acceleration is constant: v[i+1]**2 = v[i]**2 + 2 a[i] ds[i], so the
  step takes dt[i] = 2 ds[i] / (v[i] + v[i+1]).
- speed_limit[i] (m/s, >= 0) is the most the path speed may be at point i: the G-code feed, the
  machine's per-axis and per-actuator velocity limits through the tangent, and 0 where the
  machine must be at rest (a dwell, a stop row, an unblendable corner, the end of the job).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PathGrid(NamedTuple):
    ds: np.ndarray             # (n_points,) m, step i -> i + 1; 0 on the last valid point and padding
    position: np.ndarray       # (n_points, n_axes) m
    tangent: np.ndarray        # (n_points, n_axes) dx/ds, leaving point i (step i's piece)
    curvature: np.ndarray      # (n_points, n_axes) d2x/ds2, 1/m, leaving point i
    arriving_tangent: np.ndarray    # (n_points, n_axes) dx/ds arriving at point i (step i - 1's piece)
    arriving_curvature: np.ndarray  # (n_points, n_axes) d2x/ds2 arriving at point i
    speed_limit: np.ndarray    # (n_points,) m/s
    current_scale: np.ndarray  # (n_points,) [0, 1] fraction of the available current allowed
    didt_scale: np.ndarray     # (n_points,) [0, 1] fraction of the available dI/dt allowed
    valid: np.ndarray          # (n_points,) bool: False on padding
    line: np.ndarray           # (n_points,) int64 source line of the move the point lies on

    @property
    def n_points(self) -> int:
        return len(self.ds)

    @property
    def count(self) -> int:
        """Valid points (a prefix of the grid)."""
        return int(np.count_nonzero(self.valid))


def empty_grid(n_points: int, n_axes: int) -> PathGrid:
    """All padding: what a horizon holds before any path arrives."""
    zero = np.zeros(n_points)
    return PathGrid(ds=zero.copy(), position=np.zeros((n_points, n_axes)),
                    tangent=np.zeros((n_points, n_axes)), curvature=np.zeros((n_points, n_axes)),
                    arriving_tangent=np.zeros((n_points, n_axes)), arriving_curvature=np.zeros((n_points, n_axes)),
                    speed_limit=zero.copy(), current_scale=np.ones(n_points),
                    didt_scale=np.ones(n_points), valid=np.zeros(n_points, bool),
                    line=np.zeros(n_points, np.int64))
