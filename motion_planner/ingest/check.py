"""`motion-control check FILE [--machine M] [--json]`: validate a job without running it.

Exit 0 when the job is valid, 1 when it is not (or cannot be read), 2 for a bad machine or
option. `--json` prints one JSON object (CheckResult.to_json_dict()); otherwise the errors, one
`file:line:column: message` a line, then a short summary.
"""
from __future__ import annotations

import argparse
import json
import sys

from machine_models.config import ConfigError, load_machine
from motion_planner.ingest.job import EXTENSIONS, validate_job
from motion_planner.ingest.options import FLAVORS, HOMING, IngestOptions
from motion_planner.ingest.summary import CheckResult


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="motion-control check", description=__doc__.splitlines()[0])
    parser.add_argument("file", help=f"job file ({' '.join(EXTENSIONS)})")
    parser.add_argument("--machine", help="machine name or YAML path: checks its work volume and e axis")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--homing", choices=HOMING, default="error",
                        help="G28/G29: refuse, or home to the machine's start position")
    parser.add_argument("--flavor", choices=FLAVORS, help="G-code flavour (default: by extension)")
    parser.add_argument("--tolerance", type=float, default=IngestOptions.chordal_tolerance_m,
                        metavar="M", help="arc chordal tolerance, m (default %(default)g)")
    return parser.parse_args(argv)


def as_text(result: CheckResult) -> str:
    lines = [str(error) for error in result.errors]
    if result.error_count > len(result.errors):
        lines.append(f"... {result.error_count - len(result.errors)} more")
    verdict = "valid" if result.ok else f"INVALID: {result.error_count} error(s)"
    (x0, y0, z0), (x1, y1, z1) = result.bounds_m
    lines += [
        f"{result.file}: {verdict}",
        f"  {result.line_count} lines, {result.move_count} moves, path {result.path_length_m:.4f} m",
        f"  bounds x [{x0:.4f}, {x1:.4f}] y [{y0:.4f}, {y1:.4f}] z [{z0:.4f}, {z1:.4f}] m, "
        f"end {', '.join(f'{v:.4f}' for v in result.end_position_m)} m",
    ]
    for name, counts in (("ignored", result.ignored), ("skipped", result.skipped),
                         ("warned (skipped with their line)", result.warned)):
        if counts:
            lines.append(f"  {name}: " + ", ".join(f"{code} x{count}" for code, count in counts.items()))
    lines += [f"  warning: {warning}" for warning in result.warnings]
    if result.pauses:
        lines.append("  pauses at line " + ", ".join(f"{p['line']} ({p['code']})" for p in result.pauses))
    if result.feed_overrides:
        lines.append("  feed override (M220) at line " + ", ".join(
            f"{o['line']} ({o['factor'] * 100:g}%)" for o in result.feed_overrides))
    lines += [f"  {m['kind']} (line {m['line']}): {m['text']}" for m in result.messages]
    return "\n".join(lines)


def empty_job_error(result: CheckResult) -> str | None:
    """A valid job that does not move the machine is refused too: there is nothing to run."""
    if result.ok and result.path_length_m == 0.0:
        return f"{result.file}: the job has no moves (nothing to run)"
    return None


def main_check(argv: list[str]) -> int:
    args = parse_args(argv)
    try:
        machine = load_machine(args.machine) if args.machine else None
        options = IngestOptions(homing=args.homing, flavor=args.flavor, chordal_tolerance_m=args.tolerance)
    except (ConfigError, ValueError) as error:
        print(f"motion-control check: {error}", file=sys.stderr)
        return 2
    try:
        result = validate_job(args.file, machine, options)
    except (OSError, ValueError) as error:
        print(f"motion-control check: {args.file}: {getattr(error, 'strerror', None) or error}",
              file=sys.stderr)
        return 1
    empty = empty_job_error(result)
    if args.json:
        report = result.to_json_dict()
        if empty:
            report.update(ok=False, empty=True)
        print(json.dumps(report))
    else:
        print(as_text(result))
    if empty:
        print(empty, file=sys.stderr)
    return 0 if result.ok and not empty else 1


if __name__ == "__main__":
    raise SystemExit(main_check(sys.argv[1:]))
