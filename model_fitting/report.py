"""The report of a characterisation: results.json, fit.png (the fit drawn over the measurements)
and a short text summary. Figures use matplotlib's object API (no pyplot state, no display)."""
from __future__ import annotations

import json
import os

import numpy as np
from matplotlib.figure import Figure

from model_fitting.fit_recording import Outcome
from model_fitting.rl_fit import one_step_prediction

LINE = 0.7


def write_report(outcome: Outcome, out_dir: str) -> dict[str, str]:
    """results.json and fit.png in out_dir; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {"results": os.path.join(out_dir, "results.json"), "figure": os.path.join(out_dir, "fit.png")}
    with open(paths["results"], "w", encoding="utf-8") as stream:
        json.dump(outcome.results, stream, indent=2, sort_keys=True)
        stream.write("\n")
    PLOTS[outcome.results["kind"]](outcome).savefig(paths["figure"], dpi=110)
    return paths


def _panels(rows: int, title: str):
    figure = Figure(figsize=(11, 2.8 * rows), layout="constrained")
    panels = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    figure.suptitle(title)
    for panel in panels:
        panel.grid(alpha=0.3)
    panels[-1].set_xlabel("time (s)")
    return figure, panels


def plot_motor(outcome: Outcome) -> Figure:
    s, r = outcome.series, outcome.results
    fitted = r["fitted"]
    figure, (speed, accel, residual, volts) = _panels(4, f"motor {r['motor']}: flywheel current steps; "
                                                  f"kt {fitted['kt_nm_per_a']:.4f} N m/A (nominal "
                                                  f"{r['nominal']['kt_nm_per_a']:.4f})")
    speed.plot(s["time_s"], s["speed"], linewidth=LINE, label="speed (rad/s)")
    twin = speed.twinx()
    twin.plot(s["time_s"], s["current"], linewidth=LINE, color="C3", label="cur_q (A)")
    twin.set_ylabel("cur_q (A)")
    speed.set_ylabel("speed (rad/s)")
    accel.plot(s["time_s"], s["acceleration"], linewidth=LINE, color="0.4", label="measured (2nd difference of obsv_position)")
    accel.plot(s["time_s"], s["acceleration_fitted"], linewidth=LINE, color="C0", label="fitted model")
    accel.plot(s["time_s"], s["acceleration_nominal"], linewidth=LINE, color="C1", linestyle="--",
               label="nominal model")
    accel.set_ylabel("acceleration (rad/s^2)")
    accel.legend(loc="upper right", fontsize=8)
    inertia_per_kt = r["used"]["total_inertia_kg_m2"] / fitted["kt_nm_per_a"]
    residual.plot(s["time_s"], (s["acceleration_fitted"] - s["acceleration"]) * inertia_per_kt, linewidth=LINE,
                  label=f"fitted, RMS {r['errors']['kt_kd_rms_current_residual_a']:.3f} A")
    residual.set_ylabel("residual as current (A)")
    residual.legend(loc="upper right", fontsize=8)
    volts.plot(s["time_s"], s["voltage"], linewidth=LINE, color="0.5", label="measured vcc_q")
    volts.plot(s["time_s"], s["voltage_model"], linewidth=LINE, color="C0", linestyle="--",
               label=f"R I + L dI/dt + ke w, ke {fitted['ke_v_s_per_rad']:.4f} V s/rad")
    volts.set_ylabel("q voltage (V)")
    volts.legend(loc="upper right", fontsize=8)
    return figure


def plot_chirp(outcome: Outcome) -> Figure:
    s, r = outcome.series, outcome.results
    motors = s["motors"]
    figure, panels = _panels(len(motors) + 1, f"chirp on {r['axis']}: Coulomb "
                             f"{r['fitted']['coulomb_friction_n']:.3g} N, viscous "
                             f"{r['fitted']['viscous_friction_n_s_per_m']:.3g} N s/m; RMS "
                             f"{r['errors']['rms_current_residual_a']:.3f} A "
                             f"(start {r['errors']['rms_current_residual_start_a']:.3f} A)")
    panels[0].plot(s["time_s"], s["axis_velocity"], linewidth=LINE)
    panels[0].set_ylabel(f"{r['axis']} velocity (m/s)")
    for panel, motor in zip(panels[1:], motors):
        k = s["names"].index(motor)
        panel.plot(s["time_s"], s["current"][:, k], linewidth=LINE, color="0.5", label="measured cur_q")
        panel.plot(s["time_s"], s["current_fitted"][:, k], linewidth=LINE, color="C0", label="fitted friction")
        panel.plot(s["time_s"], s["current_start"][:, k], linewidth=LINE, color="C1", linestyle="--",
                   label="nominal friction (before the fit)")
        panel.set_ylabel(f"motor {motor} current (A)")
        panel.legend(loc="upper right", fontsize=8)
    return figure


def plot_rl(outcome: Outcome) -> Figure:
    s, r = outcome.series, outcome.results
    time, voltage, current = s["time_s"], np.asarray(s["voltage"], dtype=float), np.asarray(s["current"], dtype=float)
    period = float(np.median(np.diff(time)))
    drive = voltage[1:] if s["lag"] == 0 else voltage[:-1]
    predicted = one_step_prediction(s["resistance_ohm"], s["inductance_h"], period, current[:-1], drive)
    figure, (volts, amps) = _panels(2, f"motor {r['motor']}: R {r['fitted']['resistance_ohm']:.4f} ohm, "
                                       f"L {r['fitted']['inductance_h'] * 1e3:.4f} mH "
                                       f"(RMS {r['errors']['rms_current_residual_a']:.4f} A)")
    volts.plot(time, voltage, linewidth=LINE)
    volts.set_ylabel("applied voltage (V)")
    amps.plot(time, current, linewidth=LINE, color="0.5", label="measured")
    amps.plot(time[1:], predicted, linewidth=LINE, color="C0", linestyle="--", label="one-step model")
    amps.set_ylabel("current (A)")
    amps.legend(loc="upper right", fontsize=8)
    return figure


PLOTS = {"motor": plot_motor, "chirp": plot_chirp, "rl": plot_rl}


def summary_lines(results: dict) -> list[str]:
    """value: fitted (nominal, true) per fitted parameter, then the fit errors."""
    lines = [f"{results['kind']} fit, machine {results['machine']}"]
    for key, value in results["fitted"].items():
        reference = results["nominal"].get(key, results["nominal"].get(key.replace("_low_speed", "")))
        true = results.get("true", {}).get(key, results.get("true", {}).get(key.replace("_low_speed", "")))
        extra = f" nominal {reference:.6g}" if reference is not None else ""
        extra += f", true {true:.6g}" if true is not None else ""
        lines.append(f"  {key:<28} {value:.6g}  ({extra.strip()})")
    for key, value in results["errors"].items():
        lines.append(f"  {key:<28} {value:.4g} A" if key.endswith("_a") else f"  {key:<28} {value:.4g}")
    return lines
