"""PNG plots of the models: torque-speed curves per actuator, acceleration-velocity envelopes per
axis against the trapezoid box (seed 5.7.1), and direction limits of coupled axes (CoreXY x, y).

Figures are built with matplotlib's object API (no pyplot state), so plotting from a node or a
test never touches a display backend.
"""
from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from machine_models.envelope import (acceleration_interval, box_acceleration, coupled_groups,
                                     direction_no_load_speed, move_limits, no_load_speed,
                                     torque_speed_curve, trapezoid_limits_from_models)
from machine_models.inverse_model import plant_from_machine


def _grid(n_panels: int, width: float = 5.0, height: float = 3.6):
    columns = min(2, n_panels)
    rows = -(-n_panels // columns)
    figure = Figure(figsize=(width * columns, height * rows))
    panels = figure.subplots(rows, columns, squeeze=False).ravel()
    for extra in panels[n_panels:]:
        extra.set_visible(False)
    return figure, panels[:n_panels]


def _save(figure: Figure, path: str, legend_from=None) -> str:
    """Write the PNG; legend_from: a panel whose legend goes below all panels, off the data."""
    bottom = 0.0
    if legend_from is not None:
        handles, labels = legend_from.get_legend_handles_labels()
        figure.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
        bottom = 0.9 / figure.get_figheight() * -(-len(labels) // 3) * 0.45
    figure.tight_layout(rect=(0.0, bottom, 1.0, 1.0))
    figure.savefig(path, dpi=110)
    return path


def plot_torque_speed(machine, path: str) -> str:
    """Available torque against rotor speed per actuator: hard and tanh bounds, nominal and true."""
    nominal, true = plant_from_machine(machine), plant_from_machine(machine, truth=True)
    top = float(jnp.max(no_load_speed(nominal.motors)))
    speeds = np.linspace(-1.15, 1.15, 461) * top
    curves = {
        "hard (judge)": (torque_speed_curve(nominal.motors, speeds), "-", "tab:blue"),
        "tanh, eq. 5.6 (optimizer)": (torque_speed_curve(nominal.motors, speeds, smooth=True), "--",
                                      "tab:orange"),
        "hard, true machine": (torque_speed_curve(true.motors, speeds), ":", "tab:red"),
    }
    figure, panels = _grid(machine.n_actuators)
    for j, (panel, name) in enumerate(zip(panels, machine.actuator_names)):
        for label, ((lower, upper), style, color) in curves.items():
            panel.plot(speeds, np.asarray(upper)[:, j], style, color=color, label=label)
            panel.plot(speeds, np.asarray(lower)[:, j], style, color=color)
        stall = float(no_load_speed(nominal.motors)[j])
        for edge in (-stall, stall):
            panel.axvline(edge, color="gray", linewidth=0.6)
        panel.axhline(0.0, color="black", linewidth=0.5)
        panel.set_title(f"actuator {name}: torque-speed (V/ke = {stall:.0f} rad/s)")
        panel.set_xlabel("rotor speed (rad/s)")
        panel.set_ylabel("motor torque (N m)")
        panel.grid(alpha=0.3)
    figure.suptitle(f"{machine.name}: torque the drivers can deliver")
    return _save(figure, path, legend_from=panels[0])


def _box(panel, max_velocity, max_accel, **style):
    panel.add_patch(Rectangle((-max_velocity, -max_accel), 2 * max_velocity, 2 * max_accel, **style))


def _axis_envelope(plant, axis: int, speeds, margin):
    """(lo, hi) path acceleration along one axis, NaN where nothing is feasible."""
    direction = jnp.zeros(plant.kinematics.matrix.shape[1]).at[axis].set(1.0)
    lo, hi = (np.asarray(x) for x in acceleration_interval(plant, direction, speeds, margin))
    empty = lo > hi
    return np.where(empty, np.nan, lo), np.where(empty, np.nan, hi)


def _unused_share(speeds, lo, hi, max_velocity, max_accel):
    """Share of the margined envelope outside the trapezoid box (what the box leaves unused)."""
    height = np.nan_to_num(hi - lo)
    envelope = np.trapezoid(height, speeds)
    return 1.0 - 4.0 * max_velocity * max_accel / envelope if envelope > 0 else 0.0


def plot_envelopes(machine, path: str, margin: float, limits) -> str:
    """Per axis moving alone: the (velocity, acceleration) region the motors deliver, at 100% and
    at the margin, for the nominal and the true machine, against the trapezoid boxes."""
    nominal, true = plant_from_machine(machine), plant_from_machine(machine, truth=True)
    max_velocity, max_accel = limits
    figure, panels = _grid(machine.n_axes)
    for k, (panel, name) in enumerate(zip(panels, machine.axis_names)):
        top = float(direction_no_load_speed(nominal, jnp.eye(machine.n_axes)[k]))
        speeds = np.linspace(-1.05, 1.05, 421) * top
        lo_m, hi_m = _axis_envelope(nominal, k, speeds, margin)
        lo_1, hi_1 = _axis_envelope(nominal, k, speeds, 1.0)
        lo_t, hi_t = _axis_envelope(true, k, speeds, 1.0)
        panel.fill_between(speeds, lo_m, hi_m, color="tab:green", alpha=0.3,
                           label=f"model envelope at {margin:.0%} (unused outside the box)")
        panel.plot(speeds, hi_1, color="tab:green", linewidth=0.8, label="model envelope at 100%")
        panel.plot(speeds, lo_1, color="tab:green", linewidth=0.8)
        panel.plot(speeds, hi_t, ":", color="tab:red", label="true machine at 100%")
        panel.plot(speeds, lo_t, ":", color="tab:red")
        _box(panel, max_velocity[k], max_accel[k], facecolor="tab:blue", alpha=0.35,
             label="trapezoid box from the models")
        _box(panel, machine.limits.max_velocity_m_s[k], machine.limits.max_accel_m_s2[k],
             fill=False, edgecolor="black", linestyle="--", label="configured trapezoid limits")
        unused = _unused_share(speeds, lo_m, hi_m, max_velocity[k], max_accel[k])
        panel.set_title(f"axis {name} alone: {unused:.0%} of the envelope unused by the box")
        panel.set_xlabel(f"{name} velocity (m/s)")
        panel.set_ylabel(f"{name} acceleration (m/s^2)")
        reach = np.nanmax(np.abs(np.concatenate([lo_1, hi_1])))
        panel.set_ylim(-1.1 * reach, 1.1 * reach)
        mass = float(machine.axes.moving_mass_kg[k])
        if mass > 0:
            panel.secondary_yaxis("right", functions=(lambda a, m=mass: a * m,
                                                      lambda f, m=mass: f / m)).set_ylabel("moving mass x a (N)")
        panel.grid(alpha=0.3)
    figure.suptitle(f"{machine.name}: acceleration-velocity envelopes, one axis moving")
    return _save(figure, path, legend_from=panels[0])


def plot_direction_limits(machine, path: str, margin: float, limits) -> str | None:
    """For axes sharing actuators: along each direction in their plane, the acceleration the
    trapezoid limits allow against the largest that fits at the allowed speed. None if no axes
    share actuators."""
    groups = [g for g in coupled_groups(machine.kinematic_params.matrix) if len(g) == 2]
    if not groups:
        return None
    plant = plant_from_machine(machine)
    max_velocity, max_accel = limits
    angles = np.linspace(0.0, 2.0 * np.pi, 361)
    figure, panels = _grid(len(groups), width=6.0, height=4.0)
    for panel, (i, k) in zip(panels, groups):
        directions = np.zeros((angles.size, machine.n_axes))
        directions[:, i], directions[:, k] = np.cos(angles), np.sin(angles)
        speed, accel = move_limits(directions, max_velocity, max_accel)
        reachable = np.asarray(box_acceleration(plant, directions, speed, margin))
        degrees = np.degrees(angles)
        panel.plot(degrees, reachable, color="tab:green", label=f"fits at the allowed speed ({margin:.0%})")
        panel.plot(degrees, accel, color="tab:blue", label="allowed by the trapezoid limits")
        panel.set_xlabel(f"move direction in the {machine.axis_names[i]}{machine.axis_names[k]} plane (deg)")
        panel.set_ylabel("path acceleration (m/s^2)")
        panel.set_xticks(np.arange(0, 361, 45))
        panel.grid(alpha=0.3)
        panel.legend(fontsize=8)
    figure.suptitle(f"{machine.name}: straight moves in every direction of coupled axes")
    return _save(figure, path)


def write_model_plots(machine, out_dir: str, margin: float = 0.8, move_length_m: float | None = 0.01):
    """All model plots of a machine into out_dir (created); returns the paths written."""
    os.makedirs(out_dir, exist_ok=True)
    limits = trapezoid_limits_from_models(machine, margin, move_length_m)
    stem = os.path.join(out_dir, machine.name)
    paths = [plot_torque_speed(machine, f"{stem}_torque_speed.png"),
             plot_envelopes(machine, f"{stem}_envelopes.png", margin, limits),
             plot_direction_limits(machine, f"{stem}_directions.png", margin, limits)]
    return [p for p in paths if p is not None]
