"""Motor model fits from flywheel-step telemetry (seed 5.5.1), in the seed's two steps.

1. kt, kd (and the rotor's Coulomb friction, which eq. 5.3 leaves out but machine_models keeps)
   from speed, acceleration and q current: A = (kt I - Fc(w)) / J with J = rotor + flywheel,
   machine_models.motor.rotor_acceleration itself. Each sample is weighted by the inverse of how
   many samples share its speed, so the long stretches at terminal velocity do not outvote the
   run-ups (the seed's velocity-distribution weights).
2. ke from q voltage, q current and speed with R and L known: V_q = R I + L dI/dt + ke w, as the
   residual of machine_models.motor.current_rate. Fitted separately from kt on purpose: ke also
   absorbs the commutation's phase lag at speed (the seed's "hack"), which kt must not.

Residuals are reported in amperes: the current that would explain the misfit.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np
from scipy.optimize import least_squares

from machine_models.motor import current_rate, rotor_acceleration
from machine_models.params import MotorParams

SPEED_BINS = 40
WINDOW_SAMPLES = 5       # position_acceleration's half span (5 ms at 1 kHz)
KD_SCALE = 1e-5          # N m s/rad: parameter scale when the nominal kd is 0
COULOMB_SCALE = 1e-3     # N m: the same for Coulomb friction
KE_LOSS_SCALE_A = 0.1    # about the current loop's own voltage noise over R, in A


@dataclass(frozen=True)
class KtKdFit:
    kt_nm_per_a: float
    kd_nm_s_per_rad: float
    coulomb_friction_nm: float
    rms_current_residual_a: float
    samples: int


@dataclass(frozen=True)
class KeFit:
    ke_v_s_per_rad: float
    rms_current_residual_a: float
    samples: int


def speed_weights(speed: np.ndarray, bins: int = SPEED_BINS) -> np.ndarray:
    """1 / (samples in the sample's speed bin), scaled to a mean of 1."""
    speed = np.asarray(speed, dtype=float)
    edges = np.histogram_bin_edges(speed, bins=bins)
    which = np.clip(np.digitize(speed, edges[1:-1]), 0, bins - 1)
    counts = np.bincount(which, minlength=bins)
    weights = 1.0 / counts[which]
    return weights / weights.mean()


def with_mechanics(motor: MotorParams, kt, kd, coulomb, inertia) -> MotorParams:
    return motor._replace(kt_nm_per_a=kt, kd_nm_s_per_rad=kd, coulomb_friction_nm=coulomb,
                          rotor_inertia_kg_m2=inertia)


def predicted_acceleration(motor: MotorParams, current, speed) -> np.ndarray:
    """In float64: least squares steps parameters by 1e-8 relative, below float32's resolution."""
    with jax.enable_x64(True):
        return np.asarray(rotor_acceleration(motor, np.asarray(current), np.asarray(speed)))


def _finite(*columns) -> np.ndarray:
    mask = np.ones(len(columns[0]), dtype=bool)
    for column in columns:
        mask &= np.isfinite(column)
    return mask


def position_acceleration(position, timestamp_us, window: int = WINDOW_SAMPLES):
    """(acceleration, kernel): (x[k+n] - 2 x[k] + x[k-n]) / (n Ts)^2, NaN where the span holds a
    gap or runs off the record, and the triangle kernel (2n - 1 taps) that this second
    difference applies to the acceleration. Filter the model's acceleration with the same kernel
    and the two compare without the observer's lag (positions do not lag) and without the
    smoothing error at current steps (both sides are smoothed alike)."""
    position = np.asarray(position, dtype=float)
    times = np.asarray(timestamp_us, dtype=np.float64)
    n = int(window)
    accel = np.full(len(position), np.nan)
    if len(position) > 2 * n:
        period = float(np.median(np.diff(times)))
        span = times[2 * n:] - times[:-2 * n]
        whole = np.abs(span - 2 * n * period) < 0.5 * period
        second = (position[2 * n:] - 2.0 * position[n:-n] + position[:-2 * n]) / (n * period * 1e-6) ** 2
        accel[n:-n] = np.where(whole, second, np.nan)
    return accel, np.convolve(np.ones(n), np.ones(n)) / (n * n)


def fit_kt_kd(nominal: MotorParams, inertia_kg_m2: float, current, speed, acceleration,
              fit_coulomb: bool = True, weights=None, kernel=None) -> KtKdFit:
    """kt, kd and (unless fit_coulomb is False: held at nominal) Coulomb friction.

    nominal: the motor's parameters (one motor, scalars), the starting point; inertia: rotor +
    flywheel, kg m^2; current (A), speed (rad/s): cur_q, obsv_velocity per sample; acceleration
    (rad/s^2): obsv_accel (the seed's), or position_acceleration's with its kernel, which then
    filters the model's acceleration too. weights default to speed_weights(speed)."""
    current, speed, acceleration = (np.asarray(c, dtype=float) for c in (current, speed, acceleration))
    keep = _finite(current, speed, acceleration)
    current, speed = np.nan_to_num(current), np.nan_to_num(speed)
    weights = speed_weights(speed[keep]) if weights is None else np.asarray(weights, dtype=float)[keep]
    root_weights = np.sqrt(weights)
    coulomb0 = nominal.coulomb_friction_nm

    def parameters(x):
        return (x[0], x[1], x[2] if fit_coulomb else coulomb0)

    def misfit(values):
        model = predicted_acceleration(with_mechanics(nominal, *values, inertia_kg_m2), current, speed)
        if kernel is not None:
            model = np.convolve(model, kernel, mode="same")
        return (model - acceleration)[keep]

    x0 = [nominal.kt_nm_per_a, nominal.kd_nm_s_per_rad] + ([coulomb0] if fit_coulomb else [])
    scale = [nominal.kt_nm_per_a, nominal.kd_nm_s_per_rad or KD_SCALE] + (
        [coulomb0 or COULOMB_SCALE] if fit_coulomb else [])
    result = least_squares(lambda x: root_weights * misfit(parameters(x)), x0, x_scale=scale,
                           bounds=(0.0, np.inf))
    kt, kd, coulomb = (float(v) for v in parameters(result.x))
    return KtKdFit(kt, kd, coulomb, rms(misfit((kt, kd, coulomb)) * inertia_kg_m2 / kt), int(keep.sum()))


def rms(values) -> float:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values * values))) if len(values) else float("nan")


def current_derivative(time_s, current) -> np.ndarray:
    """dI/dt, A/s, by central differences on the telemetry's own time stamps."""
    return np.gradient(np.asarray(current, dtype=float), np.asarray(time_s, dtype=float))


def driven(voltage_d, voltage_q) -> np.ndarray:
    """Samples with the bridges on: a driver with its phases off reports exactly 0 V."""
    return (np.asarray(voltage_d) != 0.0) | (np.asarray(voltage_q) != 0.0)


def ke_current_residual(motor: MotorParams, voltage_q, current, current_rate_measured, speed) -> np.ndarray:
    """(V_q - R I - L dI/dt - ke w) / R in A: the current the q-axis equation leaves unexplained."""
    with jax.enable_x64(True):
        model_rate = np.asarray(current_rate(motor, voltage_q, current, speed))
    return (model_rate - current_rate_measured) * motor.inductance_h / motor.resistance_ohm


def fit_ke(nominal: MotorParams, resistance_ohm: float, inductance_h: float, time_s, voltage_d, voltage_q,
           current, speed, max_speed_rad_s: float | None = None) -> KeFit:
    """ke with R and L known (measured), from the driven samples, speed-weighted like kt, kd.

    max_speed_rad_s keeps only slower samples: there the commutation lag is small and ke is
    the winding's own; over all speeds it is the seed's effective ke, lag included. A soft-L1
    loss keeps the samples at current steps (whose dI/dt 1 kHz telemetry cannot resolve) from
    pulling the fit."""
    time_s, voltage_d, voltage_q, current, speed = (np.asarray(c, dtype=float)
                                                    for c in (time_s, voltage_d, voltage_q, current, speed))
    rate = current_derivative(time_s, current)
    keep = driven(voltage_d, voltage_q) & _finite(voltage_q, current, speed, rate)
    if max_speed_rad_s is not None:
        keep &= np.abs(speed) <= max_speed_rad_s
    motor = nominal._replace(resistance_ohm=resistance_ohm, inductance_h=inductance_h)
    root_weights = np.sqrt(speed_weights(speed[keep]))

    def residual(x):
        trial = motor._replace(ke_v_s_per_rad=x[0])
        return root_weights * ke_current_residual(trial, voltage_q[keep], current[keep], rate[keep], speed[keep])

    result = least_squares(residual, [nominal.ke_v_s_per_rad], loss="soft_l1", f_scale=KE_LOSS_SCALE_A)
    ke = float(result.x[0])
    misfit = ke_current_residual(motor._replace(ke_v_s_per_rad=ke), voltage_q[keep], current[keep],
                                 rate[keep], speed[keep])
    return KeFit(ke, rms(misfit), int(keep.sum()))
