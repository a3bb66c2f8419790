"""The absolute magnetic encoder on each rotor's rear shaft (AS5047P class, 14 bit).

The reading is the shaft angle plus a calibration error, quantised to q = 2 pi / 2^bits:

    count = round((theta + e(theta)) / q),  encoder_raw = count mod 2^bits,
    e(theta) = sum_k A_k sin(h_k theta + phi_k)

e is what is left after the firmware's calibration lookup table: a few harmonics of the
mechanical angle (eccentricity of the magnet gives h = 1, a tilted sensor h = 2). The count is
unwrapped: counting turns between readings gives exactly this while the shaft turns less than
half a revolution per reading, which holds below 3000 rad/s at the 1 kHz observer rate.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


class EncoderModel(NamedTuple):
    count_rad: jnp.ndarray      # q, rad per count (scalar)
    counts: jnp.ndarray         # counts per revolution (scalar, float)
    orders: jnp.ndarray         # (n_harmonics,) harmonic orders h_k of the mechanical angle
    amplitudes: jnp.ndarray     # (n_motors, n_harmonics) A_k in rad
    phases: jnp.ndarray         # (n_motors, n_harmonics) phi_k in rad


def encoder_model(bits: int, orders, amplitudes, phases) -> EncoderModel:
    counts = 2 ** bits
    return EncoderModel(count_rad=jnp.asarray(2.0 * math.pi / counts), counts=jnp.asarray(float(counts)),
                        orders=jnp.asarray(orders, dtype=float), amplitudes=jnp.asarray(amplitudes),
                        phases=jnp.asarray(phases))


def largest_error_rad(encoder: EncoderModel) -> float:
    """Bound of |e(theta)| + q/2: how far a reading can be from the true angle."""
    return float(np.max(np.sum(np.abs(np.asarray(encoder.amplitudes)), axis=-1))) + float(encoder.count_rad) / 2


def calibration_error(encoder: EncoderModel, theta):
    """e(theta) in rad for shaft angles theta (n_motors,)."""
    angle = encoder.orders * theta[:, None] + encoder.phases
    return jnp.sum(encoder.amplitudes * jnp.sin(angle), axis=-1)


def error_taylor(encoder: EncoderModel, theta):
    """e and its first three derivatives at theta, (n_motors,) each: the start from which
    calibration_error_near evaluates e within a position tick without a sin per reading."""
    angle = encoder.orders * theta[:, None] + encoder.phases
    sin, cos = jnp.sin(angle), jnp.cos(angle)
    a, h = encoder.amplitudes, encoder.orders
    return (jnp.sum(a * sin, axis=-1), jnp.sum(a * h * cos, axis=-1), -jnp.sum(a * h * h * sin, axis=-1),
            -jnp.sum(a * h ** 3 * cos, axis=-1))


def calibration_error_near(encoder: EncoderModel, taylor, theta_at_taylor, theta):
    """e(theta) by its third-order Taylor series about theta_at_taylor (error_taylor there):
    within sum_k A_k (h_k d)^4 / 24 of e, d = theta - theta_at_taylor; over a 1 ms tick at
    300 rad/s (d = 0.3 rad) that is under 1 % of a count for the default 0.1 deg + 0.03 deg."""
    e0, e1, e2, e3 = taylor
    moved = theta - theta_at_taylor
    return e0 + moved * (e1 + moved * (0.5 * e2 + moved * e3 / 6.0))


def unwrapped_count(encoder: EncoderModel, theta, error):
    """The reading in counts, unwrapped (a float holding an integer), given e(theta)."""
    return jnp.round((theta + error) * (1.0 / encoder.count_rad))


def raw_reading(encoder: EncoderModel, count):
    """encoder_raw: the unwrapped count modulo one revolution, as the sensor reports it."""
    return jnp.mod(count, encoder.counts)
