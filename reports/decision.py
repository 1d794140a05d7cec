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
    "toolface errors after correction plus their expanded uncertainty U (k=2) do not exceed "
    "the probe model's tolerance: |e| + U <= T. Otherwise FAIL. U combines the turntable's "
    "stated axis accuracy (rectangular distribution) with the scatter of the probe's "
    "readings at that attitude."
)
QUANTITIES = ("azimuth", "zenith", "toolface")


@dataclass(frozen=True)
class Finding:
    """One checked value that does not meet the rule."""

    attitude: int
    quantity: str
    error_deg: float
    u_k2_deg: float
    tolerance_deg: float

    @property
    def outside_tolerance(self) -> bool:
        """True when the error alone exceeds the tolerance (not just the guard band)."""
        return abs(self.error_deg) > self.tolerance_deg


def expanded_uncertainty(axis_accuracy_deg: float, type_a_deg: float | None) -> float:
    """U (k=2) of an angle error: turntable accuracy as rectangular, plus reading scatter."""
    u_ref = axis_accuracy_deg / math.sqrt(3.0)
    u_a = type_a_deg or 0.0
    return 2.0 * math.hypot(u_ref, u_a)


def findings(
    rows: Sequence[dict], tolerance_deg: dict[str, float]
) -> list[Finding]:
    """Every (attitude, quantity) whose after-correction error fails |e| + U <= T.

    `rows` hold per attitude ``id`` and ``after`` / ``u_k2`` dicts keyed by quantity
    (degrees; None where the angle is undefined, e.g. toolface at zenith 0).
    """
    out: list[Finding] = []
    for row in rows:
        for q in QUANTITIES:
            e = row["after"].get(q)
            if e is None:
                continue
            u = row["u_k2"].get(q) or 0.0
            t = tolerance_deg[q]
            if abs(e) + u > t:
                out.append(Finding(int(row["id"]), q, float(e), float(u), float(t)))
    return out


def _deg(x: float) -> str:
    return numbers.text(numbers.angle(x))


def reasons(found: Sequence[Finding]) -> list[str]:
    """One sentence per failing quantity, naming the worst attitude and how many failed."""
    out: list[str] = []
    for q in QUANTITIES:
        fs = [f for f in found if f.quantity == q]
        if not fs:
            continue
        worst = max(fs, key=lambda f: abs(f.error_deg) + f.u_k2_deg)
        n_out = sum(f.outside_tolerance for f in fs)
        n_guard = len(fs) - n_out
        parts = []
        if n_out:
            parts.append(f"{n_out} outside the tolerance")
        if n_guard:
            parts.append(f"{n_guard} within it but inside the guard band")
        out.append(
            f"{q} error after correction fails at {len(fs)} attitude(s) "
            f"({', '.join(parts)}); worst at attitude {worst.attitude}: "
            f"|e| = {_deg(abs(worst.error_deg))} deg, U = {_deg(worst.u_k2_deg)} deg, "
            f"tolerance {_deg(worst.tolerance_deg)} deg"
        )
    return out
