"""Attitude designs (degrees, rows of alpha, theta, phi) shared by bench/, tests and the demo."""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def standard_36() -> FloatArray:
    """36 attitudes: alpha 0/180, theta 30/90/150, phi every 60 deg.

    Every attitude has both reversal partners in the set: (alpha + 180) and
    (180 - theta, phi + 180), so offsets, misalignments and the bench quantities separate.
    """
    rows = itertools.product((0.0, 180.0), (30.0, 90.0, 150.0), range(0, 360, 60))
    return np.array([(a, t, float(p)) for a, t, p in rows])


def standard_72() -> FloatArray:
    """72 attitudes: `standard_36` plus the same at alpha 90/270 and phi shifted by 30."""
    rows = itertools.product((90.0, 270.0), (30.0, 90.0, 150.0), range(30, 390, 60))
    extra = np.array([(a, t, float(p % 360)) for a, t, p in rows])
    return np.vstack([standard_36(), extra])


def heldout_36() -> FloatArray:
    """36 verification attitudes at intermediate angles, none shared with `standard_36`."""
    rows = itertools.product((45.0, 135.0, 225.0, 315.0), (25.0, 65.0, 115.0), (20.0, 140.0, 260.0))
    return np.array(list(rows), dtype=float)
