"""R and L from the telemetry of a voltage ramp and steps (the driver's MEASURE_RL, protocol
section 8.4): the host's own check of what the driver reports.

A winding at rest is V = R I + L dI/dt. With the voltage held over each sample period (the PWM
does that), the exact discrete form is

    I[k] = a I[k-1] + (1 - a) V / R,    a = exp(-R Ts / L)

which holds whatever Ts is against L/R (the driver's 25 us steps and 1 kHz telemetry alike).
Which sample's voltage held over the period ending at sample k depends on when the driver
takes its bundle; both readings are fitted and the better one kept (a wrong pairing fits
badly, not slightly worse). R and L are fitted with scipy least squares on the one-step
current prediction, whose residual (A) is the fit error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from model_fitting.motor_fit import rms


@dataclass(frozen=True)
class RLFit:
    resistance_ohm: float
    inductance_h: float
    rms_current_residual_a: float
    samples: int
    channel: str                 # which telemetry pair carried the measurement: d or q
    voltage_lag_samples: int     # 0: V[k] drove the period ending at k; 1: V[k-1] did


def driven_span(voltage_d, voltage_q) -> slice:
    """From the first to the last sample with a voltage applied (the measurement itself)."""
    active = np.nonzero((np.asarray(voltage_d) != 0.0) | (np.asarray(voltage_q) != 0.0))[0]
    if len(active) == 0:
        return slice(0, 0)
    return slice(int(active[0]), int(active[-1]) + 1)


def one_step_prediction(resistance, inductance, period_s, previous_current, voltage):
    decay = np.exp(-resistance * period_s / inductance)
    return decay * previous_current + (1.0 - decay) * voltage / resistance


def _fit_pairing(period_s, current, voltage, start, lag):
    """(result, residual function) for one pairing: the step to I[k] driven by V[k - lag]."""
    previous, following = current[:-1], current[1:]
    drive = voltage[1:] if lag == 0 else voltage[:-1]

    def residual(x):
        return one_step_prediction(x[0], x[1], period_s, previous, drive) - following

    return least_squares(residual, start, x_scale=start, bounds=([1e-6, 1e-9], [np.inf, np.inf])), residual


def fit_rl(time_s, voltage_d, current_d, voltage_q, current_q, nominal_r_ohm: float, nominal_l_h: float) -> RLFit:
    """R and L from the driven span of a measurement record (driver time in s)."""
    span = driven_span(voltage_d, voltage_q)
    current_d, current_q = np.asarray(current_d, dtype=float)[span], np.asarray(current_q, dtype=float)[span]
    channel = "d" if rms(current_d) >= rms(current_q) else "q"
    current = current_d if channel == "d" else current_q
    voltage = np.asarray(voltage_d if channel == "d" else voltage_q, dtype=float)[span]
    if len(current) < 10:
        raise ValueError(f"a measurement record needs at least 10 driven samples, got {len(current)}")
    period = float(np.median(np.diff(np.asarray(time_s, dtype=float)[span])))
    best = None
    for lag in (0, 1):
        result, residual = _fit_pairing(period, current, voltage, [nominal_r_ohm, nominal_l_h], lag)
        error = rms(residual(result.x))
        if best is None or error < best[0]:
            best = (error, result.x, lag)
    error, (resistance, inductance), lag = best
    return RLFit(float(resistance), float(inductance), error, len(current) - 1, channel, lag)
