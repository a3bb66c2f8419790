"""Benchmark jobs where the dynamics bind (issue 6 section 5): short segments, sharp and shallow
corners, small arcs, all with feeds out of reach, and the built-in demo jobs with their feeds
lifted. Written as G-code text, deterministic (fixed seeds), inside a machine's work volume, so
the trapezoid and the optimizer plan exactly the same input.
"""
from __future__ import annotations

import math
import os
import re

import numpy as np

from machine_models.config import MachineConfig
from motion_control import paths

FAST_FEED_MM_MIN = 60000.0   # 1 m/s: out of reach of either machine, so the model decides


def _box(machine: MachineConfig, fraction: float = 0.6):
    """(centre, half size) in mm of a box in the middle of the work volume's xy."""
    low = np.asarray(machine.workspace_min_m[:2]) * 1e3
    high = np.asarray(machine.workspace_max_m[:2]) * 1e3
    return (low + high) / 2, (high - low) / 2 * fraction


def _header(machine: MachineConfig, name: str, start_mm) -> list[str]:
    z = machine.workspace_min_m[2] * 1e3 + 5.0 if machine.workspace_min_m[2] >= 0 else 0.0
    return [f"; benchmark job {name} for {machine.name}", "G21", "G90",
            f"G0 X{start_mm[0]:.4f} Y{start_mm[1]:.4f} Z{z:.3f}", f"G1 F{FAST_FEED_MM_MIN:.0f}"]


def _walk(machine: MachineConfig, name: str, n: int, length_mm, turn_deg, seed: int) -> str:
    """A random walk of n straight moves with lengths and heading changes drawn uniformly from
    the given ranges, reflected at the box walls."""
    rng = np.random.default_rng(seed)
    centre, half = _box(machine)
    position, heading = centre.copy(), 0.0
    lines = _header(machine, name, position)
    for _ in range(n):
        heading += math.radians(rng.uniform(*turn_deg)) * rng.choice([-1.0, 1.0])
        step = rng.uniform(*length_mm)
        target = position + step * np.array([math.cos(heading), math.sin(heading)])
        for axis in range(2):  # reflect at the walls: the turn there is a sharp corner too
            if abs(target[axis] - centre[axis]) > half[axis]:
                heading = math.pi - heading if axis == 0 else -heading
                target = position + step * np.array([math.cos(heading), math.sin(heading)])
        position = np.clip(target, centre - half, centre + half)
        lines.append(f"G1 X{position[0]:.4f} Y{position[1]:.4f}")
    return "\n".join(lines) + "\n"


def short_segments(machine: MachineConfig) -> str:
    return _walk(machine, "short_segments", 400, (0.5, 3.0), (0.0, 60.0), seed=1)


def sharp_corners(machine: MachineConfig) -> str:
    return _walk(machine, "sharp_corners", 80, (5.0, 20.0), (90.0, 150.0), seed=2)


def shallow_corners(machine: MachineConfig) -> str:
    return _walk(machine, "shallow_corners", 300, (2.0, 6.0), (3.0, 15.0), seed=3)


def small_arcs(machine: MachineConfig) -> str:
    """Full circles of 1.5-5 mm radius, alternating G2 and G3, joined by short lines."""
    rng = np.random.default_rng(4)
    centre, half = _box(machine, 0.5)
    lines = _header(machine, "small_arcs", centre)
    for k in range(30):
        radius = rng.uniform(1.5, 5.0)
        start = centre + rng.uniform(-1.0, 1.0, 2) * (half - radius)
        lines.append(f"G1 X{start[0]:.4f} Y{start[1]:.4f}")
        lines.append(f"{'G2' if k % 2 else 'G3'} X{start[0]:.4f} Y{start[1]:.4f} I{radius:.4f} J0")
    return "\n".join(lines) + "\n"


def lifted_feeds(text: str, factor: float = 10.0) -> str:
    """A job with every F word multiplied: the path stays, the feeds go out of reach."""
    return re.sub(r"F(\d+(?:\.\d*)?)", lambda m: f"F{float(m.group(1)) * factor:.0f}", text)


def demo_fast(machine: MachineConfig) -> str:
    with open(paths.builtin_job(machine), encoding="utf-8") as stream:
        return lifted_feeds(stream.read())


JOBS = {"short_segments": short_segments, "sharp_corners": sharp_corners,
        "shallow_corners": shallow_corners, "small_arcs": small_arcs, "demo_fast": demo_fast}


def write_jobs(machine: MachineConfig, directory: str, names=None) -> dict[str, str]:
    """Write the jobs as .gcode files; returns name -> path."""
    os.makedirs(directory, exist_ok=True)
    paths = {}
    for name in names or JOBS:
        path = os.path.join(directory, f"{machine.name}_{name}.gcode")
        with open(path, "w", encoding="utf-8") as stream:
            stream.write(JOBS[name](machine))
        paths[name] = path
    return paths
