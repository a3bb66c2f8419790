"""`motion-control`: the stack's command line.

Subcommands import their module only when chosen, so `check` and `plan` start without rclpy.
"""
from __future__ import annotations

import sys

COMMANDS = {
    "run": ("motion_control.run_job", "main", "run a job through the ROS 2 node graph"),
    "check": ("motion_planner.ingest.check", "main_check", "validate a job file"),
    "plan": ("motion_planner.plan", "main_plan", "plan a job offline, without ROS"),
    "echo": ("motion_control.echo", "main", "print a topic's messages as YAML (ros2 topic echo)"),
    "bag-info": ("motion_control.bag_info", "main", "describe a recording (ros2 bag info)"),
    "bag-recover": ("recording.recover", "main", "rescue the data of a recording cut short (SIGKILL)"),
    "characterise": ("model_fitting.characterise", "main",
                     "run, record and fit a characterisation routine (motor, chirp, rl)"),
    "fit": ("model_fitting.fit_command", "main",
            "refit the planner's model from recordings of ordinary jobs"),
    "models": ("machine_models.cli", "main_models",
               "plot the machine models; print model-derived trapezoid limits"),
    "estop": ("motor_driver_bridge.operator_cli", "main_estop",
              "emergency stop: every driver holds where it is at once, until a reset"),
    "reset": ("motor_driver_bridge.operator_cli", "main_reset",
              "acknowledge a fault or an emergency stop (--release-hold: let a held axis go)"),
    "status": ("motion_control.job_cli", "main_status",
               "the job's state, progress, feed override, pause reason and the bridges' states (--watch)"),
    "pause": ("motion_control.job_cli", "main_pause", "feed hold: stop on the path and hold"),
    "resume": ("motion_control.job_cli", "main_resume", "go on from a pause or a program pause point"),
    "cancel": ("motion_control.job_cli", "main_cancel", "halt on the path, then end the job"),
    "feed": ("motion_control.job_cli", "main_feed", "feed override PCT (0-200 %), within the machine's limits"),
}


def usage() -> str:
    lines = ["usage: motion-control COMMAND [ARGS]", "", "commands:"]
    lines += [f"  {name:<10} {help_text}" for name, (_, _, help_text) in COMMANDS.items()]
    lines += ["", "motion-control COMMAND --help for a command's options"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"motion-control: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module_name, function_name, _ = COMMANDS[name]
    # Every command that jits (plan, fit, models, characterise) loads what an earlier one
    # compiled: a second `plan` of the optimizer warms up in about 2 s instead of about 25.
    from motion_control.jax_cache import enable_compilation_cache
    enable_compilation_cache()
    module = __import__(module_name, fromlist=[function_name])
    return getattr(module, function_name)(rest)


if __name__ == "__main__":
    raise SystemExit(main())
