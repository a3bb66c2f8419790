"""What an accepted refit leaves behind: the machine YAML with the fitted values (ros__parameters
form, like config/machines, so `--machine FILE` and every node take it), the results as JSON,
and the report's plots (predicted against measured current over time; torque-speed curves
before and after).
"""
from __future__ import annotations

import json
import os

import numpy as np
import yaml
from matplotlib.figure import Figure

from machine_models.config import machine_from_yaml
from machine_models.envelope import no_load_speed, torque_speed_curve
from model_fitting.job_fit import AXIS_TERMS, MOTOR_TERMS, JobFit, block_index, predict, usable
from model_fitting.job_samples import JobSamples


def fitted_machine_yaml(machine_yaml: str, fit: JobFit, origin: str) -> str:
    """The machine YAML text with the fitted motor and axis values in place of the nominal ones."""
    document = yaml.safe_load(machine_yaml)
    sections = [s["ros__parameters"]["machine"] for s in document.values()
                if isinstance(s, dict) and isinstance(s.get("ros__parameters"), dict)
                and isinstance(s["ros__parameters"].get("machine"), dict)]
    if not sections:
        raise ValueError("the machine YAML has no ros__parameters.machine section")
    machine = sections[0]
    for group, terms, params in (("motors", MOTOR_TERMS, fit.plant.motors), ("axes", AXIS_TERMS, fit.plant.axes)):
        for term in terms:
            machine[group][term] = [float(v) for v in np.asarray(getattr(params, term))]
    header = (f"# Refitted by motion-control fit from {origin}\n"
              f"# fitted: {', '.join(fit.fitted)}\n"
              f"# held-out current error: before {fit.before.rms_a:.4f} A RMS, after {fit.after.rms_a:.4f} A RMS\n")
    text = header + yaml.safe_dump(document, sort_keys=False)
    machine_from_yaml(text, source="fitted machine")      # refuses what the loader would refuse
    return text


def fit_results(fit: JobFit, origin: str) -> dict:
    """Plain values: params (fitted and held), uncertainty, current_error_a {before, after},
    plan_error_a per motor (the margin rules' input)."""
    def error(e):
        return {"mae": e.mae_a, "rms": e.rms_a, "samples": e.samples}
    return {"origin": origin, "motion_source": fit.source, "current_source": fit.current_source, "clock": fit.clock,
            "params": {**{name: value for name, (value, _) in fit.fitted.items()}, **fit.held},
            "uncertainty": {name: std for name, (_, std) in fit.fitted.items()},
            "fitted": list(fit.fitted), "held": sorted(fit.held), "degenerate": fit.degenerate,
            "not_excited": fit.not_excited, "weak": fit.weak,
            "current_error_a": {"before": error(fit.before), "after": error(fit.after)},
            "plan_error_a": {motor: error(e) for motor, e in fit.plan_error.items()},
            "training_rms_a": fit.training_rms_a, "samples_fitted": fit.samples_fitted,
            "condition": fit.condition}


def plot_currents(fit: JobFit, samples: JobSamples, actuator_names, block_s: float, holdout_every: int,
                  min_speed_rad_s: float) -> Figure:
    before, after = predict(fit.prior, samples), predict(fit.plant, samples)
    moving = usable(samples, min_speed_rad_s)
    held = (block_index(samples.time_s, block_s) % holdout_every) == holdout_every // 2
    figure = Figure(figsize=(11, 2.4 * len(actuator_names)))
    panels = figure.subplots(len(actuator_names), 1, sharex=True, squeeze=False)[:, 0]
    for k, (panel, name) in enumerate(zip(panels, actuator_names)):
        t = samples.time_s
        panel.plot(t, samples.current[:, k], color="black", linewidth=0.6, label=f"measured ({samples.current_source})")
        panel.plot(t, np.where(moving[:, k], before[:, k], np.nan), color="tab:orange", linewidth=0.8,
                   label="model before")
        panel.plot(t, np.where(moving[:, k], after[:, k], np.nan), color="tab:blue", linewidth=0.8, label="model after")
        panel.fill_between(t, 0, 1, where=held, transform=panel.get_xaxis_transform(), color="gray", alpha=0.15,
                           label="held out")
        panel.set_ylabel(f"{name}: current (A)")
        panel.grid(alpha=0.3)
    panels[0].legend(loc="upper right", fontsize=8, ncol=4)
    panels[-1].set_xlabel("job time (s)")
    figure.suptitle(f"predicted against measured current ({fit.source} motion); held-out RMS "
                    f"{fit.before.rms_a:.3f} A before, {fit.after.rms_a:.3f} A after")
    figure.tight_layout()
    return figure


def plot_torque_speed(fit: JobFit, samples: JobSamples, actuator_names) -> Figure:
    top = float(np.max(np.asarray(no_load_speed(fit.prior.motors))))
    speeds = np.linspace(-1.1, 1.1, 221) * top
    curves = (("before", fit.prior, "tab:orange"), ("after", fit.plant, "tab:blue"))
    figure = Figure(figsize=(11, 3.4 * ((len(actuator_names) + 1) // 2)))
    panels = figure.subplots((len(actuator_names) + 1) // 2, 2, squeeze=False).ravel()
    for k, name in enumerate(actuator_names):
        panel = panels[k]
        for label, plant, color in curves:
            lower, upper = (np.asarray(q)[:, k] for q in torque_speed_curve(plant.motors, speeds))
            panel.plot(speeds, upper, color=color, label=f"available, {label}")
            panel.plot(speeds, lower, color=color)
        kt = float(np.asarray(fit.plant.motors.kt_nm_per_a)[k])
        panel.plot(samples.speed[:, k], kt * samples.current[:, k], ",", color="black", alpha=0.4,
                   label="job: fitted kt x measured current")
        panel.set_title(f"actuator {name}")
        panel.set_xlabel("rotor speed (rad/s)")
        panel.set_ylabel("torque (N m)")
        panel.grid(alpha=0.3)
    for extra in panels[len(actuator_names):]:
        extra.set_visible(False)
    panels[0].legend(fontsize=7)
    figure.suptitle("torque-speed: what the drivers deliver, by the model before and after the refit")
    figure.tight_layout()
    return figure


def write_refit(out_dir: str, fit: JobFit, samples: JobSamples, machine_yaml: str, origin: str, actuator_names,
                block_s: float, holdout_every: int, min_speed_rad_s: float) -> dict[str, str]:
    """machine.yaml, refit.json, current.png, torque_speed.png in out_dir; their paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {name: os.path.join(out_dir, name) for name in ("machine.yaml", "refit.json", "current.png",
                                                            "torque_speed.png")}
    with open(paths["machine.yaml"], "w", encoding="utf-8") as handle:
        handle.write(fitted_machine_yaml(machine_yaml, fit, origin))
    with open(paths["refit.json"], "w", encoding="utf-8") as handle:
        json.dump(fit_results(fit, origin), handle, indent=2, sort_keys=True)
    plot_currents(fit, samples, actuator_names, block_s, holdout_every, min_speed_rad_s).savefig(
        paths["current.png"], dpi=100)
    plot_torque_speed(fit, samples, actuator_names).savefig(paths["torque_speed.png"], dpi=100)
    return paths
