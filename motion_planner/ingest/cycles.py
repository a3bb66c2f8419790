"""Canned drilling cycles G73 G81 G82 G83 G85 G89 as LinuxCNC runs them, as plain moves.

One hole, in machine metres: from where the tool is, rapid in the plane over the hole, rapid
along the plane's normal to the R level, then the cycle's own motion, then back to the clear
level (G98: the level the cycle started from, or R if that is lower; G99: R). The caller has
already raised the tool to R if it started below it (LinuxCNC's preliminary move).

  G81  feed to the bottom, rapid out
  G82  feed to the bottom, dwell P, rapid out
  G83  peck: feed Q deeper each time, rapid back to R, rapid down to PECK_CLEARANCE above the
       last depth; at the bottom rapid out
  G73  chip break: like G83, but backs off only PECK_CLEARANCE between pecks
  G85  feed to the bottom, feed back to R, then rapid to the clear level
  G89  feed to the bottom, dwell P, feed back to R, then rapid to the clear level
"""
from __future__ import annotations

from motion_planner.ingest.codes import INCH_M

CYCLES = (73, 81, 82, 83, 85, 89)
PECK_CLEARANCE_M = 0.010 * INCH_M   # LinuxCNC's G83_RAPID_DELTA and G73 retract, 0.010 inch


class CycleError(ValueError):
    """A cycle that cannot be run; the message says why."""


def hole_moves(kind: int, start, hole: tuple[float, float], axes, r: float, bottom: float,
               clear: float, peck: float, dwell: float) -> list[tuple[list[float], bool, float]]:
    """The moves of one hole: (end point, rapid, dwell after it in s), machine metres.

    axes = (first, second, normal) column indices of the plane; hole is in-plane; r, bottom
    and clear are levels on the normal axis."""
    if bottom > r:
        raise CycleError(f"the bottom of the hole ({bottom:.6g} m) is above its R level ({r:.6g} m)")
    if kind in (73, 83) and not peck > 0.0:
        raise CycleError(f"G{kind} needs Q (peck depth) > 0")
    a1, a2, normal = axes
    here = list(start)
    moves: list[tuple[list[float], bool, float]] = []

    def go(level=None, first=None, second=None, rapid=True, wait=0.0):
        point = list(moves[-1][0] if moves else here)
        if first is not None:
            point[a1], point[a2] = first, second
        if level is not None:
            point[normal] = level
        moves.append((point, rapid, wait))

    go(first=hole[0], second=hole[1])
    go(level=r)
    if kind in (73, 83):
        depth = r - peck
        while depth > bottom + 1e-12:
            go(level=depth, rapid=False)
            if kind == 83:
                go(level=r)
                go(level=depth + PECK_CLEARANCE_M)
            else:
                go(level=depth + PECK_CLEARANCE_M)
            depth -= peck
        go(level=bottom, rapid=False)
        go(level=clear)
    elif kind in (81, 82):
        go(level=bottom, rapid=False, wait=dwell if kind == 82 else 0.0)
        go(level=clear)
    else:   # 85, 89
        go(level=bottom, rapid=False, wait=dwell if kind == 89 else 0.0)
        go(level=r, rapid=False)
        go(level=clear)
    return moves
