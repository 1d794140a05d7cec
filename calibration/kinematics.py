"""Z-Y-Z attitude of the probe case (seed eqs. 1-4) as rotation matrices and quaternions.

Passive rotations: a vector with components ``v0`` in the earth frame R0 (Z0 down, X0 to
magnetic north) has components ``v3 = dcm(alpha, theta, phi) @ v0`` in the case frame R3.
Angles are radians here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def cz(a: ArrayLike) -> FloatArray:
    """Plane rotation about Z (passive), shape (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = s
    out[..., 1, 0] = -s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def cy(a: ArrayLike) -> FloatArray:
    """Plane rotation about Y (passive), shape (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 2] = -s
    out[..., 1, 1] = 1.0
    out[..., 2, 0] = s
    out[..., 2, 2] = c
    return out


def dcm(alpha: ArrayLike, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """R0 -> R3 matrix ``Cz(phi) Cy(theta) Cz(alpha)``, shape (..., 3, 3), closed form."""
    a, t, p = np.broadcast_arrays(
        np.asarray(alpha, float), np.asarray(theta, float), np.asarray(phi, float)
    )
    ca, sa = np.cos(a), np.sin(a)
    ct, st = np.cos(t), np.sin(t)
    cp, sp = np.cos(p), np.sin(p)
    out = np.empty(a.shape + (3, 3))
    out[..., 0, 0] = cp * ct * ca - sp * sa
    out[..., 0, 1] = cp * ct * sa + sp * ca
    out[..., 0, 2] = -cp * st
    out[..., 1, 0] = -sp * ct * ca - cp * sa
    out[..., 1, 1] = -sp * ct * sa + cp * ca
    out[..., 1, 2] = sp * st
    out[..., 2, 0] = st * ca
    out[..., 2, 1] = st * sa
    out[..., 2, 2] = ct
    return out


def quat_mul(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product ``p o q`` of quaternions stored (w, x, y, z), shape (..., 4)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conj(q: ArrayLike) -> FloatArray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion(alpha: ArrayLike, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Seed eq. 2: ``L = Z(alpha) o Y(theta) o Z(phi)``, (w, x, y, z), shape (..., 4)."""
    a, t, p = np.broadcast_arrays(
        np.asarray(alpha, float), np.asarray(theta, float), np.asarray(phi, float)
    )
    zero = np.zeros_like(a)
    za = np.stack([np.cos(a / 2), zero, zero, np.sin(a / 2)], axis=-1)
    yt = np.stack([np.cos(t / 2), zero, np.sin(t / 2), zero], axis=-1)
    zp = np.stack([np.cos(p / 2), zero, zero, np.sin(p / 2)], axis=-1)
    return quat_mul(quat_mul(za, yt), zp)


def quat_rotate(q: ArrayLike, v0: ArrayLike) -> FloatArray:
    """Seed eqs. 3-4: components in R3 of ``v0``, ``v3 = L^-1 o v0 o L``, shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    vq = np.concatenate([np.zeros(v0.shape[:-1] + (1,)), v0], axis=-1)
    return quat_mul(quat_mul(quat_conj(q), vq), q)[..., 1:]


def field_vector(total_nt: float, dip: float) -> FloatArray:
    """Earth field in R0: ``T [cos(dip), 0, sin(dip)]`` (dip positive down), nT."""
    return total_nt * np.array([np.cos(dip), 0.0, np.sin(dip)])


def gravity_vector(g: float) -> FloatArray:
    """Gravity in R0: ``[0, 0, g]`` (Z0 points down), m/s^2."""
    return np.array([0.0, 0.0, float(g)])
