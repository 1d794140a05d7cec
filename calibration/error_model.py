"""Error model of one sensor triad: ``raw = K v3 + o``, ``K = diag(s) N``; correction
``v3 = M (raw - o)``, ``M = inv(K)``.

Misalignment angles (exact both ways, no small-angle approximation): row ``i`` of ``N``
is the unit sensitivity axis ``n_i`` of sensor ``i`` in the case frame R3, and for each
other case axis ``j`` the angle ``gamma_ij = arcsin(n_i . e_j)`` is the tilt of sensor
axis ``i`` toward case axis ``j`` (its elevation out of the plane normal to ``e_j``). The
remaining component ``n_i . e_i = sqrt(1 - sin^2 gamma_ij - sin^2 gamma_ik)`` is positive.
Six angles, three sensitivities and three offsets: twelve numbers, as many as a general
``K`` and ``o``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.errors import CalibrationError

FloatArray = NDArray[np.float64]

AXES = ("x", "y", "z")
# (sensor axis i, case axis j) of each misalignment angle, in storage order.
MISALIGNMENT_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
MISALIGNMENT_NAMES: tuple[str, ...] = tuple(AXES[i] + AXES[j] for i, j in MISALIGNMENT_PAIRS)
# Physical parameter order used for covariances: sensitivities, misalignments, offsets.
PARAM_NAMES: tuple[str, ...] = (
    tuple(f"sensitivity_{a}" for a in AXES)
    + tuple(f"misalignment_{n}" for n in MISALIGNMENT_NAMES)
    + tuple(f"offset_{a}" for a in AXES)
)


def _vec(x: ArrayLike, n: int, what: str) -> FloatArray:
    a = np.array(x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise CalibrationError(f"{what}: expected {n} numbers, got {a.size}")
    return a


@dataclass(frozen=True)
class TriadParams:
    """Physical parameters of one triad: misalignment (rad), sensitivity, offset (raw units)."""

    misalignment: FloatArray = field(default_factory=lambda: np.zeros(6))
    sensitivity: FloatArray = field(default_factory=lambda: np.ones(3))
    offset: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "misalignment", _vec(self.misalignment, 6, "misalignment"))
        object.__setattr__(self, "sensitivity", _vec(self.sensitivity, 3, "sensitivity"))
        object.__setattr__(self, "offset", _vec(self.offset, 3, "offset"))

    @property
    def N(self) -> FloatArray:
        """Rows: unit sensitivity axes in R3."""
        return axes_matrix(self.misalignment)

    @property
    def K(self) -> FloatArray:
        """Forward matrix, ``raw = K v3 + o``."""
        return self.sensitivity[:, None] * self.N

    @property
    def M(self) -> FloatArray:
        """Correction matrix, ``v3 = M (raw - o)``."""
        return np.asarray(np.linalg.inv(self.K), dtype=np.float64)

    @classmethod
    def from_matrix(cls, K: ArrayLike, offset: ArrayLike) -> TriadParams:
        """Physical parameters of a forward matrix ``K`` and offset ``o``."""
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3):
            raise CalibrationError(f"matrix: expected 3x3, got shape {K.shape}")
        s = np.linalg.norm(K, axis=1)
        if np.any(s == 0) or np.any(np.diag(K) <= 0):
            raise CalibrationError(
                "matrix: each sensor axis must point within 90 deg of its case axis"
            )
        N = K / s[:, None]
        gam = np.array([np.arcsin(np.clip(N[i, j], -1.0, 1.0)) for i, j in MISALIGNMENT_PAIRS])
        return cls(misalignment=gam, sensitivity=s, offset=np.asarray(offset, dtype=float))

    @classmethod
    def from_correction(cls, M: ArrayLike, offset: ArrayLike) -> TriadParams:
        """Physical parameters of a correction matrix ``M`` and offset ``o``."""
        return cls.from_matrix(np.linalg.inv(np.asarray(M, dtype=float)), offset)

    def vector(self) -> FloatArray:
        """The 12 parameters in PARAM_NAMES order."""
        return np.concatenate([self.sensitivity, self.misalignment, self.offset]).astype(float)

    @classmethod
    def from_vector(cls, p: ArrayLike) -> TriadParams:
        """Inverse of `vector`."""
        p = _vec(p, 12, "parameter vector")
        return cls(misalignment=p[3:9], sensitivity=p[0:3], offset=p[9:12])


def axes_matrix(misalignment: ArrayLike) -> FloatArray:
    """``N`` from the six misalignment angles (rad)."""
    gam = _vec(misalignment, 6, "misalignment")
    N = np.zeros((3, 3))
    for (i, j), g in zip(MISALIGNMENT_PAIRS, gam, strict=True):
        N[i, j] = np.sin(g)
    diag2 = 1.0 - np.sum(N**2, axis=1)
    if np.any(diag2 <= 0):
        raise CalibrationError("misalignment: angles too large for a unit sensitivity axis")
    N[np.arange(3), np.arange(3)] = np.sqrt(diag2)
    return N


def physical_jacobian(K: ArrayLike) -> FloatArray:
    """d(sensitivity, misalignment) / d(K row-major), shape (9, 9), at ``K``."""
    K = np.asarray(K, dtype=float)
    s = np.linalg.norm(K, axis=1)
    N = K / s[:, None]
    J = np.zeros((9, 9))
    for i in range(3):
        J[i, 3 * i : 3 * i + 3] = N[i]  # ds_i / dK_i = n_i
    for m, (i, j) in enumerate(MISALIGNMENT_PAIRS):
        # n_ij = K_ij / |K_i|;  d n_ij / dK_i = (e_j - n_ij n_i) / s_i
        dn = -N[i, j] * N[i] / s[i]
        dn[j] += 1.0 / s[i]
        J[3 + m, 3 * i : 3 * i + 3] = dn / np.sqrt(1.0 - N[i, j] ** 2)
    return J


def correction_jacobian(K: ArrayLike) -> FloatArray:
    """d(M row-major) / d(K row-major), shape (9, 9): ``dM = -M dK M``."""
    M = np.linalg.inv(np.asarray(K, dtype=float))
    # vec_r(M dK M) = (M kron M^T) vec_r(dK) for row-major vec.
    out: FloatArray = np.kron(M, M.T).astype(np.float64) * -1.0
    return out
