"""PNG plots comparing planners on one job (issue 6 section 7), all drawn from the sampled
setpoints themselves (what the drivers are sent), so every planner is drawn the same way:

- speed.png: tool speed along the path against time, every planner on one axis;
- force_velocity.png: per axis, the (velocity, acceleration) states visited over the model's
  envelope for that axis moving alone at the model margin, and the trapezoid's box (the seed's
  5.7.1 figure); the right axis reads the same as moving mass x acceleration (N);
- currents.png: per actuator (rows) and planner (columns), the required current against the
  available one (exact dq bounds, and the margin the planners plan with) over time.

Velocities and accelerations are finite differences of the sampled positions (central, and the
second difference), the currents the inverse model of them: the setpoint judge's view.
"""
from __future__ import annotations

import os
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from machine_models import kinematics
from machine_models.config import MachineConfig
from machine_models.envelope import acceleration_interval, direction_no_load_speed
from machine_models.inverse_model import Plant, required_currents
from machine_models.motor import dq_current_bounds

# Most points drawn per curve: longer series are thinned by a stride (plots of hour-long jobs).
MAX_POINTS = 40_000
COLORS = {"trapezoid": "tab:blue", "optimizer": "tab:orange"}


class SampledPlan(NamedTuple):
    """One planner's setpoints for a job."""
    planner: str
    interval_s: float
    positions: np.ndarray        # (n, n_actuators) rad
    axis_positions: np.ndarray   # (n, n_axes) m

    @property
    def job_time_s(self) -> float:
        return (len(self.positions) - 1) * self.interval_s


class Derived(NamedTuple):
    time_s: np.ndarray           # (n - 2,) interior samples
    speed_m_s: np.ndarray        # (n - 2,) tool (xyz) speed
    axis_velocity: np.ndarray    # (n - 2, n_axes)
    axis_accel: np.ndarray       # (n - 2, n_axes)
    required_a: np.ndarray       # (n - 2, n_actuators)
    lower_a: np.ndarray
    upper_a: np.ndarray


def derive(plant: Plant, plan: SampledPlan) -> Derived:
    """Differences of the sampled positions and the currents they require (float64 differences,
    float32 model: positions of tens of rad move by microradians per sample)."""
    q, dt = np.asarray(plan.positions, float), plan.interval_s
    speed = (q[2:] - q[:-2]) / (2 * dt)
    accel = (q[2:] - 2 * q[1:-1] + q[:-2]) / (dt * dt)
    x = np.asarray(plan.axis_positions, float)
    axis_velocity = (x[2:] - x[:-2]) / (2 * dt)
    axis_accel = (x[2:] - 2 * x[1:-1] + x[:-2]) / (dt * dt)
    velocity_from_q = kinematics.forward_kinematics(plant.kinematics, jnp.asarray(speed))
    accel_from_q = kinematics.forward_kinematics(plant.kinematics, jnp.asarray(accel))
    required = np.asarray(required_currents(plant, velocity_from_q, accel_from_q), float)
    lower, upper = (np.asarray(b, float) for b in dq_current_bounds(plant.motors, jnp.asarray(speed)))
    time_s = dt * np.arange(1, len(q) - 1)
    return Derived(time_s, np.linalg.norm(axis_velocity[:, :3], axis=1), axis_velocity, axis_accel,
                   required, lower, upper)


def _thin(*arrays):
    stride = max(1, -(-len(arrays[0]) // MAX_POINTS))
    return [a[::stride] for a in arrays]


def _color(name: str, index: int) -> str:
    return COLORS.get(name, f"C{index + 2}")


def plot_speeds(path: str, machine: MachineConfig, runs: dict[str, Derived], title: str) -> str:
    figure = Figure(figsize=(12, 4))
    axes = figure.subplots()
    for index, (name, run) in enumerate(runs.items()):
        time_s, speed = _thin(run.time_s, run.speed_m_s)
        end = run.time_s[-1] if len(run.time_s) else 0.0
        axes.plot(time_s, speed * 1e3, linewidth=0.7, color=_color(name, index), label=f"{name}: {end:.2f} s")
    axes.set_xlabel("time from job start (s)")
    axes.set_ylabel("tool speed along the path (mm/s)")
    axes.set_title(f"{machine.name}: {title}")
    axes.grid(alpha=0.3)
    axes.legend(loc="upper right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    return path


def _axis_envelope(plant: Plant, axis: int, speeds, margin):
    direction = jnp.zeros(plant.kinematics.matrix.shape[1]).at[axis].set(1.0)
    lo, hi = (np.asarray(b, float) for b in acceleration_interval(plant, direction, jnp.asarray(speeds), margin))
    empty = lo > hi
    return np.where(empty, np.nan, lo), np.where(empty, np.nan, hi)


def plot_force_velocity(path: str, machine: MachineConfig, plant: Plant, runs: dict[str, Derived],
                        title: str) -> str:
    """Per moving axis, states visited over the single-axis envelope and the trapezoid box. An
    axis that moves together with others (CoreXY x with y) sees a different envelope; the one
    drawn is for the axis alone, the reference the seed's figure uses."""
    margin = float(machine.limits.model_margin)
    moving = [k for k in range(machine.n_axes)
              if any(np.ptp(run.axis_velocity[:, k]) > 1e-6 for run in runs.values())]
    columns = min(2, len(moving)) or 1
    rows = -(-len(moving) // columns) or 1
    figure = Figure(figsize=(6.0 * columns, 4.4 * rows))
    panels = np.atleast_1d(figure.subplots(rows, columns, squeeze=False).ravel())
    for extra in panels[len(moving):]:
        extra.set_visible(False)
    for panel, k in zip(panels, moving):
        name = machine.axis_names[k]
        top = float(direction_no_load_speed(plant, jnp.eye(machine.n_axes)[k]))
        speeds = np.linspace(-1.02, 1.02, 409) * top
        lo, hi = _axis_envelope(plant, k, speeds, margin)
        panel.fill_between(speeds, lo, hi, color="tab:green", alpha=0.18,
                           label=f"model envelope, axis alone, at {margin:.0%}")
        v_box, a_box = machine.limits.max_velocity_m_s[k], machine.limits.max_accel_m_s2[k]
        panel.add_patch(Rectangle((-v_box, -a_box), 2 * v_box, 2 * a_box, fill=False, edgecolor="tab:blue",
                                  linewidth=1.2, linestyle="--", label="trapezoid box"))
        reach_v, reach_a = v_box, a_box
        for index, (planner, run) in enumerate(runs.items()):
            velocity, accel = _thin(run.axis_velocity[:, k], run.axis_accel[:, k])
            panel.scatter(velocity, accel, s=1.5, alpha=0.35, linewidths=0, color=_color(planner, index),
                          label=f"{planner} states", rasterized=True)
            reach_v = max(reach_v, float(np.max(np.abs(velocity), initial=0.0)))
            reach_a = max(reach_a, float(np.max(np.abs(accel), initial=0.0)))
        panel.set_xlim(-1.15 * reach_v, 1.15 * reach_v)
        panel.set_ylim(-1.15 * reach_a, 1.15 * reach_a)
        panel.set_xlabel(f"{name} velocity (m/s)")
        panel.set_ylabel(f"{name} acceleration (m/s^2)")
        mass = float(machine.axes.moving_mass_kg[k])
        if mass > 0:
            panel.secondary_yaxis("right", functions=(lambda a, m=mass: a * m, lambda f, m=mass: f / m)
                                  ).set_ylabel("moving mass x a (N)")
        panel.set_title(f"axis {name}")
        panel.grid(alpha=0.3)
        legend = panel.legend(loc="upper right", fontsize=7, markerscale=6)
        for handle in legend.legend_handles:
            handle.set_alpha(1.0)
    figure.suptitle(f"{machine.name}: {title}: states visited against the model and the trapezoid box")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    return path


def plot_currents(path: str, machine: MachineConfig, runs: dict[str, Derived], title: str) -> str:
    """Rows: actuators; columns: planners; one y scale per row so the planners compare. The
    available current drawn is the bound on the side the current is asked for (the dq bounds
    differ by direction at speed), as magnitudes, so one line each reads as required vs available."""
    margin = float(machine.limits.model_margin)
    names = list(runs)
    rows = machine.n_actuators
    figure = Figure(figsize=(6.5 * len(names), 2.3 * rows + 0.8))
    panels = figure.subplots(rows, len(names), squeeze=False, sharey="row")
    end = max((run.time_s[-1] for run in runs.values() if len(run.time_s)), default=1.0)
    for column, planner in enumerate(names):
        run = runs[planner]
        time_s, required, lower, upper = _thin(run.time_s, run.required_a, run.lower_a, run.upper_a)
        available = np.abs(np.where(required >= 0, upper, lower))
        for j, actuator in enumerate(machine.actuator_names):
            panel = panels[j, column]
            panel.plot(time_s, available[:, j], color="tab:green", linewidth=0.7,
                       label="available in the direction asked (exact dq bounds)")
            panel.plot(time_s, margin * available[:, j], ":", color="tab:green", linewidth=0.8,
                       label=f"{margin:.0%} of available (the planners' margin)")
            panel.plot(time_s, np.abs(required[:, j]), color=_color(planner, column), linewidth=0.6,
                       label="|required| (inverse model of the setpoints)")
            use = np.max(np.abs(required[:, j]) / np.maximum(available[:, j], 1e-9), initial=0.0)
            panel.set_title(f"{planner}, motor {actuator}: peak {use:.0%} of available", fontsize=9)
            panel.set_xlim(0.0, end)
            panel.set_ylim(bottom=0.0)
            panel.grid(alpha=0.3)
            if column == 0:
                panel.set_ylabel("current (A)")
        panels[-1, column].set_xlabel("time from job start (s)")
    handles, labels = panels[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    figure.suptitle(f"{machine.name}: {title}: required against available current per motor")
    figure.tight_layout(rect=(0.0, 0.03, 1.0, 1.0))
    figure.savefig(path, dpi=100)
    return path


def write_comparison(out_dir: str, machine: MachineConfig, plant: Plant, plans: list[SampledPlan],
                     title: str) -> list[str]:
    """The three plots of a job's plans into out_dir; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    runs = {plan.planner: derive(plant, plan) for plan in plans}
    return [plot_speeds(os.path.join(out_dir, "speed.png"), machine, runs, title),
            plot_force_velocity(os.path.join(out_dir, "force_velocity.png"), machine, plant, runs, title),
            plot_currents(os.path.join(out_dir, "currents.png"), machine, runs, title)]
