"""The refit run's comparison of its passes (motion_control/run_compare.py): peak measured
current from MotorState batches, samples at the limit from the run summary, and the printed table."""
from types import SimpleNamespace

import numpy as np

from model_fitting.job_fit import CurrentError
from motion_control.run_compare import PassFigures, format_comparison, peak_currents, samples_at_limit


def batch(cur_q, cur_cmd):
    return (0, SimpleNamespace(cur_q=np.asarray(cur_q, float), cur_cmd=np.asarray(cur_cmd, float)))


def test_peak_current_from_the_states_and_samples_at_the_limit_from_the_summary():
    states = {"a": [batch([0.1, -2.3], [0.2, -2.5]), batch([1.0], [2.5])],
              "b": [batch([0.4, 0.5], [2.49, -1.0])], "z": []}
    peaks = peak_currents(states)
    assert peaks["a"] == 2.3 and peaks["b"] == 0.5 and np.isnan(peaks["z"])
    summary = {"motor_current_peak": {"a": {"samples_at_limit": 2, "ratio_max": 1.0}, "b": {"ratio_max": 0.4}}}
    assert samples_at_limit(summary) == {"a": 2, "b": 0}
    assert samples_at_limit({}) == {}


def figures(name, version, margin, error, at_limit):
    return PassFigures(name, f"job-{name}", version, margin, "nominal" if version == 1 else "fitted: test", 14.9,
                       CurrentError(error, error * 1.4, 1000), CurrentError(0.0157, 0.0208, 1000),
                       {"a": 2.2, "b": 2.1}, at_limit, {"x": 7e-6, "y": 8e-6}, {"x": 1.3e-4, "y": 1.2e-4})


def test_the_comparison_has_a_column_per_pass_and_every_figure():
    lines = format_comparison([figures("pass1", 1, 0.8, 0.0157, {"a": 0, "b": 0}),
                               figures("pass2", 2, 0.95, 0.0050, {"a": 3, "b": 1})],
                              "published model version 2")
    text = "\n".join(lines)
    assert lines[0] == "refit           published model version 2"
    row = next(line for line in lines if line.startswith("model version"))
    assert "1 (nominal)" in row and "2 (fitted)" in row
    assert "0.800" in text and "0.950" in text
    assert next(line for line in lines if line.startswith("samples at the limit")).split()[-2:] == ["0", "4"]
    assert "0.0157 MAE" in text and "0.0050 MAE" in text
    assert "0.008 mm (worst axis)" in text
    assert "pass2 per motor  peak a: 2.20 A  b: 2.10 A; at the limit a: 3  b: 1" in text
