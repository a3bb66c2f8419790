"""Plane rotations on (d, q) pairs, and a cheap cos/sin for small angles.

The current loop runs 10 000 times a simulated second per motor, and on the CPU a float64 sin
or tanh of a 4-vector costs about as much as twenty multiply-adds. The angles the inner loop
rotates by are small (a commutation error, the change of the rotor's electrical angle over a
few sub-ticks), so a Taylor polynomial replaces the library call there.
"""
from __future__ import annotations

import math

SMALL_ANGLE_RAD = 1.0  # |angle| up to this: cos and sin within 3.1e-7 (x^10/10! + x^11/11!)


def small_angle_cos_sin(angle):
    """(cos, sin) of an angle with |angle| <= SMALL_ANGLE_RAD, by Taylor series to x^9."""
    x2 = angle * angle
    cos = 1.0 + x2 * (-1.0 / 2 + x2 * (1.0 / 24 + x2 * (-1.0 / 720 + x2 / 40320)))
    sin = angle * (1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 / 362880))))
    return cos, sin


def small_angle_sinc(angle):
    """(sin x / x, (1 - cos x) / x) for |angle| <= 1.5, by Taylor series (within 3e-8); no
    division, so exact at 0: the mean of e^{-jx t} over a tick is sin x / x - j (1 - cos x) / x."""
    x2 = angle * angle
    sinc = 1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880 - x2 / 39916800))))
    cosc = angle * (0.5 + x2 * (-1.0 / 24 + x2 * (1.0 / 720 + x2 * (-1.0 / 40320 + x2 * (1.0 / 3628800
                                                                                       - x2 / 479001600)))))
    return sinc, cosc


def small_angle_error_bound(angle_rad: float) -> float:
    """Largest error of small_angle_cos_sin for |angle| <= angle_rad (first omitted terms)."""
    x = abs(angle_rad)
    return x ** 10 / math.factorial(10) + x ** 11 / math.factorial(11)


def rotate(d, q, cos, sin):
    """(d, q) turned by the angle whose cos and sin are given: (d + jq) * e^{j angle}."""
    return d * cos - q * sin, d * sin + q * cos


def rotate_back(d, q, cos, sin):
    """(d, q) turned by minus the angle: (d + jq) * e^{-j angle}."""
    return d * cos + q * sin, q * cos - d * sin
