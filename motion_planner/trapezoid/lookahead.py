"""Streaming look-ahead over a bounded block buffer, GRBL style, vectorised per batch.

Semantics: moves enter a buffer of N blocks one at a time; when it is full the oldest block is
released, final, and the tail of the buffer is always planned to end at rest, so a release is
always safe. A released block fixes the entry speed of the next one. The entry speed of block j
is therefore final once blocks j..j+N-2 are known: with S the prefix sum of 2*a*L,

    v_j^2 <= min( min_{k in [j, j+N-2]} (vmax_k^2 + S_k), S_{j+N-1} ) - S_j      (reverse pass)
    v_j^2  = min_{k <= j} (bound_k^2 - S_k) + S_j                                (forward pass)

The reverse pass of GRBL (decelerate backwards from rest at the tail, capped by the junction
limits) is the sliding-window minimum; the forward pass (accelerate from the fixed entry) is a
running minimum. Both are exact and run as numpy scans over a whole batch instead of Python
loops. As GRBL's planned pointer does, a junction also becomes final early when the reverse
pass does not bind it (its speed is at its junction limit or is acceleration limited from a
final one): adding blocks can only raise the reverse bound. Results do not depend on how the
moves are cut into batches.
"""
from __future__ import annotations

import time

import numpy as np

from machine_models.config import MachineConfig
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid.junction import JunctionModel
from motion_planner.trapezoid.limits import DirectionLimits, derive_in_background, with_model
from motion_planner.trapezoid.profile import Blocks, Moves
from motion_planner.trapezoid.settings import PlannerSettings

# Below a picometre the xyz part of a move is rounding noise: the move is e-only or a stop.
MIN_XYZ_LENGTH_M = 1e-12


def sliding_min(values: np.ndarray, width: int) -> np.ndarray:
    """out[p] = min(values[p : p + width]) (truncated at the end); inf for width 0."""
    n = len(values)
    if width <= 0:
        return np.full(n, np.inf)
    table, span = values.copy(), 1
    while 2 * span <= width and span < n:  # table[p] = min(values[p : p + span])
        table[:n - span] = np.minimum(table[:n - span], table[span:])
        span *= 2
    shift = width - span
    if 0 < shift < n:
        table[:n - shift] = np.minimum(table[:n - shift], table[shift:])
    return table


def reverse_pass(cap2: np.ndarray, prefix: np.ndarray, window: int) -> np.ndarray:
    """Speed squared bound at junctions 0..n from decelerating to the caps of the next
    window - 1 junctions and to rest `window` junctions ahead (or at the last junction n).

    A junction's own cap is left out (the caller takes the min), so a cap that binds is
    kept exactly rather than through prefix sums."""
    n = len(prefix) - 1
    reach = cap2 + prefix
    later = np.append(sliding_min(reach[1:], window - 1), np.inf)
    rest_at = np.minimum(np.arange(n + 1) + window, n)
    return np.minimum(later, prefix[rest_at]) - prefix


def forward_pass(bound2: np.ndarray, prefix: np.ndarray) -> np.ndarray:
    """Speed squared at junctions 0..n: accelerate from junction 0 within the bounds; where a
    junction's own bound binds it is returned exactly."""
    own = bound2 - prefix
    running = np.minimum.accumulate(own)
    return np.where(running == own, bound2, np.maximum(running + prefix, 0.0))


class TrapezoidPlanner:
    """Streaming planner: add() MoveBatches, finish() at the end of the job, pop_final() blocks.

    add() takes batches of any size: moves beyond the free slots push the oldest blocks out,
    final, exactly as feeding them one at a time into a full buffer would. free_slots counts the
    buffer minus pending and unpopped final blocks, for callers that pace their input.

    It implements motion_planner.setpoint_schedule.Planner: step() is pop_final() (the look-ahead
    works as moves arrive, so a cycle only hands over what became final)."""

    name = "trapezoid"
    cost = 0.0                   # no optimisation, no cost
    constraint_violation = None  # limits hold by construction; nothing is measured
    fallbacks = 0                # no solver, so nothing to fall back from
    last_fallback = ""

    def __init__(self, machine: MachineConfig, settings: PlannerSettings | None = None):
        self.settings = settings or PlannerSettings()
        self._use_machine(machine)
        self.n_axes = machine.n_axes
        self._model_version = 1      # the machine config's nominal model (ModelParams version 1)
        self._adoption = None        # (version, future of the machine with its derived limits)
        self._pending = self._no_moves()
        self._entry2 = 0.0           # fixed entry speed squared of the first pending block
        self._previous = None        # the last move added, for the next junction
        self._final: list[Blocks] = []
        self._unpopped = 0
        self._finished = False

    @property
    def buffer_size(self) -> int:
        return self.settings.buffer_size

    @property
    def pending(self) -> int:
        """Blocks in the buffer whose plan may still change."""
        return len(self._pending)

    @property
    def free_slots(self) -> int:
        return max(0, self.buffer_size - self.pending - self._unpopped)

    def has_room(self) -> bool:
        return self.free_slots > 0

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def done(self) -> bool:
        """finish() was called and every block has been popped."""
        return self._finished and not self._final

    @property
    def model_version(self) -> int:
        return self._model_version

    def step(self, need_until_s: float) -> Blocks:
        """One planning cycle: a derived model adopted, then the blocks final since the last
        cycle. The look-ahead needs no horizon, so need_until_s is not used."""
        if self._adoption:
            self._apply_adoption()
        return self.pop_final()

    def warm_up(self) -> float:
        """JAX's first kinematics call (its dispatch compiles once per shape) happens here."""
        started = time.perf_counter()
        self.limits.speed_and_accel(np.eye(self.n_axes))
        return time.perf_counter() - started

    @property
    def current_margin(self) -> float:
        """The margin the limits in use were derived at (1.0 under limits.source config)."""
        return float(self.machine.limits.model_margin)

    def adopt_model(self, plant, version: int, margin: float | None = None) -> str:
        """Plan with a new machine model. Under limits.source config the configured limits stay.
        Under limits.source models the axis limits are derived again from the model
        (machine_models.model_limits: seconds of JAX work, the first time in a process also its
        compilation). Before the first move that happens at once, so the whole job runs on the new
        model. Mid-job it happens in a background thread, so the planning cycles go on meanwhile;
        the first step() after it is done applies the limits to every block not yet final, and
        only then does model_version change. margin: the current margin to derive them at (None:
        limits.model_margin)."""
        if self.machine.limits.source != "models":
            self._model_version = version
            return f"model version {version}: limits.source is {self.machine.limits.source}, configured limits kept"
        if self._previous is None:
            self._adoption = None
            self._use_machine(with_model(self.machine, plant, margin))
            self._model_version = version
            return f"model version {version}: trapezoid limits derived from it before the first move"
        self._adoption = (version, derive_in_background(self.machine, plant, margin))
        return f"model version {version}: deriving the trapezoid limits from it"

    @property
    def adopting(self) -> int | None:
        """Version of a model whose limits are being derived, or None."""
        return self._adoption[0] if self._adoption else None

    def _apply_adoption(self) -> None:
        version, derived = self._adoption
        if not derived.done():
            return
        self._adoption = None
        self._use_machine(derived.result())  # a failed derivation raises here: the job fails loudly
        self._rederive_pending()
        self._model_version = version

    def _use_machine(self, machine: MachineConfig) -> None:
        self.machine = machine
        self.limits = DirectionLimits(machine, self.settings.path_accel_m_s2)
        self.junctions = JunctionModel(machine, self.settings, self.limits)

    def _rederive_pending(self) -> None:
        """New limits for the pending moves. The entry speed of the first is final, and lower
        limits may not allow it, or may not leave room to slow down from it within the buffer:
        then the old limits stay on the shortest leading stretch after which the new ones can be
        met (when none is that short, on all of it; the plan is never discontinuous). While
        cruising, the pending blocks are just the distance needed to stop, so a weaker model
        takes effect from the next move added, a stronger one at once."""
        old = self._pending
        n = len(old)
        if n == 0:
            return
        fresh = old.slice(0)
        self._limit(fresh)
        fresh.max_entry2 = self._junction_caps(old.slice(0, 1), fresh)
        for keep in range(n + 1):
            candidate = Moves.concatenate([old.slice(0, keep), fresh.slice(keep)]) if keep else fresh
            if 0 < keep < n:  # the junction between old and new limits: the lower cap of both
                candidate.max_entry2 = candidate.max_entry2.copy()
                candidate.max_entry2[keep] = min(old.max_entry2[keep], fresh.max_entry2[keep])
            if keep == n or self._entry_holds(candidate):
                break
        self._pending = candidate
        self._previous = candidate.slice(n - 1)
        self._plan()

    def _entry_holds(self, moves: Moves) -> bool:
        """The fixed entry speed is within the moves' first cruise speed, and decelerating from
        it to the later junction caps and to rest at the end of the window is possible."""
        prefix = np.concatenate([[0.0], np.cumsum(2.0 * moves.accel * moves.length)])
        cap2 = np.append(moves.max_entry2, 0.0)
        cap2[0] = self._entry2
        later2 = reverse_pass(cap2, prefix, self.buffer_size - 1)
        slack = 1e-9 * self._entry2 + 1e-15
        return bool(later2[0] + slack >= self._entry2 and moves.nominal2[0] + slack >= self._entry2)

    def add(self, batch: MoveBatch) -> None:
        if self._finished:
            raise RuntimeError("add() after finish(): the job has ended")
        if len(batch) == 0:
            return
        moves = self._prepare(batch)
        self._pending = Moves.concatenate([self._pending, moves])
        self._plan()

    def finish(self) -> None:
        """The job ends: the last block ends at rest and every block becomes final."""
        self._finished = True
        self._plan()

    def flush(self) -> None:
        """Release every buffered block now, the last one ending at rest; the next move starts
        from rest. What a starved GRBL buffer does: a stop in the path, never a limit exceeded."""
        self._plan(release_all=True)

    def pop_final(self) -> Blocks:
        """All blocks final since the last call (possibly none), in order."""
        blocks = Blocks.concatenate(self._final) if self._final else Blocks.empty(self.n_axes)
        blocks.end_of_job = self._finished
        self._final, self._unpopped = [], 0
        return blocks

    def _prepare(self, batch: MoveBatch) -> Moves:
        """Directions, lengths, speed and acceleration limits and junction caps of a batch."""
        start = batch.start[:, :self.n_axes]
        delta = batch.end[:, :self.n_axes] - start
        xyz = np.linalg.norm(delta[:, :3], axis=1)
        extrude = np.abs(delta[:, 3]) if self.n_axes > 3 else np.zeros(len(xyz))
        length = np.where(xyz > MIN_XYZ_LENGTH_M, xyz, np.where(extrude > 0.0, extrude, 0.0))
        moving = length > 0.0
        unit = np.divide(delta, length[:, None], out=np.zeros_like(delta), where=moving[:, None])
        feed = np.where(batch.rapid | np.isinf(batch.feed), self.machine.limits.rapid_velocity_m_s,
                        batch.feed)
        stalled = moving & ~(feed > 0.0)
        if stalled.any():
            line = int(batch.line[np.argmax(stalled)])
            raise ValueError(f"line {line}: a move needs a feed > 0, got {feed[np.argmax(stalled)]!r}")
        zero = np.zeros(len(length))
        moves = Moves(start=start, unit=unit, length=length, nominal2=zero, accel=zero.copy(),
                      max_entry2=zero.copy(), stop=(~moving) | (batch.dwell > 0.0),
                      dwell=np.asarray(batch.dwell, float), line=np.asarray(batch.line, np.int64),
                      feed=np.asarray(feed, float))
        self._limit(moves)
        previous = self._rest_move() if self._previous is None else self._previous
        moves.max_entry2 = self._junction_caps(previous, moves)
        self._previous = moves.slice(len(moves) - 1)
        return moves

    def _limit(self, moves: Moves) -> None:
        """Set the cruise speed and acceleration limits of moves from the current limits."""
        moving = moves.length > 0.0
        speed, accel = self.limits.speed_and_accel(moves.unit)
        moves.nominal2 = np.where(moving, np.minimum(moves.feed, speed), 0.0) ** 2
        moves.accel = np.where(moving, accel, 0.0)

    def _junction_caps(self, previous: Moves, moves: Moves) -> np.ndarray:
        """Entry speed squared caps: junction model, both nominal speeds, a stop before."""
        before = Moves.concatenate([previous, moves.slice(0, -1)])
        caps = self.junctions.max_speed2(before.unit, moves.unit, before.length, moves.length,
                                         before.accel, moves.accel)
        caps = np.minimum(caps, np.minimum(before.nominal2, moves.nominal2))
        return np.where(before.stop, 0.0, caps)

    def _rest_move(self) -> Moves:
        """A stop standing before the first move: the job starts at rest."""
        rest = self._no_moves(1)
        rest.stop[:] = True
        return rest

    def _no_moves(self, n: int = 0) -> Moves:
        zero = np.zeros(n)
        return Moves(np.zeros((n, self.n_axes)), np.zeros((n, self.n_axes)), zero, zero.copy(),
                     zero.copy(), zero.copy(), np.zeros(n, bool), zero.copy(), np.zeros(n, np.int64),
                     zero.copy())

    def _plan(self, release_all: bool = False) -> None:
        """Replan the buffer and release the blocks whose entry and exit are final."""
        moves = self._pending
        n = len(moves)
        if n == 0:
            return
        prefix = np.concatenate([[0.0], np.cumsum(2.0 * moves.accel * moves.length)])
        cap2 = np.append(moves.max_entry2, 0.0)  # the tail ends at rest
        cap2[0] = self._entry2
        later2 = reverse_pass(cap2, prefix, self.buffer_size - 1)
        speed2 = forward_pass(np.minimum(cap2, later2), prefix)
        released = n if self._finished or release_all else self._final_blocks(cap2, later2, speed2)
        if released:
            self._final.append(Blocks.plan(moves.slice(0, released), speed2[:released],
                                           speed2[1:released + 1]))
            self._unpopped += released
            self._pending = moves.slice(released)
            self._entry2 = float(speed2[released])

    def _final_blocks(self, cap2, later2, speed2) -> int:
        """How many leading blocks have both junctions final: the look-ahead window is
        complete, or the reverse pass does not bind (at the cap, or below the later bound)."""
        n = len(speed2) - 1
        junction = np.arange(n + 1)
        final = (junction + self.buffer_size - 1 <= n) | (speed2 < later2) | (speed2 == cap2)
        final[0], final[n] = True, False  # the first is fixed; the tail's rest is provisional
        return int(np.argmin(final)) - 1


def plan_moves(machine: MachineConfig, batches, settings: PlannerSettings | None = None) -> Blocks:
    """Plan a whole job (an iterable of MoveBatch) into one set of final blocks."""
    planner = TrapezoidPlanner(machine, settings)
    parts = []
    for batch in batches:
        planner.add(batch)
        parts.append(planner.pop_final())
    planner.finish()
    parts.append(planner.pop_final())
    return Blocks.concatenate(parts)
