"""The driver's Kalman observer of rotor position, velocity and acceleration (seed 5.4).

Constant-acceleration model (white jerk of spectral density s_j), one measurement per tick:
the unwrapped encoder angle with variance r. The model and its noises are fixed, so the
filter's gain converges to the steady state of the discrete Riccati equation; the firmware runs
that steady-state filter (three multiply-adds per state per tick), computed here once.

The filter is specified by its natural frequency w_n = (s_j / (r T))^(1/6): the gain depends
only on w_n T (only the ratio s_j / r matters). For w_n T << 1 the filter approaches the
continuous third-order one with poles on a circle of radius w_n; its estimate's response peaks
near w_n. Being type 3, it follows constant-acceleration motion with no steady-state error.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from scipy.linalg import solve_discrete_are


class ObserverState(NamedTuple):
    position: jnp.ndarray   # rad, unwrapped
    velocity: jnp.ndarray   # rad/s
    accel: jnp.ndarray      # rad/s^2


def transition(period_s: float) -> np.ndarray:
    """State transition of the constant-acceleration model over one tick."""
    t = period_s
    return np.array([[1.0, t, t * t / 2], [0.0, 1.0, t], [0.0, 0.0, 1.0]])


def jerk_noise_covariance(period_s: float, jerk_psd: float) -> np.ndarray:
    """Process noise covariance over one tick for white jerk of spectral density jerk_psd."""
    t = period_s
    return jerk_psd * np.array([[t ** 5 / 20, t ** 4 / 8, t ** 3 / 6],
                                [t ** 4 / 8, t ** 3 / 3, t ** 2 / 2],
                                [t ** 3 / 6, t ** 2 / 2, t]])


@functools.lru_cache(maxsize=64)
def steady_state_gain(period_s: float, natural_hz: float) -> np.ndarray:
    """Kalman gain (3,) of the steady-state filter of natural frequency natural_hz."""
    variance = 1.0  # only the ratio s_j / r matters
    jerk_psd = variance * period_s * (2.0 * math.pi * natural_hz) ** 6
    f = transition(period_s)
    h = np.array([[1.0, 0.0, 0.0]])
    prior = solve_discrete_are(f.T, h.T, jerk_noise_covariance(period_s, jerk_psd), np.array([[variance]]))
    gain = (prior @ h.T / (h @ prior @ h.T + variance))[:, 0]
    gain.flags.writeable = False   # shared by the cache
    return gain


def observe(state: ObserverState, measured_position, gain, period_s) -> ObserverState:
    """One predict-correct step; gain (n, 3) per driver, measured_position (n,) in rad."""
    position = state.position + period_s * (state.velocity + 0.5 * period_s * state.accel)
    velocity = state.velocity + period_s * state.accel
    innovation = measured_position - position
    return ObserverState(position + gain[:, 0] * innovation, velocity + gain[:, 1] * innovation,
                         state.accel + gain[:, 2] * innovation)
