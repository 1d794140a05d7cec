"""The pass/fail decision rule a certificate states and applies.

Guarded acceptance (ILAC-G8:09/2019, section 4.2.3; ISO 14253-1): an error passes only
if |error| + U <= tolerance, with U the expanded (k=2) uncertainty of that error. The
guard band w = U keeps the probability of a false PASS at or below about 2.5 % for each
checked value; the price is that a probe whose errors sit just inside its tolerance gets
FAIL ("within tolerance but inside the guard band"), which the reason says.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from reports import numbers

RULE_NAME = "guarded acceptance, w = U (ILAC-G8:09/2019 4.2.3)"
RULE_TEXT = (
    "PASS when, at every verification attitude, the absolute azimuth, zenith-angle and "
    "toolface errors after correction, and the total-field and dip errors (field QC), "
    "plus their expanded uncertainty U (k=2) do not exceed the tolerance: |e| + U <= T. "
    "Otherwise FAIL. For the angles U combines the turntable's stated axis accuracy "
    "(rectangular distribution) with the scatter of the probe's readings at that "
    "attitude; for total field and dip (independent of the turntable) U is the scatter."
)
#: checked quantities; the first three are the probe model's specification, the last two
#: the bench's field QC (|T| and dip computed from the corrected readings).
QUANTITIES = ("azimuth", "zenith", "toolface", "total_field", "dip")
ANGLES = ("azimuth", "zenith", "toolface")
UNITS = {"azimuth": "deg", "zenith": "deg", "toolface": "deg", "total_field": "nT",
         "dip": "deg"}
SPEC_KEYS = {"azimuth": "azimuth_deg", "zenith": "zenith_deg", "toolface": "toolface_deg",
             "total_field": "total_field_nt", "dip": "dip_deg"}


@dataclass(frozen=True)
class Finding:
    """One checked value that does not meet the rule."""

    attitude: int
    quantity: str
    error: float
    u_k2: float
    tolerance: float

    @property
    def outside_tolerance(self) -> bool:
        """True when the error alone exceeds the tolerance (not just the guard band)."""
        return abs(self.error) > self.tolerance


def expanded_uncertainty(axis_accuracy_deg: float, type_a_deg: float | None) -> float:
    """U (k=2) of an error: turntable accuracy as rectangular (0 for field QC), plus the
    reading scatter (type A, standard uncertainty)."""
    u_ref = axis_accuracy_deg / math.sqrt(3.0)
    u_a = type_a_deg or 0.0
    return 2.0 * math.hypot(u_ref, u_a)


def findings(
    rows: Sequence[dict], tolerance: dict[str, float]
) -> list[Finding]:
    """Every (attitude, quantity) whose after-correction error fails |e| + U <= T.

    `rows` hold per attitude ``id`` and ``after`` / ``u_k2`` dicts keyed by quantity
    (degrees, nT for total_field; None where undefined, e.g. toolface at zenith 0).
    """
    out: list[Finding] = []
    for row in rows:
        for q in QUANTITIES:
            e = row["after"].get(q)
            if e is None:
                continue
            u = row["u_k2"].get(q) or 0.0
            t = tolerance[q]
            if abs(e) + u > t:
                out.append(Finding(int(row["id"]), q, float(e), float(u), float(t)))
    return out


def _txt(x: float, quantity: str) -> str:
    return numbers.text(numbers.error(x, UNITS[quantity]))


def reasons(found: Sequence[Finding]) -> list[str]:
    """One sentence per failing quantity, naming the worst attitude and how many failed."""
    out: list[str] = []
    for q in QUANTITIES:
        fs = [f for f in found if f.quantity == q]
        if not fs:
            continue
        worst = max(fs, key=lambda f: abs(f.error) + f.u_k2)
        u = UNITS[q]
        n_out = sum(f.outside_tolerance for f in fs)
        n_guard = len(fs) - n_out
        parts = []
        if n_out:
            parts.append(f"{n_out} outside the tolerance")
        if n_guard:
            parts.append(f"{n_guard} within it but inside the guard band")
        name = q.replace("_", " ")
        out.append(
            f"{name} error after correction fails at {len(fs)} attitude(s) "
            f"({', '.join(parts)}); worst at attitude {worst.attitude}: "
            f"|e| = {_txt(abs(worst.error), q)} {u}, U = {_txt(worst.u_k2, q)} {u}, "
            f"tolerance {_txt(worst.tolerance, q)} {u}"
        )
    return out
