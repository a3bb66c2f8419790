"""RS274NGC ingest speed: a 5,000-line program with subroutines and loops (written here) against
a plain 5,000-line G1 file in the same run, both through motion_planner.ingest.validate_job.
The target is under a second for the program (docs/gcode.md); the ratio says what parameters,
expressions and control flow cost over plain words.

    .venv/bin/python benchmarks/bench_ingest.py [--corpus DIR]

--corpus DIR also checks every *.ngc in DIR (LinuxCNC's nc_files/) on a mill with a 20 m cube
of travel and the tool table nc_files_tools.tbl (inch: the tools the programs describe, for
cutter compensation), and prints which check clean and the first error of the others.
"""
from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os
import tempfile
import time

import numpy as np

from machine_models.config import load_machine
from machine_models.tool_table import read_tool_table
from motion_planner import ingest

LINES = 5000
REPEATS = 3
CORPUS_TOOLS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "nc_files_tools.tbl")


def ngc_program(lines: int) -> str:
    """Subroutines with arguments, nested while/repeat loops and if/else, then plain moves up
    to `lines` lines."""
    head = ["G21 G90 G17 F600", "#<_pitch> = 2.5"]
    subs = []
    for n in range(40):
        subs += [f"o<pocket{n}> sub",
                 "  #<i> = 0",
                 f"  o{100 + n} while [#<i> LT #1]",
                 f"    o{200 + n} if [#<i> MOD 2 EQ 0]",
                 "      G1 X[#2 + #<i> * #<_pitch>] Y[#3]",
                 f"    o{200 + n} else",
                 "      G1 X[#2 + #<i> * #<_pitch>] Y[#3 + SIN[#<i> * 15] * 5]",
                 f"    o{200 + n} endif",
                 "    #<i> = [#<i> + 1]",
                 f"  o{100 + n} endwhile",
                 f"  o<pocket{n}> return [#<i>]",
                 f"o<pocket{n}> endsub"]
    body = []
    n = 0
    while len(head) + len(subs) + len(body) < lines - 3:
        body += [f"o{500 + n} repeat [2]",
                 f"  o<pocket{n % 40}> call [3] [{n % 20}] [{n % 30}]",
                 f"o{500 + n} endrepeat"]
        body += [f"G1 X[#<_value> + {k} * COS[{n + k}]] Y[{n % 25} + #<_pitch> * {k}]" for k in range(8)]
        n += 1
    return "\n".join(head + subs + body + ["M2"]) + "\n"


def plain_program(lines: int) -> str:
    return "G21 G90 F600\n" + "".join(f"G1 X{i % 50}.5 Y{(i * 7) % 40}.25\n" for i in range(lines - 1))


def timed(path: str) -> tuple[ingest.CheckResult, float, float]:
    """(result, wall s, cpu s) of the best of REPEATS runs: on a shared machine the CPU time is
    the steadier figure."""
    best = None
    for _ in range(REPEATS):
        start, cpu = time.perf_counter(), time.process_time()
        result = ingest.validate_job(path)
        run = (result, time.perf_counter() - start, time.process_time() - cpu)
        best = run if best is None or run[1] < best[1] else best
    return best


def executed_lines(path: str) -> int:
    reader = ingest.open_reader(path)
    for _ in reader.batches(strict=False):
        pass
    return reader.program.executed


def corpus(directory: str) -> dict:
    mill = load_machine("cartesian_mill")
    gcode = dataclasses.replace(mill.gcode, tool_diameters_m=read_tool_table(CORPUS_TOOLS, "inch"))
    big = dataclasses.replace(mill, workspace_min_m=np.full(3, -10.0), workspace_max_m=np.full(3, 10.0),
                              gcode=gcode)
    clean, refused = [], {}
    for path in sorted(glob.glob(os.path.join(directory, "*.ngc"))):
        result = ingest.validate_job(path, big)
        name = os.path.basename(path)
        if result.ok:
            clean.append(name)
        else:
            first = result.errors[0]
            refused[name] = f"{first.line}:{first.column}: {first.message}"
    return {"clean": clean, "refused": refused}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", help="a folder of LinuxCNC .ngc files to check")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        ngc, plain = os.path.join(folder, "program.ngc"), os.path.join(folder, "plain.ngc")
        with open(ngc, "w") as stream:
            stream.write(ngc_program(LINES))
        with open(plain, "w") as stream:
            stream.write(plain_program(LINES))
        ingest.validate_job(plain)   # warm-up
        program, program_s, program_cpu = timed(ngc)
        executed = executed_lines(ngc)
        baseline, baseline_s, baseline_cpu = timed(plain)
    assert program.ok and baseline.ok, program.errors[:3]
    figures = {"program_lines": program.line_count, "executed_lines": executed, "program_moves": program.move_count,
               "program_s": round(program_s, 4), "program_cpu_s": round(program_cpu, 4),
               "plain_lines": baseline.line_count, "plain_s": round(baseline_s, 4),
               "plain_cpu_s": round(baseline_cpu, 4), "ratio_program_to_plain": round(program_s / baseline_s, 2)}
    print(f"RS274NGC program: {program.line_count} lines ({executed} executed), {program.move_count} moves, "
          f"{program_s:.3f} s wall, {program_cpu:.3f} s CPU ({'under' if program_cpu < 1.0 else 'OVER'} "
          "the 1 s target)")
    print(f"plain G1 file:    {baseline.line_count} lines, {baseline_s:.3f} s wall, {baseline_cpu:.3f} s CPU; "
          f"program / plain = {program_s / baseline_s:.1f}x")
    if args.corpus:
        result = corpus(args.corpus)
        print(f"corpus {args.corpus}: {len(result['clean'])} clean, {len(result['refused'])} refused")
        for name, reason in result["refused"].items():
            print(f"  {name}: {reason}")
        figures["corpus_clean"] = len(result["clean"])
        figures["corpus_refused"] = len(result["refused"])
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
