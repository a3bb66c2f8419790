"""`motion-control plan FILE --planner NAME`: parse and plan a job offline, without ROS.

Any planner of the registry (motion_planner.planners) runs through the same SetpointSchedule and
sampler the planner node runs, with the job clock free-running: the offline plan is the live one.
Prints the job time, path length, peak speed, the planning wall time, the planner's warm-up
(compile) time and the real-time factor (job seconds per planning wall second, warm-up
excluded), and the figures of motion_planner.plan_figures: bound_time_s (the time-optimal
reference of the optimizer's constraints over the whole job, for either planner) and
max_current_ratio (peak required / available current judged from the sampled setpoints) beside
current_margin (--json: one JSON object). --compare plans with both planners and writes the
comparison plots of motion_planner.plan_plots. --out DIR also writes
DIR/setpoints.npz (actuator positions, velocities, accelerations per sample, source lines,
interval) and DIR/speed.png (tool speed along the path vs time: for the trapezoid drawn from its
exact block profiles, for any other planner from the sampled setpoints).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
import zipfile

import numpy as np

from machine_models.config import ConfigError, MachineConfig, load_machine
from machine_models.inverse_model import plant_from_machine
from motion_planner import ingest, plan_figures, plan_plots, planners
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.path import BlendedPath
from motion_planner.optimizer.planner import OptimizingPlanner
from motion_planner.setpoint_schedule import SampleChunk, SetpointSchedule
from motion_planner.trapezoid import Blocks, PlannerSettings
from motion_planner.trapezoid.limits import junction_velocity_steps

DEFAULT_MACHINE = "corexy_printer"
CHUNK_SAMPLES = 200_000
COMPARED = ["trapezoid", "optimizer"]


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="motion-control plan", description=__doc__.splitlines()[0])
    parser.add_argument("file", help="job file (G-code, or .csv/.json points)")
    parser.add_argument("--planner", default="trapezoid", help=f"a registered planner: {planners.known()} "
                        "(default %(default)s)")
    parser.add_argument("--machine", default=DEFAULT_MACHINE, help="machine name or YAML path")
    parser.add_argument("--out", metavar="DIR", help="write setpoints.npz and speed.png here")
    parser.add_argument("--compare", action="store_true",
                        help=f"plan with {' and '.join(COMPARED)} and write the comparison plots "
                             "(speed.png, force_velocity.png, currents.png) into --out, each plan in DIR/<planner>/")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--buffer-blocks", type=int, default=PlannerSettings.buffer_size,
                        help="trapezoid look-ahead buffer (default %(default)s)")
    parser.add_argument("--sample-interval", type=float, default=0.001, metavar="S",
                        help="setpoint interval, s (default %(default)s)")
    parser.add_argument("--homing", choices=ingest.options.HOMING, default="error",
                        help="G28/G29: refuse, or home to the machine's start position")
    return parser.parse_args(argv)


def main_plan(argv: list[str]) -> int:
    args = parse_args(argv)
    try:
        machine = load_machine(args.machine)
        if not args.sample_interval > 0:
            raise ValueError(f"--sample-interval must be > 0, got {args.sample_interval}")
        names = COMPARED if args.compare else [args.planner]
        if args.compare and not args.out:
            raise ValueError("--compare writes its plots into --out DIR: give --out")
        for name in names:
            problem = planners.planner_problem(name)
            if problem:
                raise ValueError(problem)
    except (ConfigError, ValueError) as error:
        print(f"motion-control plan: {error}", file=sys.stderr)
        return 2
    reports, plans = {}, []
    try:
        for name in names:
            out_dir = os.path.join(args.out, name) if args.compare else args.out
            report, record = plan_job(args, machine, name, out_dir)
            reports[name] = report
            plans.append(record.sampled_plan(name))
    except ingest.JobError as error:
        print(f"motion-control plan: {args.file} refused:\n{error}", file=sys.stderr)
        return 1
    except (OSError, ValueError, RuntimeError) as error:
        print(f"motion-control plan: {error}", file=sys.stderr)
        return 1
    if args.compare:
        title = os.path.basename(args.file)
        written = plan_plots.write_comparison(args.out, machine, plant_from_machine(machine), plans, title)
        report = {"file": args.file, "machine": machine.name, "planners": reports, "plots": written}
        if "trapezoid" in reports and "optimizer" in reports:
            report["optimizer_over_trapezoid"] = (reports["optimizer"]["job_time_s"]
                                                  / reports["trapezoid"]["job_time_s"])
        print(json.dumps(report) if args.json else "\n".join([*(as_text(r) for r in reports.values()),
                                                              f"plots: {', '.join(written)}"]))
        return 0
    print(json.dumps(reports[args.planner]) if args.json else as_text(reports[args.planner]))
    return 0


def plan_job(args, machine: MachineConfig, planner_name: str, out_dir: str | None):
    """Plan args.file with one planner: (report, record). Raises JobError, OSError, ValueError,
    RuntimeError with messages that name what is wrong."""
    options = {"sample_interval_s": args.sample_interval, "buffer_blocks": args.buffer_blocks}
    planner, sampler = planners.load_planner(planner_name, machine, options)
    compile_s = float(planner.warm_up())
    record = JobRecord(machine, args.sample_interval)
    started = time.perf_counter()
    with SetpointArchive(out_dir, machine, args.sample_interval) as archive:
        moves = ingest.iter_moves(args.file, machine, ingest.IngestOptions(homing=args.homing))
        for chunk in run_offline(planner, sampler, moves, record):
            record.add_chunk(chunk)
            archive.add(chunk)
        wall_s = time.perf_counter() - started - archive.writing_s
        outputs = archive.finish() if out_dir else {}
    report = summary(args, machine, record, wall_s, compile_s)
    report["planner"] = planner_name
    report.update(judged_figures(machine, planner, record, options))
    if out_dir:
        plot_started = time.perf_counter()
        outputs["plot"] = record.plot(os.path.join(out_dir, "speed.png"), machine.name, planner_name)
        outputs["output_wall_s"] += time.perf_counter() - plot_started
        report.update(outputs)
    return report, record


def judged_figures(machine: MachineConfig, planner, record: "JobRecord", options: dict) -> dict:
    """bound_time_s and the current figures (plan_figures), timed apart from planning."""
    started = time.perf_counter()
    if isinstance(planner, OptimizingPlanner):
        reference, bound_options = plan_figures.planner_reference(planner), planner.options
    else:   # the trapezoid is measured against the optimizer's bound on the same job
        bound_options = plan_figures.optimizer_options(machine, options)
        reference = plan_figures.standalone_reference(plant_from_machine(machine), machine.limits.model_margin)
    record.bound_path.finish()
    bound = plan_figures.bound_time(record.bound_path, bound_options, reference)
    currents = plan_figures.judge_positions(plant_from_machine(machine), record.positions(),
                                            record.interval_s, machine.actuator_names)
    solves = getattr(planner, "records", None)
    planner_health = {} if solves is None else {
        "solves": len(solves), "fallbacks": sum(1 for r in solves if r.fallback),
        "last_fallback": next((r.fallback for r in reversed(solves) if r.fallback), "")}
    return {**planner_health, "bound_time_s": bound,
            "bound_of": "time-optimal reference of the optimizer's constraints over the whole job",
            "job_over_bound": record.job_time_s / bound if bound > 0 else math.inf,
            "max_current_ratio": currents.max_current_ratio,
            "max_current_ratio_at_s": currents.worst_time_s,
            "max_current_ratio_actuator": currents.worst_actuator,
            "max_didt_ratio": currents.max_didt_ratio,
            "current_margin": float(machine.limits.model_margin),
            "figures_wall_s": time.perf_counter() - started}


def run_offline(planner, sampler, batches, record: "JobRecord"):
    """The job's setpoint chunks, in order: the node's schedule with the job clock free-running
    (every chunk due at once, the planner asked to commit the whole job)."""
    schedule = SetpointSchedule(planner, ObservedSampler(sampler, record.add_pieces), CHUNK_SAMPLES)
    sequence = 0
    for batch in batches:
        record.add_moves(batch)
        schedule.offer(sequence, batch, end_of_job=False)
        sequence += 1
        schedule.plan()
        yield from _due(schedule)
    schedule.offer(sequence, MoveBatch.empty(), end_of_job=True)
    while schedule.progress.end_time_s is None:
        released = schedule.progress.published_chunks
        schedule.plan()
        yield from _due(schedule)
        if schedule.progress.published_chunks == released and schedule.progress.end_time_s is None:
            raise RuntimeError(f"planner {planner.name}: a cycle after the end of the job produced no setpoints")


def _due(schedule: SetpointSchedule):
    while (chunk := schedule.next_chunk(0.0, math.inf)) is not None:
        yield chunk


class ObservedSampler:
    """A sampler that shows every set of plan pieces to an observer on its way in."""

    def __init__(self, sampler, observe):
        self._sampler, self._observe = sampler, observe

    @property
    def next_time_s(self):
        return self._sampler.next_time_s

    @property
    def done(self) -> bool:
        return self._sampler.done

    def add(self, pieces) -> None:
        self._observe(pieces)
        self._sampler.add(pieces)

    def available(self) -> int:
        return self._sampler.available()

    def take(self, max_samples: int):
        return self._sampler.take(max_samples)


class JobRecord:
    """What the summary and the speed plot need, gathered as the job streams through: the path
    from the moves, the timing from the trapezoid's exact blocks when it is the planner, else from
    the sampled setpoints (tool speed by differences of the sampled positions)."""

    def __init__(self, machine: MachineConfig, interval_s: float):
        self.interval_s = interval_s
        self.moves = 0
        self.path_length_m = 0.0
        self.block_parts: list[tuple[np.ndarray, np.ndarray]] = []   # speed polyline pieces
        self.block_time_s = 0.0
        self.block_peak_m_s = 0.0
        self.blocks_seen = False
        self.samples = 0
        self.last_xyz: np.ndarray | None = None
        self.sample_speeds: list[np.ndarray] = []
        self.end_time_s = 0.0
        self._positions: list[np.ndarray] = []        # actuator positions, for the judge
        self._axis_positions: list[np.ndarray] = []   # for the comparison plots
        self.bound_path = BlendedPath(machine, junction_velocity_steps(machine, interval_s))   # the whole job, for the bound

    def add_moves(self, batch: MoveBatch) -> None:
        self.moves += len(batch)
        self.bound_path.add(batch)
        xyz = np.linalg.norm(batch.end[:, :3] - batch.start[:, :3], axis=1)
        self.path_length_m += float(np.sum(np.where(xyz > 1e-12, xyz, 0.0)))

    def add_pieces(self, pieces) -> None:
        if not isinstance(pieces, Blocks):
            return
        self.blocks_seen = True
        times, speeds = speed_polyline(pieces)
        self.block_parts.append((times + self.block_time_s, speeds))
        self.block_time_s += float(pieces.duration.sum())
        self.block_peak_m_s = max(self.block_peak_m_s, float(np.max(speeds, initial=0.0)))

    def add_chunk(self, chunk: SampleChunk) -> None:
        self.samples += len(chunk)
        self.end_time_s = float(chunk.times[-1])
        self._positions.append(np.asarray(chunk.positions, float))
        self._axis_positions.append(np.asarray(chunk.axis_positions, float))
        if self.blocks_seen:
            return  # the blocks give the exact speeds
        xyz = chunk.axis_positions[:, :3]
        joined = xyz if self.last_xyz is None else np.vstack([self.last_xyz, xyz])
        speeds = np.linalg.norm(np.diff(joined, axis=0), axis=1) / chunk.interval_s
        self.sample_speeds.append(speeds.astype(np.float32))
        self.last_xyz = xyz[-1:]

    def positions(self) -> np.ndarray:
        return np.concatenate(self._positions) if self._positions else np.zeros((0, 0))

    def sampled_plan(self, planner_name: str) -> plan_plots.SampledPlan:
        return plan_plots.SampledPlan(planner_name, self.interval_s, self.positions(),
                                      np.concatenate(self._axis_positions))

    @property
    def job_time_s(self) -> float:
        return self.block_time_s if self.blocks_seen else self.end_time_s

    @property
    def peak_speed_m_s(self) -> float:
        if self.blocks_seen:
            return self.block_peak_m_s
        return float(max((float(np.max(s, initial=0.0)) for s in self.sample_speeds), default=0.0))

    def plot(self, path: str, machine_name: str, planner_name: str) -> str:
        if self.blocks_seen:
            times = np.concatenate([t for t, _ in self.block_parts]) if self.block_parts else np.zeros(0)
            speeds = np.concatenate([s for _, s in self.block_parts]) if self.block_parts else np.zeros(0)
            how = f"{self.moves} moves"
        else:  # speed over each sample interval, drawn at the interval's middle
            speeds = np.concatenate(self.sample_speeds) if self.sample_speeds else np.zeros(0)
            times = (np.arange(len(speeds)) + 0.5) * self.interval_s
            how = "from the sampled setpoints"
        title = f"{machine_name}: {planner_name} plan, {how}, {self.job_time_s:.1f} s"
        return save_speed_plot(path, times, speeds, title)


def summary(args, machine: MachineConfig, record: JobRecord, wall_s: float, compile_s: float) -> dict:
    return {
        "file": args.file, "machine": machine.name, "planner": args.planner,
        "buffer_blocks": args.buffer_blocks, "moves": record.moves,
        "job_time_s": record.job_time_s,
        "path_length_m": record.path_length_m,
        "peak_speed_m_s": record.peak_speed_m_s,
        "planner_wall_s": wall_s,
        "compile_s": compile_s,
        "realtime_factor": record.job_time_s / wall_s if wall_s > 0 else math.inf,
    }


def as_text(report: dict) -> str:
    lines = [f"{report['file']} on {report['machine']} ({report['planner']}, "
             f"{report['buffer_blocks']}-block look-ahead): {report['moves']} moves",
             f"  job time      {report['job_time_s']:.3f} s",
             f"  path length   {report['path_length_m']:.4f} m",
             f"  peak speed    {report['peak_speed_m_s'] * 1e3:.1f} mm/s",
             f"  planning      {report['planner_wall_s']:.3f} s wall (parse, plan, sample), "
             f"{report['realtime_factor']:.0f}x real time; warm-up {report['compile_s']:.3f} s",
             f"  bound time    {report['bound_time_s']:.3f} s (job / bound {report['job_over_bound']:.3f})",
             f"  current       peak {report['max_current_ratio']:.3f} of available "
             f"(motor {report['max_current_ratio_actuator']} at {report['max_current_ratio_at_s']:.3f} s; "
             f"margin {report['current_margin']:.2f}), peak dI/dt {report['max_didt_ratio']:.3f} of available"]
    if "setpoints" in report:
        lines += [f"  {report['samples']} samples -> {report['setpoints']}, {report['plot']}"]
    return "\n".join(lines)


class SetpointArchive:
    """setpoints.npz written in constant memory: each array's samples are appended to a raw file
    chunk by chunk, and at the end given their .npy header and zipped (uncompressed). Without a
    directory it writes nothing."""

    FIELDS = {"positions": np.float64, "velocities": np.float64, "accelerations": np.float64,
              "line": np.uint32}

    def __init__(self, out_dir: str | None, machine: MachineConfig, interval_s: float):
        self.out_dir, self.machine, self.interval_s = out_dir, machine, interval_s
        self.samples = 0
        self.writing_s = 0.0      # wall time spent writing, not planning
        self._scratch = None
        self._files = {}

    def __enter__(self) -> "SetpointArchive":
        if self.out_dir:
            os.makedirs(self.out_dir, exist_ok=True)
            self._scratch = tempfile.TemporaryDirectory(dir=os.path.abspath(self.out_dir))
            self._files = {name: open(os.path.join(self._scratch.name, f"{name}.raw"), "wb")
                           for name in self.FIELDS}
        return self

    def add(self, chunk: SampleChunk) -> None:
        if not self._files:
            return
        started = time.perf_counter()
        for name, dtype in self.FIELDS.items():
            self._files[name].write(np.ascontiguousarray(getattr(chunk, name), dtype).tobytes())
        self.samples += len(chunk)
        self.writing_s += time.perf_counter() - started

    def finish(self) -> dict:
        """Write setpoints.npz; returns the report's output fields."""
        started = time.perf_counter()
        scratch = self._scratch.name
        k = self.machine.n_actuators
        for name, dtype in self.FIELDS.items():
            self._files[name].close()
            shape = (self.samples, k) if name != "line" else (self.samples,)
            with open(os.path.join(scratch, f"{name}.npy"), "wb") as target, \
                    open(os.path.join(scratch, f"{name}.raw"), "rb") as raw:
                np.lib.format.write_array_header_2_0(target, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                                              "fortran_order": False, "shape": shape})
                shutil.copyfileobj(raw, target, 1 << 20)
            os.remove(os.path.join(scratch, f"{name}.raw"))
        np.save(os.path.join(scratch, "interval_s.npy"), np.float64(self.interval_s))
        np.save(os.path.join(scratch, "actuator_names.npy"), np.array(self.machine.actuator_names))
        path = os.path.join(self.out_dir, "setpoints.npz")
        with zipfile.ZipFile(path + ".part", "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
            for name in sorted(os.listdir(scratch)):
                archive.write(os.path.join(scratch, name), name)
        shutil.move(path + ".part", path)
        self.writing_s += time.perf_counter() - started
        return {"setpoints": path, "samples": self.samples, "sample_interval_s": self.interval_s,
                "output_wall_s": self.writing_s}

    def __exit__(self, *exc_info) -> None:
        for file in self._files.values():
            file.close()
        if self._scratch is not None:
            self._scratch.cleanup()


def speed_polyline(blocks: Blocks) -> tuple[np.ndarray, np.ndarray]:
    """(times, speeds) through every profile corner: exact, since speed is piecewise linear.
    Times are one running sum of the phase durations, so they never step back."""
    phases = np.stack([np.zeros(len(blocks)), blocks.t_accel, blocks.t_cruise, blocks.t_decel,
                       blocks.dwell], axis=1)
    xyz_share = np.linalg.norm(blocks.unit[:, :3], axis=1)
    speeds = np.stack([blocks.v_entry, blocks.v_peak, blocks.v_peak, blocks.v_exit, blocks.v_exit],
                      axis=1) * xyz_share[:, None]
    return np.cumsum(phases.ravel()), speeds.ravel()


def save_speed_plot(path: str, time_s: np.ndarray, speed_m_s: np.ndarray, title: str) -> str:
    """Tool speed (mm/s) over time as a PNG at path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(figsize=(12, 4))
    axes.plot(time_s, speed_m_s * 1e3, linewidth=0.6)
    axes.set_xlabel("time (s)")
    axes.set_ylabel("tool speed (mm/s)")
    axes.set_title(title)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
