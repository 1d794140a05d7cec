"""Azimuth (seed eq. 5), zenith angle and toolface from a probe's case-frame vectors."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * np.pi


def azimuth(b3: ArrayLike, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Seed eq. 5: magnetic azimuth (rad, 0..2pi) from the field in R3 and theta, phi."""
    b3 = np.asarray(b3, dtype=float)
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    tx, ty, tz = b3[..., 0], b3[..., 1], b3[..., 2]
    sp, cp = np.sin(phi), np.cos(phi)
    num = -(tx * sp + ty * cp)
    den = (tx * cp - ty * sp) * np.cos(theta) + tz * np.sin(theta)
    return np.mod(np.arctan2(num, den), TWO_PI)


def zenith_toolface(a3: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Zenith angle (0..pi) and toolface (0..2pi) from gravity in R3, radians."""
    a3 = np.asarray(a3, dtype=float)
    gx, gy, gz = a3[..., 0], a3[..., 1], a3[..., 2]
    theta = np.arctan2(np.hypot(gx, gy), gz)
    phi = np.mod(np.arctan2(gy, -gx), TWO_PI)
    return theta, phi


def attitude(b3: ArrayLike, a3: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(alpha, theta, phi) of the probe from corrected field and gravity in R3, radians."""
    theta, phi = zenith_toolface(a3)
    return azimuth(b3, theta, phi), theta, phi


def dip_angle(b3: ArrayLike, a3: ArrayLike) -> FloatArray:
    """Magnetic dip (rad, positive down) from field and gravity in R3."""
    b3 = np.asarray(b3, dtype=float)
    a3 = np.asarray(a3, dtype=float)
    dot = np.sum(b3 * a3, axis=-1)
    norm = np.linalg.norm(b3, axis=-1) * np.linalg.norm(a3, axis=-1)
    return np.arcsin(np.clip(dot / norm, -1.0, 1.0))


def wrap_pi(a: ArrayLike) -> FloatArray:
    """Angle difference wrapped to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, TWO_PI)
