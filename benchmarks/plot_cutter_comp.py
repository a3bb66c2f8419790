"""Cutter radius compensation on a profile of lines and arcs: the programmed path (no
compensation), G41 outside and G42 inside with a 10 mm tool, drawn to docs/cutter_comp.png, and
the outside profile's length against the independent figure (perimeter + 2 pi r: the offset
lines keep their length, the offset arcs and the convex corner arcs add one full turn of r).

    .venv/bin/python benchmarks/plot_cutter_comp.py [--out docs/cutter_comp.png]
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from motion_planner import ingest

# a 60 x 40 mm plate with a 10 mm radius corner, clockwise from (0, 0): line 4 north, 5 east,
# 6 the corner arc, 7 south, 8 west; 9 the exit
PROFILE = "Y40\nX50\nG2 X60 Y30 I0 J-10\nG1 Y0\nX0\n"
PERIMETER_MM = 40 + 50 + math.pi * 10 / 2 + 30 + 60
RADIUS_MM = 5.0


def expected_loop_mm() -> float:
    """Lines 5-8 of the G41 path: the closed offset loop (perimeter + 2 pi r) less line 4's side
    (40 mm) and the quarter corner arc at (0, 0) joining the entry to it (line 4's)."""
    return PERIMETER_MM + 2 * math.pi * RADIUS_MM - 40 - math.pi / 2 * RADIUS_MM


def program(mode: str) -> str:
    start = "G0 X-20 Y-20\n" if mode != "G42.1" else "G0 X20 Y20\n"
    comp = f"{mode} D10 G1 X0 Y0\n" if mode else "G1 X0 Y0\n"
    return "G21 G90 F600\n" + start + comp + PROFILE + "G40 G1 X-20 Y-20\n"


def path(text: str):
    with tempfile.TemporaryDirectory() as folder:
        name = os.path.join(folder, "job.ngc")
        with open(name, "w") as stream:
            stream.write(text)
        batches = list(ingest.iter_moves(name))
    start = np.concatenate([b.start for b in batches])
    end = np.concatenate([b.end for b in batches])
    line = np.concatenate([b.line for b in batches])
    return start, end, line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join("docs", "cutter_comp.png"))
    args = parser.parse_args()
    figure, axes = plt.subplots(figsize=(7, 5.5))
    for mode, label, style in (("", "programmed", "k-"), ("G41.1", "G41 D10 (outside)", "C0-"),
                               ("G42.1", "G42 D10 (inside)", "C3-")):
        start, end, line = path(program(mode))
        xy = np.vstack([start[:1, :2], end[:, :2]]) * 1000
        axes.plot(xy[:, 0], xy[:, 1], style, lw=1.2, label=label)
        if mode == "G41.1":
            loop = np.isin(line, [5, 6, 7, 8])
            measured = float(np.sum(np.hypot(*(end[loop, :2] - start[loop, :2]).T))) * 1000
            print(f"G41 outside, lines 5-8: {measured:.4f} mm; independent: {expected_loop_mm():.4f} mm")
    axes.set_aspect("equal")
    axes.set_xlabel("x (mm)")
    axes.set_ylabel("y (mm)")
    axes.set_title("cutter radius compensation, 10 mm tool")
    axes.legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    figure.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
