"""`motion-control models`: plots of the machine models and trapezoid limits derived from them.

    motion-control models plot --machine corexy_printer --out runs/models
    motion-control models limits --machine cartesian_mill --margin 0.8
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from machine_models.config import ConfigError, load_machine


def _margin(text: str) -> float:
    value = float(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def _length(text: str) -> float:
    value = float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="motion-control models", description=__doc__.splitlines()[0])
    commands = top.add_subparsers(dest="command", required=True)
    plot = commands.add_parser("plot", help="torque-speed curves and envelopes as PNG files")
    limits = commands.add_parser("limits", help="print trapezoid limits chosen from the models")
    for command in (plot, limits):
        command.add_argument("--machine", required=True, help="machine name or YAML path")
        command.add_argument("--margin", type=_margin, default=0.8,
                             help="share of the available current the limits may use (default 0.8)")
        choice = command.add_mutually_exclusive_group()
        choice.add_argument("--move-length", type=_length, default=0.01, metavar="M",
                            help="choose the box that makes a rest-to-rest move of M metres fastest "
                                 "(default 0.01)")
        choice.add_argument("--area", action="store_true", help="choose the box of largest area instead")
    plot.add_argument("--out", required=True, help="directory for the PNG files")
    limits.add_argument("--truth", action="store_true",
                        help="use the simulator's true models instead of the nominal ones")
    return top


def format_limits(machine, max_velocity, max_accel, header: str) -> str:
    """A table against the configured limits, and YAML lines to paste into the machine file."""
    lines = [header, f"{'axis':<6}{'max_velocity_m_s':>18}{'max_accel_m_s2':>16}   configured"]
    for k, name in enumerate(machine.axis_names):
        configured = f"{machine.limits.max_velocity_m_s[k]:g} m/s, {machine.limits.max_accel_m_s2[k]:g} m/s^2"
        lines.append(f"{name:<6}{max_velocity[k]:>18.4f}{max_accel[k]:>16.3f}   {configured}")
    rounded = lambda values: ", ".join(f"{v:.4g}" for v in np.asarray(values))  # noqa: E731
    lines += ["", f"max_velocity_m_s: [{rounded(max_velocity)}]", f"max_accel_m_s2: [{rounded(max_accel)}]"]
    return "\n".join(lines)


def main_models(argv: list[str] | None = None) -> int:
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    move_length = None if args.area else args.move_length
    try:
        machine = load_machine(args.machine)
    except ConfigError as error:
        print(f"motion-control models: {error}", file=sys.stderr)
        return 2
    if args.command == "plot":
        from machine_models.plots import write_model_plots  # late: matplotlib only when plotting
        for path in write_model_plots(machine, args.out, args.margin, move_length):
            print(path)
        return 0
    from machine_models.envelope import trapezoid_limits_from_models
    max_velocity, max_accel = trapezoid_limits_from_models(machine, args.margin, move_length, args.truth)
    criterion = "largest box area" if move_length is None else f"fastest {move_length * 1e3:g} mm move"
    models = "true (simulator)" if args.truth else "nominal"
    header = (f"{machine.name}: trapezoid limits from the {models} models, current within "
              f"{args.margin:.0%} of available, criterion: {criterion}")
    print(format_limits(machine, max_velocity, max_accel, header))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_models())
