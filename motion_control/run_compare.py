"""The refit run's comparison of its passes, from what each pass recorded (docs/refitting.md).

Per pass: the model version and current margin the planner used (the pass summary's, from its
recorded PlannerStatus),
how well that model predicted the pass's measured motor currents (model_fitting's samples and
metric: MAE and RMS over every moving motor sample of the pass, all of it out of sample for a
model fitted before the pass), the nominal model's error on the same samples beside it, the
job time, the peak measured current (cur_q) and the samples at the driver's current limit
(cur_cmd, the position loop's target, clipped there by the driver), and the tracking error
(the pass summary's). Works on a bag's deserialised messages (rosbags): no rclpy.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from machine_models.config import MachineConfig
from machine_models.inverse_model import Plant, plant_from_machine
from model_fitting.job_fit import CurrentError, FitSettings, current_error, predict, usable
from model_fitting.refit import messages_from_bag, samples_of
from recording.reader import BagReader

MODEL_TOPIC = "/model/params"


@dataclass
class PassFigures:
    name: str
    job_id: str
    model_version: int
    current_margin: float
    model_origin: str
    job_time_s: float
    error_in_use: CurrentError         # the model the pass was planned with, on its currents
    error_nominal: CurrentError        # the nominal model, same samples
    peak_current_a: dict               # motor -> max |cur_q|
    samples_at_limit: dict             # motor -> samples at the current limit (the run summary's, run_motors.current_peaks)
    tracking_rms_m: dict
    tracking_max_m: dict

    def as_dict(self) -> dict:
        return asdict(self)


def model_of_version(reader, version: int):
    """The recorded ModelParams of this version, or None."""
    if MODEL_TOPIC not in reader.topics():
        return None
    found = [m.message for m in reader.messages([MODEL_TOPIC]) if int(m.message.version) == version]
    return found[-1] if found else None


def peak_currents(states: dict[str, list]) -> dict:
    """Peak measured |cur_q| per motor of MotorState batches (nan for a motor without samples)."""
    peaks = {}
    for motor, batches in states.items():
        measured = np.concatenate([np.asarray(m.cur_q, float) for _, m in batches]) if batches else np.zeros(0)
        peaks[motor] = float(np.max(np.abs(measured))) if measured.size else math.nan
    return peaks


def samples_at_limit(summary: dict) -> dict:
    """Samples at the current limit per motor, as the run summary counted them (one
    definition: run_motors.current_peaks, cur_cmd within 1% of the exact dq bound)."""
    return {motor: int(peak.get("samples_at_limit", 0)) for motor, peak in summary.get("motor_current_peak", {}).items()}


def pass_figures(name: str, bag: str, machine: MachineConfig, summary: dict) -> PassFigures:
    """The figures of one pass from its bag and its summary (run_report.write_report's)."""
    job_id = summary["job_id"]
    with BagReader(bag) as reader:
        version = int(summary.get("model_version", 0))
        margin = float(summary.get("current_margin", math.nan))
        model = model_of_version(reader, version)
        messages = messages_from_bag(reader)
    nominal = plant_from_machine(machine)
    in_use: Plant | None = nominal if version == 1 else None
    origin = "nominal" if version == 1 else "not recorded"
    if model is not None:
        from motion_control.ros.model_messages import plant_from_message   # the message package only
        in_use, origin = plant_from_message(model), model.origin
    samples = samples_of(machine, messages, "encoder")
    moving = usable(samples, FitSettings.min_speed_rad_s)
    nominal_error = current_error(predict(nominal, samples), samples.current, moving)
    use_error = (current_error(predict(in_use, samples), samples.current, moving) if in_use is not None
                 else CurrentError(math.nan, math.nan, 0))
    return PassFigures(name, job_id, version, margin, origin, float(summary["job_time_s"]), use_error, nominal_error,
                       peak_currents(messages.states), samples_at_limit(summary),
                       summary.get("tracking_error_rms_m", {}), summary.get("tracking_error_max_m", {}))


def _per_motor(values: dict, form: str) -> str:
    return "  ".join(f"{motor}: {form.format(value)}" for motor, value in values.items())


def format_comparison(passes: list[PassFigures], refit_message: str) -> list[str]:
    """The comparison table, one line per figure, a column per pass."""
    width = 26
    head = "".join(f"{p.name:<{width}}" for p in passes)
    rows = [
        ("model version", lambda p: f"{p.model_version} ({'nominal' if p.model_version == 1 else 'fitted'})"),
        ("current margin", lambda p: f"{p.current_margin:.3f}"),
        ("current error in use", lambda p: f"{p.error_in_use.mae_a:.4f} MAE {p.error_in_use.rms_a:.4f} RMS A"),
        ("  nominal model's", lambda p: f"{p.error_nominal.mae_a:.4f} MAE {p.error_nominal.rms_a:.4f} RMS A"),
        ("job time", lambda p: f"{p.job_time_s:.3f} s"),
        ("peak measured current", lambda p: f"{max(p.peak_current_a.values(), default=math.nan):.2f} A"),
        ("samples at the limit", lambda p: f"{sum(p.samples_at_limit.values())}"),
        ("tracking error rms", lambda p: f"{max(p.tracking_rms_m.values(), default=math.nan) * 1e3:.3f} mm (worst axis)"),
        ("tracking error max", lambda p: f"{max(p.tracking_max_m.values(), default=math.nan) * 1e3:.3f} mm"),
    ]
    lines = ["refit           " + refit_message, f"{'':<24}{head}"]
    lines += [f"{label:<24}" + "".join(f"{cell(p):<{width}}" for p in passes) for label, cell in rows]
    for p in passes:
        lines.append(f"{p.name} per motor  peak {_per_motor(p.peak_current_a, '{:.2f} A')}; "
                     f"at the limit {_per_motor(p.samples_at_limit, '{}')}")
    return lines
