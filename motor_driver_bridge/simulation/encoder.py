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

from motor_driver_bridge.simulation.phasor import small_angle_cos_sin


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


def harmonic_basis(encoder: EncoderModel, theta):
    """cos and sin of every harmonic at theta, (n_motors, n_harmonics) each: the start point
    from which calibration_error_near turns the harmonics without calling sin again."""
    angle = encoder.orders * theta[:, None] + encoder.phases
    return jnp.cos(angle), jnp.sin(angle)


def calibration_error_near(encoder: EncoderModel, basis, theta_at_basis, theta):
    """e(theta) by angle addition from harmonic_basis(theta_at_basis); exact to 3.1e-7 * A while
    every h_k |theta - theta_at_basis| <= 1 rad (a 1 ms tick below 1000 / h_k rad/s)."""
    cos0, sin0 = basis
    moved = theta - theta_at_basis
    error = jnp.zeros_like(theta)
    for k in range(encoder.orders.shape[0]):  # a few harmonics: unrolled, no reduction op
        turn_cos, turn_sin = small_angle_cos_sin(encoder.orders[k] * moved)
        error = error + encoder.amplitudes[:, k] * (sin0[:, k] * turn_cos + cos0[:, k] * turn_sin)
    return error


def unwrapped_count(encoder: EncoderModel, theta, error):
    """The reading in counts, unwrapped (a float holding an integer), given e(theta)."""
    return jnp.round((theta + error) * (1.0 / encoder.count_rad))


def raw_reading(encoder: EncoderModel, count):
    """encoder_raw: the unwrapped count modulo one revolution, as the sensor reports it."""
    return jnp.mod(count, encoder.counts)
