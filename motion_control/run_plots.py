"""PNG plots of a run: speed along the path, and each actuator's position, velocity, acceleration."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from motion_control.run_summary import SetpointSeries, axis_states  # noqa: E402
from motion_planner.plan import save_speed_plot  # noqa: E402


def plot_speed(series: SetpointSeries, machine, path: str) -> str:
    _, axis_velocity, _ = axis_states(series, machine)
    speed = np.linalg.norm(axis_velocity[:, :3], axis=1)
    return save_speed_plot(path, series.time_s, speed, f"{machine.name}: tool speed")


def plot_actuators(series: SetpointSeries, path: str) -> str:
    """One row per actuator, columns position / velocity / acceleration: each on its own scale."""
    names = series.actuator_names
    figure, axes = plt.subplots(len(names), 3, figsize=(14, 2.2 * len(names)), sharex=True, squeeze=False)
    columns = ((series.positions, "position (rad)"), (series.velocities, "velocity (rad/s)"),
               (series.accelerations, "acceleration (rad/s^2)"))
    for row, name in enumerate(names):
        for column, (values, label) in enumerate(columns):
            axis = axes[row][column]
            axis.plot(series.time_s, values[:, row], linewidth=0.7, color=f"C{row}")
            axis.grid(alpha=0.3)
            if row == 0:
                axis.set_title(label)
            if column == 0:
                axis.set_ylabel(name)
    for axis in axes[-1]:
        axis.set_xlabel("time (s)")
    figure.suptitle("actuator setpoints")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def write_plots(series: SetpointSeries, machine, out_dir: str) -> list[str]:
    return [plot_speed(series, machine, os.path.join(out_dir, "speed.png")),
            plot_actuators(series, os.path.join(out_dir, "actuators.png"))]
