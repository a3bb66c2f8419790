"""`motion-control plan FILE`: parse and plan a job offline, without ROS.

Prints the job time, path length, peak speed and the wall time spent parsing and planning
(--json: one JSON object). --out DIR also samples the plan and writes DIR/setpoints.npz
(actuator positions, velocities, accelerations per sample, source lines, interval) and
DIR/speed.png (tool speed along the path vs time, drawn from the exact block profiles).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
import zipfile

import numpy as np

from machine_models.config import ConfigError, MachineConfig, load_machine
from motion_planner import ingest
from motion_planner.trapezoid import Blocks, PlannerSettings, SetpointSampler, plan_moves

DEFAULT_MACHINE = "corexy_printer"
CHUNK_SAMPLES = 200_000


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="motion-control plan", description=__doc__.splitlines()[0])
    parser.add_argument("file", help="job file (G-code, or .csv/.json points)")
    parser.add_argument("--planner", choices=["trapezoid"], default="trapezoid")
    parser.add_argument("--machine", default=DEFAULT_MACHINE, help="machine name or YAML path")
    parser.add_argument("--out", metavar="DIR", help="write setpoints.npz and speed.png here")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--buffer-blocks", type=int, default=PlannerSettings.buffer_size,
                        help="look-ahead buffer (default %(default)s)")
    parser.add_argument("--sample-interval", type=float, default=0.001, metavar="S",
                        help="setpoint interval for --out, s (default %(default)s)")
    parser.add_argument("--homing", choices=ingest.options.HOMING, default="error",
                        help="G28/G29: refuse, or home to the machine's start position")
    return parser.parse_args(argv)


def main_plan(argv: list[str]) -> int:
    args = parse_args(argv)
    try:
        machine = load_machine(args.machine)
        settings = PlannerSettings(buffer_size=args.buffer_blocks)
        if not args.sample_interval > 0:
            raise ValueError(f"--sample-interval must be > 0, got {args.sample_interval}")
    except (ConfigError, ValueError) as error:
        print(f"motion-control plan: {error}", file=sys.stderr)
        return 2
    started = time.perf_counter()
    try:
        moves = ingest.iter_moves(args.file, machine, ingest.IngestOptions(homing=args.homing))
        blocks = plan_moves(machine, moves, settings)
    except ingest.JobError as error:
        print(f"motion-control plan: {args.file} refused:\n{error}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as error:
        print(f"motion-control plan: {error}", file=sys.stderr)
        return 1
    report = summary(args, machine, blocks, time.perf_counter() - started)
    if args.out:
        report.update(write_outputs(args.out, machine, blocks, args.sample_interval))
    print(json.dumps(report) if args.json else as_text(report))
    return 0


def summary(args, machine: MachineConfig, blocks: Blocks, wall_s: float) -> dict:
    xyz_share = np.linalg.norm(blocks.unit[:, :3], axis=1)  # 1 on xyz moves, 0 on e-only ones
    return {
        "file": args.file, "machine": machine.name, "planner": args.planner,
        "buffer_blocks": args.buffer_blocks, "moves": len(blocks),
        "job_time_s": float(blocks.duration.sum()),
        "path_length_m": float(np.sum(blocks.length * xyz_share)),
        "peak_speed_m_s": float(np.max(blocks.v_peak * xyz_share, initial=0.0)),
        "planner_wall_s": wall_s,
    }


def as_text(report: dict) -> str:
    lines = [f"{report['file']} on {report['machine']} ({report['planner']}, "
             f"{report['buffer_blocks']}-block look-ahead): {report['moves']} moves",
             f"  job time      {report['job_time_s']:.3f} s",
             f"  path length   {report['path_length_m']:.4f} m",
             f"  peak speed    {report['peak_speed_m_s'] * 1e3:.1f} mm/s",
             f"  parse + plan  {report['planner_wall_s']:.3f} s wall"]
    if "setpoints" in report:
        lines += [f"  {report['samples']} samples -> {report['setpoints']}, {report['plot']}"]
    return "\n".join(lines)


def write_outputs(out_dir: str, machine: MachineConfig, blocks: Blocks, interval_s: float) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    started = time.perf_counter()
    setpoints, samples = write_setpoints(os.path.join(out_dir, "setpoints.npz"), machine, blocks, interval_s)
    plot = plot_speed(os.path.join(out_dir, "speed.png"), machine, blocks)
    return {"setpoints": setpoints, "plot": plot, "samples": samples,
            "sample_interval_s": interval_s, "output_wall_s": time.perf_counter() - started}


def write_setpoints(path: str, machine: MachineConfig, blocks: Blocks, interval_s: float) -> tuple[str, int]:
    """Sample the whole job into an uncompressed .npz in constant memory: each array is
    filled chunk by chunk in a memory-mapped .npy, then the .npy files are zipped."""
    sampler = SetpointSampler(machine, interval_s)
    sampler.add(blocks)
    n, k = sampler.available(), machine.n_actuators
    with tempfile.TemporaryDirectory(dir=os.path.dirname(os.path.abspath(path))) as scratch:
        def array(name, shape, dtype):
            return np.lib.format.open_memmap(os.path.join(scratch, f"{name}.npy"), "w+", dtype, shape)
        arrays = {"positions": array("positions", (n, k), np.float64),
                  "velocities": array("velocities", (n, k), np.float64),
                  "accelerations": array("accelerations", (n, k), np.float64),
                  "line": array("line", (n,), np.uint32)}
        done = 0
        while (chunk := sampler.take(CHUNK_SAMPLES)) is not None:
            for name, target in arrays.items():
                target[done:done + len(chunk)] = getattr(chunk, name)
            done += len(chunk)
        for target in arrays.values():
            target.flush()
        np.save(os.path.join(scratch, "interval_s.npy"), np.float64(interval_s))
        np.save(os.path.join(scratch, "actuator_names.npy"), np.array(machine.actuator_names))
        with zipfile.ZipFile(path + ".part", "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
            for name in sorted(os.listdir(scratch)):
                archive.write(os.path.join(scratch, name), name)
    shutil.move(path + ".part", path)
    return path, n


def speed_polyline(blocks: Blocks) -> tuple[np.ndarray, np.ndarray]:
    """(times, speeds) through every profile corner: exact, since speed is piecewise linear.
    Times are one running sum of the phase durations, so they never step back."""
    phases = np.stack([np.zeros(len(blocks)), blocks.t_accel, blocks.t_cruise, blocks.t_decel,
                       blocks.dwell], axis=1)
    xyz_share = np.linalg.norm(blocks.unit[:, :3], axis=1)
    speeds = np.stack([blocks.v_entry, blocks.v_peak, blocks.v_peak, blocks.v_exit, blocks.v_exit],
                      axis=1) * xyz_share[:, None]
    return np.cumsum(phases.ravel()), speeds.ravel()


def plot_speed(path: str, machine: MachineConfig, blocks: Blocks) -> str:
    times, speeds = speed_polyline(blocks)
    title = f"{machine.name}: trapezoid plan, {len(blocks)} moves, {times[-1] if len(times) else 0:.1f} s"
    return save_speed_plot(path, times, speeds, title)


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
