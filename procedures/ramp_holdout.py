"""A ramp's held-out temperature band (`[ramp] holdout_c`): readings the fit never sees.

A ramp method soaks nowhere, so its verification at a temperature the fit did not use is
a band of the ramp itself: every reading of a ramp visit whose temperature channel reads
inside the band is taken out of the fit share and verified instead, corrected (as the fit
is) at its sensors' temperature with the fitted channel lag. The split is made on the
stored rows, once, so the fit, the reference alignment, the verification and the
certificate all see the same two shares.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from procedures.procedure import RAMP_KEY
from procedures.store.rows import PlateauRow

Acquisition = list[tuple[Any, Any, list[Any]]]


def ramp_plateau(plateaus: list[PlateauRow]) -> int | None:
    """The index of a session's ramp plateau (None: the session has no ramp)."""
    return next((q.idx for q in plateaus if q.key == RAMP_KEY), None)


def split(acquisition: Acquisition, ramp_idx: int | None,
          band: tuple[float, float] | None) -> Acquisition:
    """`Store.acquisition` rows with each ramp visit's readings inside `band` (the probe's
    channel, deg C, ends included) moved to a "verify" copy of its plan entry, after the
    visit's other readings; unchanged without a band or a ramp."""
    if band is None or ramp_idx is None:
        return acquisition
    lo, hi = band
    out: Acquisition = []
    for entry, done, rows in acquisition:
        if entry.plateau != ramp_idx or entry.role != "fit":
            out.append((entry, done, rows))
            continue
        inside = [r for r in rows if lo <= r.temp_c <= hi]
        outside = [r for r in rows if not lo <= r.temp_c <= hi]
        if outside:
            out.append((entry, done, outside))
        if inside:
            out.append((replace(entry, role="verify"), done, inside))
    return out


def band_mask(acquisition: Acquisition, ramp_idx: int | None, role: str) -> np.ndarray:
    """Per reading of `role` (in `analysis` order): whether it is a ramp visit's (none
    without a ramp: a room-temperature entry's plateau is None too)."""
    return np.array([ramp_idx is not None and entry.plateau == ramp_idx
                     for entry, _, rows in acquisition
                     if entry.role == role for _ in rows], dtype=bool)
