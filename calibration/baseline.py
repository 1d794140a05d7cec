"""Ellipsoid ("hard/soft iron") fit: a symmetric matrix and an offset from raw readings
alone, the drone-style calibration. Kept as a baseline: it cannot see the rotation of the
triad relative to the case, which a turntable with known attitudes can."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calibration.errors import CalibrationInputError

FloatArray = NDArray[np.float64]


def ellipsoid_fit(raw: FloatArray, radius: float) -> tuple[FloatArray, FloatArray]:
    """Symmetric ``M`` and offset ``o`` with ``|M (raw - o)| ~ radius`` for every reading."""
    x, y, z = np.asarray(raw, dtype=float).T
    D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v, *_ = np.linalg.lstsq(D, np.ones_like(x), rcond=None)
    A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    o = -np.linalg.solve(A, v[6:9])
    k = 1.0 + o @ A @ o
    w, U = np.linalg.eigh(A / k)
    if np.any(w <= 0):
        raise CalibrationInputError("ellipsoid fit: readings do not lie on an ellipsoid")
    M = radius * (U * np.sqrt(w)) @ U.T
    return M, o
