"""The optimizing planner: a receding horizon over the blended path (seed 5.6.1.6, 5.6.2).

Every cycle (step) solves one horizon from the end of what was already committed:

    grid    the blended path from the committed point, at most horizon_m long, ending at rest
            where the final geometry ends or where the horizon ends (path.BlendedPath.horizon)
    bound   the time-optimal speeds under the hard model (reference.py): Adam's warm start
            beyond the last solution, and the yardstick of optimality
    solve   Adam from the previous solution rolled forward (solver.py)
    check   the solution against the hard model (current at the ends and middle of every step,
            dI/dt over the setpoint interval); a non-finite or violating solve falls back to
            the repaired reference (never anything non-finite)
    commit  a prefix of the solution (commit_fraction of the horizon, or less when the job
            clock needs less) becomes final: a Stretch the sampler turns into setpoints

Committing only a prefix of a solution that ends at rest is what makes every commit safe, as a
trapezoid look-ahead's tail at rest does: from the committed point the rest of the solution is
a feasible way to stop on geometry that can no longer change.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import time

from typing import Mapping

import numpy as np

from machine_models.config import MachineConfig
from machine_models.inverse_model import Plant, plant_from_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.path import BlendedPath, GridSettings
from motion_planner.optimizer.settings import SolverSettings
from motion_planner.optimizer.solver import Solver
from motion_planner.optimizer.timing import PathSampler
from motion_planner.trapezoid.limits import derive_in_background, junction_velocity_steps

# Where a solution ends at rest before its horizon end (the end of a horizon that is not the end
# of the path), the previous solution braked: it is not a warm start there. This much of the
# previous horizon's tail is replaced by the reference.
WARM_TAIL_FRACTION = 0.2
# Fallback margins, tried in turn when a solve is not healthy: fractions of the planner's margin.
FALLBACK_MARGINS = (1.0, 0.9, 0.75, 0.5)
# Below this the path parameter has not moved (m).
EPSILON_M = 1e-9


@dataclasses.dataclass(frozen=True)
class OptimizerOptions:
    """What the optimizing planner is told; validated where it is read (here)."""
    horizon_m: float = 0.5          # path per horizon (seed: 500 mm printer, 300 mm mill)
    n_points: int = 1536            # grid points per horizon (fixed: one compile)
    max_ds_m: float = 5e-4          # longest grid step on lines
    max_turn_deg: float = 3.0       # most an arc turns within one grid step
    commit_fraction: float = 0.8    # most of a horizon committed per solve (the rest, 100 mm on the printer, is look-ahead)
    sample_interval_s: float = 0.001
    solver: SolverSettings = SolverSettings()

    def __post_init__(self):
        if not (math.isfinite(self.horizon_m) and self.horizon_m > 0):
            raise ValueError(f"horizon_m must be > 0, got {self.horizon_m!r}")
        if not (isinstance(self.n_points, int) and self.n_points >= 16):
            raise ValueError(f"n_points must be an integer >= 16, got {self.n_points!r}")
        if not 0.0 < self.commit_fraction <= 1.0:
            raise ValueError(f"commit_fraction must be in (0, 1], got {self.commit_fraction!r}")
        if not self.sample_interval_s > 0:
            raise ValueError(f"sample_interval_s must be > 0, got {self.sample_interval_s!r}")
        GridSettings(self.max_ds_m, self.max_turn_deg, self.horizon_m)   # validates those


@dataclasses.dataclass
class Stretch:
    """A committed part of the plan: path parameters s and path speeds v at its points (the
    first where the previous stretch ended). The sampler's input (PlanPieces).

    `path` is a snapshot of the blended path taken when the stretch was committed: the sampler
    runs on the node's timer while the planner adds moves in its worker thread, so the sampler
    evaluates geometry on a snapshot of its own, never on the path being extended. (The path
    only ever replaces its arrays, never writes into them, so a shallow copy is a snapshot.)"""
    s: np.ndarray
    v: np.ndarray
    end_of_job: bool = False
    path: BlendedPath | None = None

    def __len__(self) -> int:
        return max(0, len(self.s) - 1)


@dataclasses.dataclass
class SolveRecord:
    """What one cycle did, for status, diagnostics and benchmarks."""
    wall_s: float
    cost: float
    time_s: float           # the solution's time over the horizon
    bound_time_s: float     # the reference's time over the same horizon
    committed_s: float      # motion time committed
    committed_m: float
    current_use: float      # worst hard-model required / (margin x available), solver's steps
    fallback: str           # '' or why the fallback was used


class OptimizingPlanner:
    """Receding-horizon optimizing planner behind the Planner protocol (setpoint_schedule)."""

    name = "optimizer"

    def __init__(self, machine: MachineConfig, options: OptimizerOptions | None = None):
        self.machine = machine
        self.options = options or OptimizerOptions()
        self.path = BlendedPath(machine, junction_velocity_steps(machine, self.options.sample_interval_s))
        self.grid_settings = GridSettings(self.options.max_ds_m, self.options.max_turn_deg,
                                          self.options.horizon_m)
        self.margin = float(machine.limits.model_margin)
        self.plant: Plant = plant_from_machine(machine)
        self._model_version = 1
        self._solver: Solver | None = None
        self._s, self._v, self._time = 0.0, 0.0, 0.0   # end of what was committed
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self._flushed: list[Stretch] = []    # committed by flush(), handed over by the next step()
        self.sampled = SampledUpTo()         # how far the sampler has sampled (it sets it)
        self._ended = False
        self.records: list[SolveRecord] = []
        self.fallbacks = 0
        self.repairs_failed = 0
        self.last_fallback = ""
        self._cost = 0.0
        self._violation: float | None = None
        self._junction_derivation = None     # a Future: the adopted model's axis limits, for the junction caps
        self._pending = 0

    # ---- the Planner protocol ---------------------------------------------------------------
    @property
    def model_version(self) -> int:
        return self._model_version

    @property
    def cost(self) -> float:
        return self._cost

    @property
    def constraint_violation(self) -> float | None:
        return self._violation

    @property
    def pending(self) -> int:
        """Path pieces (moves and corner blends) held beyond the committed point, as counted
        when the path or the committed point last changed. The status timer reads this from its
        own thread: counting on the path there filled the path's lazy piece cache while this
        thread extended it, and a stale cache once cut a stretch past the path's final end."""
        return self._pending

    def _count_pending(self) -> None:
        pieces = self.path.pieces
        self._pending = int(len(pieces) - np.searchsorted(pieces.s_end, self._s + EPSILON_M)) if len(pieces) else 0

    @property
    def buffer_size(self) -> int:
        return self.options.n_points

    @property
    def free_slots(self) -> int:
        return max(0, self.buffer_size - self.pending)

    @property
    def finished(self) -> bool:
        return self.path.finished

    @property
    def solver(self) -> Solver:
        if self._solver is None:
            self._solver = compiled_solver(self.options.solver, self.options.n_points,
                                           self.machine.n_axes, self.machine.n_actuators)
        return self._solver

    def warm_up(self) -> float:
        """Compile the solver (once per process and shape); returns the seconds it took."""
        started = time.perf_counter()
        self.solver
        return time.perf_counter() - started

    def add(self, moves: MoveBatch) -> None:
        self.path.add(moves)
        self._count_pending()

    def finish(self) -> None:
        self.path.finish()
        self._count_pending()

    def flush(self) -> None:
        """The path did not arrive in time: commit what is known, to rest at its final end;
        the next step() hands it over."""
        self._flushed.append(self._commit_until(math.inf, everything=True))
        self._count_pending()

    @property
    def current_margin(self) -> float:
        return self.margin

    def adopt_model(self, plant: Plant, version: int, margin: float | None = None) -> str:
        """Plan with a new model (and margin, None: keep it) from the next solve on; the solver
        takes both as arguments, so nothing recompiles. What was committed stays as planned."""
        self.plant = plant
        self._model_version = int(version)
        if margin is not None:
            self.margin = float(margin)
        self._previous = None      # solved for the old model: the reference restarts the warm start
        if self.machine.limits.source == "models":   # the junction caps follow the model's acceleration limits
            self._junction_derivation = derive_in_background(self.machine, plant, self.margin)
        return f"optimizer: model version {version} at margin {self.margin:.3f} from the next horizon on"

    @property
    def deriving_junction_caps(self) -> bool:
        """Whether the adopted model's junction caps are still being derived (the model itself
        is in use from the next horizon on already)."""
        return self._junction_derivation is not None

    def _apply_junction_caps(self) -> None:
        """Once derived, the adopted model's acceleration limits cap the velocity steps where the
        path's tangent jumps, for every horizon from then on (the speed limits are read from the
        path at each horizon); until then the previous caps stand."""
        derivation = self._junction_derivation
        if derivation is None or not derivation.done():
            return
        self._junction_derivation = None
        machine = derivation.result()    # a failed derivation raises here: the job fails loudly
        self.path.set_junction_steps(junction_velocity_steps(machine, self.options.sample_interval_s))

    def step(self, need_until_s: float) -> Stretch:
        """One cycle: commit motion until job time need_until_s where the path allows (offline:
        need_until_s = inf, one horizon's commit per call)."""
        self._apply_junction_caps()
        parts, self._flushed = self._flushed, []
        parts.append(self._commit_until(need_until_s, everything=False))
        self._count_pending()
        return self._joined([p for p in parts if len(p) or p.end_of_job])

    # ---- the cycle --------------------------------------------------------------------------
    def _commit_until(self, need_until_s: float, everything: bool) -> Stretch:
        parts = []
        while not self._ended:
            part = self._solve_and_commit(need_until_s, everything)
            if part is None:
                break
            parts.append(part)
            if self._time >= need_until_s or not math.isfinite(need_until_s) and not everything:
                break
        return self._joined(parts)

    def _joined(self, parts: list[Stretch]) -> Stretch:
        if not parts:
            return Stretch(np.array([self._s]), np.array([self._v]), path=copy.copy(self.path))
        s = np.concatenate([parts[0].s] + [p.s[1:] for p in parts[1:]])
        v = np.concatenate([parts[0].v] + [p.v[1:] for p in parts[1:]])
        return Stretch(s, v, end_of_job=parts[-1].end_of_job, path=parts[-1].path)

    def _solve_and_commit(self, need_until_s: float, everything: bool) -> Stretch | None:
        final = self.path.final_s
        if self.path.finished and final - self._s <= EPSILON_M:
            self._ended = True
            return Stretch(np.array([self._s]), np.array([self._v]), end_of_job=True,
                           path=copy.copy(self.path))
        full_view = self._s + self.options.horizon_m <= final or self.path.finished
        if final - self._s <= EPSILON_M or not (full_view or everything or math.isfinite(need_until_s)):
            return None    # wait for more path: committing now would stop at its end
        started = time.perf_counter()
        grid, s = self._grid()
        count = grid.count
        if count < 2:
            return None
        solver = self.solver
        grid, v_ref = self._feasible_reference(grid, self.margin)
        result = solver.solve(grid, self._v, self.plant, self.margin, self._warm_start(s, v_ref, count))
        v, fallback = result.v, ""
        if not (result.finite and result.within_limits):
            v, fallback = self._fallback(grid, result, v_ref)
        k = self._commit_index(grid, s, v, need_until_s, everything, full_view)
        committed = Stretch(s[:k + 1].copy(), v[:k + 1].copy(), path=copy.copy(self.path))
        committed.end_of_job = self.path.finished and k == count - 1 and s[k] >= final - EPSILON_M
        dt = _step_times(grid.ds[:k], v[:k + 1])
        self._record(started, result, v_ref, grid, v, committed, dt, fallback)
        self._s, self._v = float(s[k]), float(v[k])
        self._time += float(dt.sum() + self.path.dwell_at(s[1:k + 1]).sum())
        self._previous = (s[:count].copy(), v[:count].copy())
        self._ended = committed.end_of_job
        # The sampler may still need the path behind the committed point (its samples lag the
        # commits by up to the lead): forget only what it has sampled past.
        self.path.drop_before(min(self._s, self.sampled.s))
        return committed

    def _grid(self):
        """The horizon from the committed point, cut where the final geometry ends and at rest
        there (the horizon's own end rests as the solver ends every horizon at rest)."""
        horizon = self.path.horizon(self._s, self.options.n_points, self.grid_settings)
        grid, s = horizon.grid, horizon.s
        beyond = grid.valid & (s > self.path.final_s + EPSILON_M)
        if beyond.any():
            keep = np.asarray(grid.valid & ~beyond)
            last = int(np.count_nonzero(keep)) - 1
            speed_limit = np.where(keep, grid.speed_limit, 0.0)
            speed_limit[last] = 0.0
            ds = np.where(keep, grid.ds, 0.0)
            ds[last] = 0.0
            grid = grid._replace(valid=keep, speed_limit=speed_limit, ds=ds)
        return grid, s

    def _feasible_reference(self, grid, margin: float):
        """(grid with its speed limits cut where the reference was repaired, speeds): the
        time-optimal reference repaired where it breaks the hard model (one compiled call,
        solver.repaired_reference)."""
        v, grid, repaired = self.solver.feasible_reference(grid, self._v, self.plant, margin)
        if not repaired:
            self.repairs_failed += 1
        return grid, v

    def _warm_start(self, s: np.ndarray, v_ref: np.ndarray, count: int) -> np.ndarray:
        """The previous solution rolled forward where it still holds, the reference beyond."""
        if self._previous is None:
            return v_ref
        s_prev, v_prev = self._previous
        reach = s_prev[-1] - WARM_TAIL_FRACTION * (s_prev[-1] - s_prev[0])
        rolled = np.interp(s, s_prev, v_prev)
        inside = (s <= reach) & (np.arange(len(s)) < count)
        return np.where(inside, np.minimum(rolled, v_ref), v_ref)

    def _fallback(self, grid, result, v_ref):
        """The repaired reference (v_ref, at the full margin), or where that is not finite the
        reference at smaller margins: a conservative plan, hard-model feasible."""
        self.fallbacks += 1
        why = ("non-finite solve" if not result.finite else
               f"current use {result.current_use:.3f}, dI/dt use {result.didt_use:.3f}")
        for fraction in FALLBACK_MARGINS:
            v = v_ref if fraction == 1.0 else self._feasible_reference(grid, self.margin * fraction)[1]
            if np.all(np.isfinite(v)):
                self.last_fallback = f"{why}: reference at {fraction:.2f} x margin"
                return v, self.last_fallback
        self.last_fallback = f"{why}: rest"
        return np.where(np.arange(len(grid.ds)) == 0, self._v, 0.0), self.last_fallback

    def _commit_index(self, grid, s, v, need_until_s, everything, full_view) -> int:
        """Last point of the committed prefix: commit_fraction of the horizon the grid covers (a
        solve takes tens to hundreds of ms here, so each commits far more than one 10 Hz cycle
        executes), only what the job clock needs while the path ahead is short, all of it at the
        job's end or when flushing."""
        count = grid.count
        last = count - 1
        if everything or (self.path.finished and s[last] >= self.path.final_s - EPSILON_M
                          and s[last] - self._s <= self.options.commit_fraction * self.options.horizon_m):
            return last
        # Of the horizon the grid covers: on dense geometry (small arcs) the grid's points run
        # out before horizon_m, and a fraction of horizon_m would commit the stop at its end.
        span = min(self.options.horizon_m, float(s[last]) - self._s)
        limit = self._s + self.options.commit_fraction * span
        k = max(1, int(np.searchsorted(s[:count], limit, side="right")) - 1)
        if math.isfinite(need_until_s) and not full_view:
            # The path ahead is short (not yet arrived): commit only what the clock needs now,
            # since what is committed must stop where the known path ends.
            elapsed = self._time + np.concatenate([[0.0], np.cumsum(_step_times(grid.ds[:last], v[:count]))])
            k = max(1, min(int(np.searchsorted(elapsed, need_until_s, side="left")), last))
        return min(k, last)

    def _record(self, started, result, v_ref, grid, v, committed, dt, fallback) -> None:
        ref_time = float(_step_times(grid.ds[:grid.count - 1], v_ref[:grid.count]).sum())
        time_s = float(_step_times(grid.ds[:grid.count - 1], v[:grid.count]).sum())
        self._cost = float(result.cost) if np.isfinite(result.cost) else 0.0
        self._violation = max(0.0, float(result.current_use) - 1.0) if np.isfinite(result.current_use) else None
        self.records.append(SolveRecord(
            wall_s=time.perf_counter() - started, cost=self._cost, time_s=time_s,
            bound_time_s=ref_time, committed_s=float(dt.sum()),
            committed_m=float(committed.s[-1] - committed.s[0]),
            current_use=float(result.current_use), fallback=fallback))


def _step_times(ds: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Duration of each step at constant path acceleration: 2 ds / (v0 + v1); 0 for empty steps."""
    ds = np.asarray(ds, float)
    pair = v[:-1] + v[1:]
    return np.divide(2.0 * ds, pair, out=np.zeros_like(ds), where=(ds > 0) & (pair > 0))


@dataclasses.dataclass
class SampledUpTo:
    """The path parameter of the sampler's next sample, shared by a planner and its sampler so
    that the planner never forgets path the sampler still has to sample (one float: reading
    and writing it from the two threads is atomic)."""
    s: float = 0.0


class OptimizerSampler(PathSampler):
    """The path sampler taking the planner's Stretches (the Sampler protocol)."""

    def __init__(self, machine: MachineConfig, path: BlendedPath, interval_s: float, sampled: SampledUpTo):
        super().__init__(machine, path, interval_s)
        self.sampled = sampled

    def take(self, max_samples: int):
        chunk = super().take(max_samples)
        if chunk is not None:
            self.sampled.s = self.next_sample_s
        return chunk

    def add(self, pieces: Stretch) -> None:
        if len(pieces.s) == 1 and not pieces.end_of_job:
            return
        self.path = pieces.path
        super().add(pieces.s, pieces.v, pieces.end_of_job)


_SOLVERS: dict[tuple, Solver] = {}


def compiled_solver(settings: SolverSettings, n_points: int, n_axes: int, n_actuators: int) -> Solver:
    """One compiled solver per process and shape: a planner is made per job, the compile (tens
    of seconds on this CPU) happens once, at the node's warm-up."""
    key = (settings, n_points, n_axes, n_actuators)
    if key not in _SOLVERS:
        _SOLVERS[key] = Solver(settings, n_points, n_axes, n_actuators)
    return _SOLVERS[key]


OPTION_KEYS = ("horizon_m", "n_points", "max_ds_m", "max_turn_deg", "commit_fraction", "sample_interval_s")


def options_from(machine: MachineConfig, options: Mapping) -> OptimizerOptions:
    """OptimizerOptions from a node's or the command line's settings: the keys above and
    solver.* (SolverSettings); horizon_m 0 or absent takes the machine's limits.optimizer_horizon_m."""
    values = {key: options[key] for key in OPTION_KEYS if key in options}
    if not values.get("horizon_m"):
        values["horizon_m"] = machine.limits.optimizer_horizon_m
    solver = dict(options)
    if "sample_interval_s" in options:   # the solver's dI/dt is taken over the setpoint interval
        solver.setdefault("solver.didt_interval_s", options["sample_interval_s"])
    return OptimizerOptions(solver=SolverSettings.from_parameters(solver), **values)


def load_planner(machine: MachineConfig, options: Mapping):
    """The planner registry's entry (motion_planner.planners): (planner, sampler) for one job."""
    planner = OptimizingPlanner(machine, options_from(machine, options))
    # The sampler runs on the node's timer: it gets its own snapshot of the (still empty) path,
    # then each stretch's (Stretch.path), never the path the planning thread extends.
    sampler = OptimizerSampler(machine, copy.copy(planner.path), planner.options.sample_interval_s,
                               planner.sampled)
    return planner, sampler
