"""Trapezoid velocity profiles of planned blocks, in closed form as functions of time.

A block runs from v_entry up to v_peak at +accel, cruises, then down to v_exit at -accel, and
then dwells at rest for `dwell` seconds. Every case is this one shape with some phases of zero
length: accelerate-cruise-decelerate, triangle (no cruise), accelerate-only, decelerate-only,
cruise-only. Zero-length blocks (stops, dwells) have every motion phase empty.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion_planner.trapezoid.records import Records

ACCEL, CRUISE, DECEL, REST = range(4)  # phases of a block, in order


@dataclass
class Moves(Records):
    """Straight moves prepared for planning (one row per move, SI units).

    unit is per metre of path: xyz length, or |de| for e-only moves, so e rides along."""
    start: np.ndarray        # (n, n_axes) m
    unit: np.ndarray         # (n, n_axes)
    length: np.ndarray       # m
    nominal2: np.ndarray     # cruise speed squared: feed within every limit, m^2/s^2
    accel: np.ndarray        # path acceleration limit, m/s^2 (0 on zero-length moves)
    max_entry2: np.ndarray   # entry speed squared allowed by the junction, m^2/s^2
    stop: np.ndarray         # bool: ends at rest (dwell or zero length)
    dwell: np.ndarray        # s at rest after the move
    line: np.ndarray         # source line
    feed: np.ndarray         # programmed speed, m/s (the rapid rate on rapids): nominal2 is
                             # re-derived from it when the limits change (a new machine model)


@dataclass
class Blocks(Records):
    """Planned blocks: moves with their final trapezoid profile.

    end_of_job is set on the set of blocks that ends the job (its last block ends at rest)."""
    start: np.ndarray
    unit: np.ndarray
    length: np.ndarray
    line: np.ndarray
    dwell: np.ndarray
    v_entry: np.ndarray
    v_peak: np.ndarray
    v_exit: np.ndarray
    accel: np.ndarray
    t_accel: np.ndarray
    t_cruise: np.ndarray
    t_decel: np.ndarray
    end_of_job: bool = False

    @classmethod
    def plan(cls, moves: Moves, entry2: np.ndarray, exit2: np.ndarray) -> "Blocks":
        """Blocks from moves and their planned entry and exit speeds squared."""
        accel, length = moves.accel, moves.length
        peak2 = np.minimum(moves.nominal2, 0.5 * (entry2 + exit2) + accel * length)
        peak2 = np.maximum(peak2, np.maximum(entry2, exit2))  # rounding of a full ramp
        v_entry, v_peak, v_exit = np.sqrt(entry2), np.sqrt(peak2), np.sqrt(exit2)
        t_accel = ratio(v_peak - v_entry, accel)
        t_decel = ratio(v_peak - v_exit, accel)
        ramps = v_entry * t_accel + 0.5 * accel * t_accel ** 2 + v_exit * t_decel + 0.5 * accel * t_decel ** 2
        t_cruise = ratio(np.maximum(length - ramps, 0.0), v_peak)
        return cls(moves.start, moves.unit, length, moves.line, moves.dwell,
                   v_entry, v_peak, v_exit, accel, t_accel, t_cruise, t_decel)

    @classmethod
    def empty(cls, n_axes: int) -> "Blocks":
        zero = np.zeros(0)
        return cls(np.zeros((0, n_axes)), np.zeros((0, n_axes)), zero, np.zeros(0, np.int64),
                   *([zero] * 8))

    @property
    def motion_time(self) -> np.ndarray:
        return self.t_accel + self.t_cruise + self.t_decel

    @property
    def duration(self) -> np.ndarray:
        return self.motion_time + self.dwell

    @property
    def end(self) -> np.ndarray:
        return self.start + self.unit * self.length[:, None]

    def evaluate(self, index: np.ndarray, tau: np.ndarray):
        """(s, v, a, phase): path distance, speed, acceleration and phase of blocks `index` at
        local times tau.

        Each phase is written from its own end point, so s reaches length exactly at the end;
        after the motion (dwell, or past the end) the block is at rest at its end."""
        v0, vp, v1, a = self.v_entry[index], self.v_peak[index], self.v_exit[index], self.accel[index]
        t_a, t_c = self.t_accel[index], self.t_cruise[index]
        t_move = t_a + t_c + self.t_decel[index]
        length = self.length[index]
        remaining = t_move - tau
        phase = np.select([tau < t_a, tau < t_a + t_c, tau < t_move], [ACCEL, CRUISE, DECEL], REST)
        since_cruise = tau - t_a
        s = np.choose(phase, [v0 * tau + 0.5 * a * tau ** 2,
                              v0 * t_a + 0.5 * a * t_a ** 2 + vp * since_cruise,
                              length - (v1 * remaining + 0.5 * a * remaining ** 2),
                              length])
        v = np.choose(phase, [v0 + a * tau, vp, v1 + a * remaining, 0.0 * vp])
        acc = np.choose(phase, [a, 0.0 * a, -a, 0.0 * a])
        return s, v, acc, phase


def ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """numerator / denominator, 0 where the denominator is 0 (empty phases of stops)."""
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0.0)
