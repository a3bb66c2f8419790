"""The blended path the optimizing planner follows: straight pieces and corner arcs, streamed.

Corner policy (LinuxCNC's G64 P): each corner between two moves that both have xyz length is
replaced by the circular arc tangent to both moves that leaves the corner by at most
`machine.limits.blend_tolerance_m` and uses at most half of each move. The path is then
tangent-continuous, so at the setpoint rate the direction turns over many samples and the
solver sees the corner's centripetal load as curvature (1/r) at grid points, instead of a
direction change inside one 1 ms sample that no speed at step ds shows. A tessellated curve of
short segments (half of each segment per blend) becomes a chain of arcs of about the curve's
own radius. Junctions that turn less than STRAIGHT_RAD are joined as they are.

The path comes to rest (speed limit 0) where no blend makes sense: at a stop row or a dwell,
before and after an extruder-only move (a retraction; its path parameter is |de|), at a
reversal (turning more than REVERSAL_RAD, where the arc would be a fraction of a micrometre),
at the start and end of the job, and, until more moves arrive, at the end of the known path.

The path parameter s is xyz arc length along the blended path (|de| on extruder-only pieces).
The extruder column moves linearly in s within each piece and is continuous across pieces: a
blend arc takes the extrusion of the two move parts it replaces, so no filament is lost or
gained and e never jumps. (Its de/ds is that of the moves times 2 tan(q/2)/q for a turn q: 1.27
on a right angle, 1.0006 on a 5 degree facet of a tessellated circle.)

Streaming: add() MoveBatches, finish() at the job end. The last move's end blend depends on the
next move, so the geometry is final only up to `final_s`; drop_before() forgets the consumed
head so memory stays bounded on a file of any size.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.grid import PathGrid, empty_grid
from motion_planner.trapezoid.limits import component_limit, to_actuators
from motion_planner.trapezoid.lookahead import MIN_XYZ_LENGTH_M
from motion_planner.trapezoid.records import Records

# A turn below this is joined without an arc: at 0.3 m/s the direction step changes the
# velocity by 3e-5 m/s, far below anything the motors feel.
STRAIGHT_RAD = 1e-4
# A turn above this is a reversal and comes to rest: the arc allowed by a 0.05 mm tolerance
# would have a radius under 0.4 um and a speed near 0 anyway.
REVERSAL_RAD = math.radians(179.0)
# Pieces shorter than this (rounding left over where two blends each take half of a move)
# are dropped; points closer than this are one point.
MIN_PIECE_M = 1e-12
# Consecutive moves must join to this (the ingest makes them contiguous exactly).
CONTIGUOUS_M = 1e-9
# Extra grid points on both sides of every rest point (the job's start among them), as fractions
# of max_ds_m: constant acceleration per step makes the first step from rest take 2 ds / v1, so
# a full step would cap a start at v1^2 / (2 ds): an extruder-only move at 40 mm/s then ramps at
# 1.6 m/s^2 against the 75 its motor allows, 12 ms lost at each end of every retraction.
REST_STEPS = np.array([1.0 / 256.0, 1.0 / 32.0, 1.0 / 4.0])


@dataclass
class Pieces(Records):
    """Lines and arcs of the blended path, one row per piece, in path order.

    A line runs start + unit * u for u in [0, length]. An arc of radius r starts at `start`
    with tangent unit[:3], turning towards -radial: xyz(u) = start + r (cos(u/r) - 1) radial
    + r sin(u/r) unit[:3]. On both, e = start_e + unit_e * u."""
    s_begin: np.ndarray        # (n,) path parameter at the piece's start, m
    length: np.ndarray         # (n,) m; 0 only on stop rows
    start: np.ndarray          # (n, n_axes) m
    unit: np.ndarray           # (n, n_axes) direction (arcs: at the start); e column de/ds
    radial: np.ndarray         # (n, 3) arcs: unit vector from the centre to the start; 0 on lines
    radius: np.ndarray         # (n,) m; 0 on lines
    feed: np.ndarray           # (n,) m/s: the G-code feed (rapids: the machine's rapid velocity)
    rest_end: np.ndarray       # (n,) bool: the path is at rest at the piece's end
    dwell: np.ndarray          # (n,) s at rest at the piece's end
    line: np.ndarray           # (n,) int64 source line
    current_scale: np.ndarray  # (n,)
    didt_scale: np.ndarray     # (n,)

    @property
    def s_end(self) -> np.ndarray:
        return self.s_begin + self.length


class PathState(NamedTuple):
    position: np.ndarray   # (n, n_axes) m
    tangent: np.ndarray    # (n, n_axes) dx/ds
    curvature: np.ndarray  # (n, n_axes) d2x/ds2, 1/m
    line: np.ndarray       # (n,) int64


class Horizon(NamedTuple):
    grid: PathGrid
    s: np.ndarray          # (n_points,) path parameter of every point; padding repeats the last


@dataclass(frozen=True)
class GridSettings:
    """max_ds_m: longest step (lines). max_turn_deg: most an arc turns in one step, so the solver
    resolves its centripetal acceleration: between two points a motor's share of it moves by at
    most 1 - cos(max_turn_deg / 2) (0.1 % at 5 degrees). horizon_m: path length of one horizon (the seed's
    defaults: 0.5 m on the printer, 0.3 m on the mill; the planner's parameter)."""
    max_ds_m: float = 5e-4
    max_turn_deg: float = 5.0
    horizon_m: float = 0.5

    def __post_init__(self):
        if not (math.isfinite(self.max_ds_m) and self.max_ds_m > 0.0):
            raise ValueError(f"max_ds_m must be > 0, got {self.max_ds_m!r}")
        if not 0.0 < self.max_turn_deg <= 90.0:
            raise ValueError(f"max_turn_deg must be in (0, 90], got {self.max_turn_deg!r}")
        if not (math.isfinite(self.horizon_m) and self.horizon_m > 0.0):
            raise ValueError(f"horizon_m must be > 0, got {self.horizon_m!r}")


class BlendedPath:
    def __init__(self, machine: MachineConfig, junction_steps_m_s: np.ndarray | None = None):
        """junction_steps_m_s: junction_velocity_steps(), None for no cap at tangent jumps."""
        self.machine = machine
        self.n_axes = machine.n_axes
        self.tolerance = float(machine.limits.blend_tolerance_m)
        if not self.tolerance > 0.0:
            raise ValueError(f"machine.limits.blend_tolerance_m must be > 0, got {float(self.tolerance):.9g}")
        self._actuator_velocity = np.asarray(machine.limits.actuator_max_velocity_rad_s, float)
        self._junction_steps = None if junction_steps_m_s is None else np.asarray(junction_steps_m_s, float)
        self._final = _no_pieces(self.n_axes)
        self._final_end = 0.0                # s at the end of the final pieces
        self._open: MoveBatch | None = None  # the last move, its end blend still unknown
        self._open_trim = 0.0                # what the blend before it took of its start
        self._start = np.asarray(machine.start_position_m, float)[:self.n_axes].copy()
        self._end = self._start.copy()       # where the last move added ends
        self._started = False
        self._finished = False
        # The final pieces and the provisional tail, rebuilt where they change, never on a read:
        # a reader in another thread (the node's status timer) then cannot fill it with a stale
        # mix of old and new state, as a lazy cache let it do once.
        self._pieces = self._final

    @property
    def junction_steps(self) -> np.ndarray | None:
        """Per axis, the most its velocity may step where the tangent jumps (m/s); None: no cap."""
        return None if self._junction_steps is None else self._junction_steps.copy()

    def set_junction_steps(self, junction_steps_m_s: np.ndarray) -> None:
        """New caps at tangent jumps (junction_velocity_steps of an adopted model): every speed
        limit read from now on takes them."""
        self._junction_steps = np.asarray(junction_steps_m_s, float)

    # ---- streaming input ------------------------------------------------------------------

    def add(self, batch: MoveBatch) -> None:
        if self._finished:
            raise RuntimeError("add() after finish(): the job has ended")
        if len(batch) == 0:
            return
        if not self._started:
            self._start = np.asarray(batch.start[0, :self.n_axes], float).copy()
            self._started = True
        elif not np.allclose(batch.start[0, :self.n_axes], self._end, rtol=0.0, atol=CONTIGUOUS_M):
            raise ValueError(f"line {int(batch.line[0])}: the move starts at {batch.start[0].tolist()}, "
                             f"not where the last one ended ({self._end.tolist()})")
        self._end = np.asarray(batch.end[-1, :self.n_axes], float).copy()
        moves = batch if self._open is None else self._open.concatenate(batch)
        self._extend(moves, self._open_trim, close=False)

    def finish(self) -> None:
        """The job ends: the last move ends at rest and the whole path is final."""
        if self._finished:
            return
        self._finished = True
        if self._open is not None:
            self._extend(self._open, self._open_trim, close=True)

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def start_s(self) -> float:
        """The first path parameter still held (0 until drop_before())."""
        pieces = self.pieces
        return float(pieces.s_begin[0]) if len(pieces) else self._final_end

    @property
    def end_s(self) -> float:
        """End of the known path (provisional: until more moves arrive the path rests there)."""
        pieces = self.pieces
        return float(pieces.s_end[-1]) if len(pieces) else self._final_end

    @property
    def final_s(self) -> float:
        """The geometry up to here cannot change: past it lies the half of the last move that
        the blend with the next move may still take."""
        if self._open is None:
            return self.end_s
        length = float(self._open_length())
        return self._final_end + max(0.0, 0.5 * length - self._open_trim)

    def drop_before(self, s: float) -> None:
        """Forget the pieces that end before s (nothing before s is asked for again)."""
        keep = np.searchsorted(self._final.s_end, s, side="left")
        keep = min(int(keep), max(0, len(self._final) - 1))
        if keep > 0:
            self._final = self._final.slice(keep)
            self._rebuild_pieces()

    # ---- geometry -------------------------------------------------------------------------

    @property
    def pieces(self) -> Pieces:
        """The final pieces and, while a move is open, its provisional tail (ending at rest)."""
        return self._pieces

    def _rebuild_pieces(self) -> None:
        pieces = self._final
        if self._open is not None:
            tail = _line_pieces(_Prepared(self, self._open), np.array([self._open_trim]),
                                np.zeros(1), np.ones(1, bool))
            tail.s_begin = np.array([self._final_end])
            pieces = Pieces.concatenate([self._final, tail])
        self._pieces = pieces

    def evaluate(self, s, lo=None, hi=None) -> PathState:
        """Position, tangent, curvature and source line at path parameters s (any array).

        At a piece boundary the piece starting there is used, unless lo/hi (the ends of the
        step each s lies in) say otherwise: the piece is kept within [piece after lo, piece
        before hi], so a step ending at a rest corner is evaluated on its own side."""
        s = np.asarray(s, float)
        pieces = self.pieces
        if not len(pieces):  # nothing yet: the machine rests where it starts
            rest = np.broadcast_to(self._start, s.shape + (self.n_axes,)).copy()
            zero = np.zeros_like(rest)
            return PathState(rest, zero, zero.copy(), np.zeros(s.shape, np.int64))
        index = self._index(s, "right")
        if lo is not None:
            index = np.maximum(index, self._index(np.asarray(lo, float), "right"))
        if hi is not None:
            index = np.minimum(index, self._index(np.asarray(hi, float), "left"))
        return self._state(pieces, index, s)

    def speed_limit(self, s) -> np.ndarray:
        """Most the path speed may be at s: feeds and actuator velocity limits of the pieces on
        either side of s, and 0 where the path rests.

        The model-derived per-axis limits (machine.limits.max_velocity_m_s, max_accel_m_s2)
        are NOT applied: they are the trapezoid's stand-in for the motor model, which the
        solver uses itself."""
        s = np.asarray(s, float)
        pieces = self.pieces
        if not len(pieces):
            return np.zeros(s.shape)
        flat = s.ravel()
        sides = self._sides(pieces, flat)
        return self._limit(pieces, flat, sides).reshape(s.shape)

    def rest_at(self, s) -> np.ndarray:
        """True where the path comes to rest."""
        rest_s = self.rest_points()
        return _sum_near(np.asarray(s, float), rest_s, np.ones(len(rest_s))) > 0.0

    def rest_points(self) -> np.ndarray:
        """Sorted s of the held rest points: the job start, stops, unblendable corners, the end
        of the known path."""
        pieces = self.pieces
        return np.concatenate([[0.0], pieces.s_end[pieces.rest_end]])

    def dwell_at(self, s) -> np.ndarray:
        """Seconds of dwell at each s (0 where none; several stop rows at one point add up)."""
        pieces = self.pieces
        waits = pieces.dwell > 0.0
        return _sum_near(np.asarray(s, float), pieces.s_end[waits], pieces.dwell[waits])

    # ---- grid -----------------------------------------------------------------------------

    def horizon(self, s0: float, n_points: int, settings: GridSettings | None = None) -> Horizon:
        """The grid for one horizon from s0: every piece boundary and rest point a grid point,
        steps at most max_ds_m (on arcs at most max_turn_deg of turning) and finer beside rest
        points (REST_STEPS), up to horizon_m of path or n_points, whichever comes first;
        padding after."""
        settings = settings or GridSettings()
        if n_points < 2:
            raise ValueError(f"n_points must be >= 2, got {n_points}")
        pieces = self.pieces
        if not (self.start_s - MIN_PIECE_M <= s0 <= self.end_s + MIN_PIECE_M):
            raise ValueError(f"s0 = {float(s0):.9g} lies outside the held path [{self.start_s}, {self.end_s}]")
        s = self._grid_points(pieces, float(s0), min(float(s0) + settings.horizon_m, self.end_s),
                              settings)[:n_points]
        grid, count = empty_grid(n_points, self.n_axes), len(s)
        if not len(pieces):  # no moves yet: one point, at rest where the machine starts
            grid.position[:] = self._start
            grid.valid[0] = True
            return Horizon(grid, np.zeros(n_points))
        sides = self._sides(pieces, s)
        (left, before), (right, after) = sides
        # Every point leaves on the piece after it and arrives on the piece before it (grid.py);
        # the last point, which nothing leaves, carries the piece it ends on both sides.
        last = count - 1
        position, tangent, line = after.position.copy(), after.tangent.copy(), after.line.copy()
        curvature = after.curvature.copy()
        position[last], tangent[last], line[last] = before.position[last], before.tangent[last], before.line[last]
        curvature[last] = before.curvature[last]
        fields = dict(
            ds=np.append(np.diff(s), 0.0), position=position, tangent=tangent, curvature=curvature,
            arriving_tangent=before.tangent, arriving_curvature=before.curvature,
            speed_limit=self._limit(pieces, s, sides),
            current_scale=np.minimum(pieces.current_scale[right], pieces.current_scale[left]),
            didt_scale=np.minimum(pieces.didt_scale[right], pieces.didt_scale[left]),
            valid=np.ones(count, bool), line=line)
        padded = {name: _pad(value, getattr(grid, name)) for name, value in fields.items()}
        return Horizon(PathGrid(**padded), np.concatenate([s, np.full(n_points - count, s[-1])]))

    # ---- internals ------------------------------------------------------------------------

    def _index(self, s: np.ndarray, side: str) -> np.ndarray:
        """Piece of each s: the last starting at or before s (side right) or before s (left).
        Zero-length stop pieces are never chosen when a real piece is at hand."""
        pieces = self.pieces
        index = np.searchsorted(pieces.s_begin, s, side=side) - 1
        return np.clip(index, 0, len(pieces) - 1)

    def _sides(self, pieces: Pieces, s: np.ndarray):
        """((index, state) of the piece before each s, the same of the piece after it), in one
        evaluation: they differ only at piece boundaries."""
        n = len(s)
        index = np.concatenate([self._index(s, "left"), self._index(s, "right")])
        state = self._state(pieces, index, np.concatenate([s, s]))
        halves = [PathState(*(field[part] for field in state)) for part in (slice(0, n), slice(n, None))]
        return (index[:n], halves[0]), (index[n:], halves[1])

    def _limit(self, pieces: Pieces, s: np.ndarray, sides) -> np.ndarray:
        """speed_limit() from the pieces on both sides of each s."""
        (left, before), (right, after) = sides
        tangent = np.concatenate([before.tangent, after.tangent])
        actuator = component_limit(self._actuator_velocity, _actuator_rates(self.machine, tangent))
        feed = pieces.feed[np.concatenate([left, right])]
        limit = np.minimum(feed, actuator).reshape(2, -1).min(axis=0)
        if self._junction_steps is not None:   # where the tangent jumps (pieces meet) its step times v is a velocity step
            limit = np.minimum(limit, component_limit(self._junction_steps, after.tangent - before.tangent))
        return np.where(self.rest_at(s), 0.0, limit)

    def _state(self, pieces: Pieces, index: np.ndarray, s: np.ndarray) -> PathState:
        u = np.clip(s - pieces.s_begin[index], 0.0, pieces.length[index])
        start, unit = pieces.start[index], pieces.unit[index]
        radius = pieces.radius[index]
        arc = radius > 0.0
        r = np.where(arc, radius, 1.0)
        phi = np.where(arc, u / r, 0.0)
        radial = pieces.radial[index]
        cos, sin = np.cos(phi)[..., None], np.sin(phi)[..., None]
        position = start + unit * u[..., None]
        tangent = unit.copy()
        curvature = np.zeros_like(unit)
        arc_xyz = (start[..., :3] - 2.0 * r[..., None] * np.sin(0.5 * phi)[..., None] ** 2 * radial
                   + r[..., None] * sin * unit[..., :3])
        position[..., :3] = np.where(arc[..., None], arc_xyz, position[..., :3])
        tangent[..., :3] = np.where(arc[..., None], -sin * radial + cos * unit[..., :3], unit[..., :3])
        curvature[..., :3] = np.where(arc[..., None],
                                      -(cos * radial + sin * unit[..., :3]) / r[..., None], 0.0)
        return PathState(position, tangent, curvature, pieces.line[index])

    def _grid_points(self, pieces: Pieces, s0: float, s1: float, settings: GridSettings) -> np.ndarray:
        if not len(pieces) or s1 <= s0:
            return np.array([s0])
        first, last = int(self._index(np.array(s0), "right")), int(self._index(np.array(s1), "left"))
        span = pieces.slice(first, last + 1)
        a = np.maximum(span.s_begin, s0)
        b = np.minimum(span.s_end, s1)
        width = np.maximum(b - a, 0.0)
        step = np.where(span.radius > 0.0,
                        np.minimum(settings.max_ds_m, span.radius * math.radians(settings.max_turn_deg)),
                        settings.max_ds_m)
        steps = np.where(width > MIN_PIECE_M, np.maximum(np.ceil(width / step - 1e-9), 1), 0).astype(np.int64)
        owner = np.repeat(np.arange(len(span)), steps)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(steps) - steps, steps)
        points = a[owner] + width[owner] * (k / np.maximum(steps[owner], 1))
        # Only beside the path's rest points, not beside a horizon's start at speed: there any
        # mismatch between its grid's controllable speed and the committed one would become a
        # brake over a micrometre.
        rests = self.rest_points()
        rests = rests[(rests > s0 - MIN_PIECE_M) & (rests <= s1)]
        near_rest = (rests[:, None] + np.concatenate([-REST_STEPS, REST_STEPS]) * settings.max_ds_m).ravel()
        near_rest = near_rest[(near_rest > s0) & (near_rest < s1)]
        points = np.concatenate([[s0], np.sort(np.concatenate([points, near_rest])), [s1]])
        points = points[np.concatenate([[True], np.diff(points) > MIN_PIECE_M])]
        points[-1] = s1  # the end stays exact (a boundary within MIN_PIECE_M of it was kept)
        return points if len(points) > 1 else np.array([s0])

    def _open_length(self) -> float:
        return float(np.linalg.norm(self._open.end[0, :3] - self._open.start[0, :3]))

    def _extend(self, moves: MoveBatch, trim_in: float, close: bool) -> None:
        """Pieces of moves (the first starting `trim_in` into its length); the last move stays
        open unless close, or unless it ends at rest whatever follows."""
        prepared = _Prepared(self, moves)
        n, trim, arcs = len(moves), prepared.trim, prepared.arc
        hold = not close and prepared.xyz[-1] and not prepared.rests[-1]
        emitted = n - 1 if hold else n
        trim_start = np.concatenate([[trim_in], trim])
        rest_end = prepared.rests | np.append(prepared.junction_rest, True)
        lines = _line_pieces(prepared, trim_start, np.append(trim, 0.0), rest_end).slice(0, emitted)
        pieces = _interleave(lines, prepared.arc_pieces(), arcs)
        pieces = _select(pieces, (pieces.length > MIN_PIECE_M) | pieces.rest_end)
        # Sequential sums, so each piece's s_begin + length is exactly the next one's s_begin.
        pieces.s_begin = np.cumsum(np.concatenate([[self._final_end], pieces.length]))[:-1]
        if len(pieces):
            self._final = Pieces.concatenate([self._final, pieces])
            self._final_end = float(pieces.s_begin[-1] + pieces.length[-1])
        self._open = moves.slice(n - 1) if hold else None
        self._open_trim = float(trim_start[-1]) if hold else 0.0
        self._rebuild_pieces()


class _Prepared:
    """Lengths, directions, feeds and the corner blends of a run of consecutive moves.

    Per junction j (between move j and j + 1): turn (rad), arc (an arc replaces the corner),
    radius, trim (what the arc takes of each of the two moves) and junction_rest (the path
    stops there)."""

    def __init__(self, path: BlendedPath, moves: MoveBatch):
        n_axes = path.n_axes
        self.moves = moves
        self.start = np.asarray(moves.start[:, :n_axes], float)
        self.end = np.asarray(moves.end[:, :n_axes], float)
        delta = self.end - self.start
        xyz = np.linalg.norm(delta[:, :3], axis=1)
        extrude = np.abs(delta[:, 3]) if n_axes > 3 else np.zeros(len(xyz))
        self.xyz = xyz > MIN_XYZ_LENGTH_M
        self.length = np.where(self.xyz, xyz, extrude)
        moving = self.length > 0.0
        self.unit = np.divide(delta, self.length[:, None], out=np.zeros_like(delta),
                              where=moving[:, None])
        rapid = path.machine.limits.rapid_velocity_m_s
        self.feed = np.where(moves.rapid | np.isinf(moves.feed), rapid, moves.feed)
        stalled = moving & ~(self.feed > 0.0)
        if stalled.any():
            row = int(np.argmax(stalled))
            raise ValueError(f"line {int(moves.line[row])}: a move needs a feed > 0, got {float(self.feed[row]):.9g}")
        # e-only moves, stop rows and dwells end at rest whatever follows.
        self.rests = ~self.xyz | (np.asarray(moves.dwell) > 0.0)
        self._blend(path.tolerance)

    def _blend(self, tolerance: float) -> None:
        direction1 = _normalised(self.unit[:-1, :3])
        direction2 = _normalised(self.unit[1:, :3])
        blendable = self.xyz[:-1] & self.xyz[1:] & ~self.rests[:-1]
        turn = 2.0 * np.arctan2(np.linalg.norm(direction2 - direction1, axis=1),
                                np.linalg.norm(direction2 + direction1, axis=1))
        arc = blendable & (turn >= STRAIGHT_RAD) & (turn <= REVERSAL_RAD)
        joined = blendable & (turn < STRAIGHT_RAD)
        half = np.where(arc, 0.5 * turn, 0.25)  # 0.25: any angle that divides safely
        # Deviation from the corner r (1/cos(q/2) - 1) <= tolerance; 1 - cos(x) = 2 sin^2(x/2).
        by_tolerance = tolerance * np.cos(half) / (2.0 * np.sin(0.5 * half) ** 2)
        by_length = 0.5 * np.minimum(self.length[:-1], self.length[1:]) / np.tan(half)
        radius = np.where(arc, np.minimum(by_tolerance, by_length), 0.0)
        trim = np.where(arc, np.minimum(radius * np.tan(half),
                                        0.5 * np.minimum(self.length[:-1], self.length[1:])), 0.0)
        self.turn, self.radius, self.trim, self.arc = turn, radius, trim, arc
        self.junction_rest = ~(arc | joined)
        self.direction1, self.direction2 = direction1, direction2

    def arc_pieces(self) -> Pieces:
        """Two half arcs per junction, [first half of 0, second half of 0, first half of 1, ...]
        (rows where self.arc is False are filled but unused, dropped later). Each half replaces
        the end of one move and runs at most at that move's feed, with its effort scalars and
        source line; the point between them, the corner, takes the lower feed of the two, as a
        trapezoid's junction does. (One arc at the lower feed, as before, held a travel that
        meets a print move to the print feed for up to half a millimetre of its length.)"""
        arcs, m = self.arc, len(self.arc)
        u1, u2 = self.direction1, self.direction2
        radius, turn, trim = self.radius, self.turn, self.trim
        inward = u2 - np.sum(u1 * u2, axis=1)[:, None] * u1
        inward = _normalised(inward)
        start = self.end[:m] - self.unit[:m] * trim[:, None]
        finish = self.start[1:m + 1] + self.unit[1:m + 1] * trim[:, None]
        half_length = 0.5 * np.where(arcs, radius * turn, 0.0)
        radial = -inward
        unit = np.zeros_like(start)
        unit[:, :3] = u1
        if unit.shape[1] > 3:
            unit[:, 3:] = np.divide(finish[:, 3:] - start[:, 3:], 2.0 * half_length[:, None],
                                    out=np.zeros_like(start[:, 3:]), where=arcs[:, None])
        # The corner: half the turn along the arc (Pieces: xyz(u) = start + r (cos - 1) radial + r sin unit)
        cos, sin = np.cos(0.5 * turn)[:, None], np.sin(0.5 * turn)[:, None]
        middle = start.copy()
        middle[:, :3] += radius[:, None] * ((cos - 1.0) * radial + sin * u1)
        middle[:, 3:] += unit[:, 3:] * half_length[:, None]
        middle_unit = unit.copy()
        middle_unit[:, :3] = cos * u1 - sin * radial
        moves = self.moves
        own, next_ = slice(0, m), slice(1, m + 1)

        def halves(first, second):
            both = np.empty((2 * m, *np.shape(first)[1:]), dtype=np.asarray(first).dtype)
            both[0::2], both[1::2] = first, second
            return both

        return Pieces(s_begin=np.zeros(2 * m), length=halves(half_length, half_length),
                      start=halves(start, middle), unit=halves(unit, middle_unit),
                      radial=halves(radial, cos * radial + sin * u1), radius=halves(radius, radius),
                      feed=halves(self.feed[own], self.feed[next_]),
                      rest_end=np.zeros(2 * m, bool), dwell=np.zeros(2 * m),
                      line=halves(np.asarray(moves.line[own], np.int64), np.asarray(moves.line[next_], np.int64)),
                      current_scale=halves(moves.current_scale[own], moves.current_scale[next_]).astype(float),
                      didt_scale=halves(moves.didt_scale[own], moves.didt_scale[next_]).astype(float))


def _actuator_rates(machine: MachineConfig, directions: np.ndarray) -> np.ndarray:
    """to_actuators of (n, n_axes) directions, padded to a power of two rows so that JAX
    compiles the map for a few shapes only (a grid's size changes with every horizon)."""
    n = len(directions)
    rows = 1 << max(6, (n - 1).bit_length())
    padded = np.zeros((rows, directions.shape[1]))
    padded[:n] = directions
    return to_actuators(machine, padded)[:n]


def _line_pieces(prepared: "_Prepared", trim_start, trim_end, rest_end) -> Pieces:
    """The straight part of each move: what the blends at its ends leave of it."""
    moves, n = prepared.moves, len(prepared.moves)
    return Pieces(s_begin=np.zeros(n), length=np.maximum(prepared.length - trim_start - trim_end, 0.0),
                  start=prepared.start + prepared.unit * trim_start[:, None],
                  unit=prepared.unit, radial=np.zeros((n, 3)), radius=np.zeros(n),
                  feed=prepared.feed, rest_end=np.asarray(rest_end, bool),
                  dwell=np.asarray(moves.dwell, float), line=np.asarray(moves.line, np.int64),
                  current_scale=np.asarray(moves.current_scale, float),
                  didt_scale=np.asarray(moves.didt_scale, float))


def _interleave(lines: Pieces, arcs: Pieces, has_arc: np.ndarray) -> Pieces:
    """line 0, arc 0 (its two halves), line 1, arc 1, ...: arc j (where has_arc) follows line j."""
    n = len(lines)
    m = len(arcs) // 2
    order_key = np.concatenate([2 * np.arange(n), np.repeat(2 * np.arange(m) + 1, 2)])
    present = np.concatenate([np.ones(n, bool), np.repeat(np.asarray(has_arc, bool)[:m], 2)])
    both = Pieces.concatenate([lines, arcs]) if m else lines
    order = np.argsort(order_key[present], kind="stable")
    return _select(_select(both, present), order)


def _select(pieces: Pieces, index: np.ndarray) -> Pieces:
    return Pieces(*(getattr(pieces, name)[index] for name in Pieces.__dataclass_fields__))


def _no_pieces(n_axes: int) -> Pieces:
    zero = np.zeros(0)
    return Pieces(zero, zero.copy(), np.zeros((0, n_axes)), np.zeros((0, n_axes)), np.zeros((0, 3)),
                  zero.copy(), zero.copy(), np.zeros(0, bool), zero.copy(), np.zeros(0, np.int64),
                  zero.copy(), zero.copy())


def _normalised(vectors: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norm, out=np.zeros_like(vectors), where=norm > 0.0)


def _sum_near(s: np.ndarray, at: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per s, the sum of the values whose position `at` lies within MIN_PIECE_M of s."""
    order = np.argsort(at, kind="stable")
    at, total = at[order], np.concatenate([[0.0], np.cumsum(values[order])])
    lo = np.searchsorted(at, s - MIN_PIECE_M, side="left")
    hi = np.searchsorted(at, s + MIN_PIECE_M, side="right")
    return total[hi] - total[lo]


def _pad(value: np.ndarray, template: np.ndarray) -> np.ndarray:
    out = template.copy()
    out[:len(value)] = value
    return out
