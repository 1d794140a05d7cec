"""The one pass/fail decision rule: stated once, applied by the run, the store and the
certificate alike.

Two rules, named in the bench file (``[tolerances] decision_rule``):

- ``guarded`` (default; ILAC-G8:09/2019 4.2.3, ISO 14253-1): an error passes only if
  |e| + U <= T, with U its expanded (k=2) uncertainty. The guard band w = U keeps the
  probability of a false PASS at or below about 2.5 % per checked value; the price is a
  FAIL for a probe whose errors sit just inside the tolerance ("within the tolerance but
  inside the guard band"), which the findings say.
- ``simple`` (ILAC-G8 4.2.1, w = 0): an error passes if |e| <= T; U is still stated.

The rule is applied to the errors and U rounded to the resolution the certificate prints
(0.0001 deg, 0.1 nT), so the run, the stored fit and the certificate give the same verdict
and a reader can redo every decision from the printed table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration import verify as _verify
from calibration.readings import Readings
from calibration.verify import Verification

#: rule keys as a bench file writes them; the first is the default.
RULES = ("guarded", "simple")
DEFAULT_RULE = "guarded"

RULE_NAMES = {
    "guarded": "guarded acceptance, w = U (ILAC-G8:09/2019 4.2.3)",
    "simple": "simple acceptance, w = 0 (ILAC-G8:09/2019 4.2.1)",
}
_CHECKED = (
    "at every verification attitude, the absolute azimuth, zenith-angle and toolface "
    "errors after correction, and the total-field and dip errors (field QC)"
)
_U = (
    "For the angles U combines the turntable's stated axis accuracy (rectangular "
    "distribution) with the scatter of the probe's readings at that attitude; for total "
    "field and dip (independent of the turntable) U is the scatter."
)
RULE_TEXTS = {
    "guarded": f"PASS when, {_CHECKED}, plus their expanded uncertainty U (k=2) do not "
               f"exceed the tolerance: |e| + U <= T. Otherwise FAIL. {_U}",
    "simple": f"PASS when, {_CHECKED}, do not exceed the tolerance: |e| <= T. Otherwise "
              f"FAIL. The expanded uncertainty U (k=2) is stated but not subtracted from the "
              f"tolerance (no guard band), so a PASS near the limit may be false. {_U}",
}

#: checked quantities and their units, as calibration.verify computes them (one source):
#: the first three are the probe model's specification, the last two the bench's field QC
#: (|T| and dip computed from the corrected readings).
QUANTITIES = _verify.QUANTITIES
UNITS = _verify.UNITS
ANGLES = QUANTITIES[:3]  # the probe's specification (errors wrapped to +-180 deg)
#: tolerance names (bench file keys, certificate specification keys) per quantity:
#: the quantity and its unit, as a bench file writes them.
SPEC_KEYS = {q: f"{q}_{UNITS[q].lower()}" for q in QUANTITIES}
#: decimals the decision (and the certificate) uses per unit.
DECIMALS = {"deg": 4, "nT": 1}


def check_rule(rule: str) -> str:
    """`rule` if it is a known rule key, else ValueError naming the choices."""
    if rule not in RULES:
        raise ValueError(f"unknown decision rule {rule!r} (expected one of {', '.join(RULES)})")
    return rule


def quantise(x: float | None, quantity: str) -> float | None:
    """An error or U rounded to the decision's resolution (None for undefined/non-finite)."""
    if x is None or not math.isfinite(x):
        return None
    r = round(float(x), DECIMALS[UNITS[quantity]])
    return 0.0 if r == 0 else r


def wrap180(x: float | None) -> float | None:
    """An angle error in degrees wrapped to [-180, 180) (None stays None)."""
    if x is None or not math.isfinite(x):
        return None
    return (x + 180.0) % 360.0 - 180.0


def expanded_uncertainty(axis_accuracy_deg: float | None, type_a: float | None) -> float:
    """U (k=2) of an error: turntable accuracy as rectangular (0 or None for field QC),
    plus the reading scatter (type A, standard uncertainty)."""
    u_ref = (axis_accuracy_deg or 0.0) / math.sqrt(3.0)
    return 2.0 * math.hypot(u_ref, type_a or 0.0)


def scatter(v: Verification, readings: Readings) -> list[dict[str, float | None]]:
    """Per attitude (in `v`'s order), the type-A standard uncertainty of each error after
    correction: std of the per-reading errors at that attitude (at one temperature
    plateau) / sqrt(n) (the error is of the mean reading); None with fewer than two
    readings."""
    assert v.attitude_id is not None
    inverse = v.rows_of(readings)  # the grouping verify() used: (attitude, plateau)
    out = []
    for k in range(v.attitude_id.size):
        sel = inverse == k
        row: dict[str, float | None] = {}
        for q in QUANTITIES:
            e = v.after_readings.get(q)[sel]
            e = e[np.isfinite(e)]
            row[q] = float(np.std(e, ddof=1) / math.sqrt(e.size)) if e.size > 1 else None
        out.append(row)
    return out


@dataclass(frozen=True)
class Row:
    """One verification attitude as the rule sees it: rounded errors after correction and
    their U (k=2), per quantity (None where undefined, e.g. toolface at zenith 0)."""

    id: int
    after: Mapping[str, float | None]
    u_k2: Mapping[str, float | None]


def row(attitude: int, after: Mapping[str, float | None],
        type_a: Mapping[str, float | None], axis_accuracy_deg: float | None) -> Row:
    """A Row from unrounded errors (angles wrapped) and type-A scatter."""
    a: dict[str, float | None] = {}
    u: dict[str, float | None] = {}
    for q in QUANTITIES:
        e = after.get(q)
        e = wrap180(e) if q in ANGLES else (None if e is None or not math.isfinite(e) else e)
        a[q] = quantise(e, q)
        u[q] = None if a[q] is None else quantise(
            expanded_uncertainty(axis_accuracy_deg if q in ANGLES else 0.0, type_a.get(q)), q)
    return Row(int(attitude), a, u)


def rows(v: Verification, readings: Readings, axis_accuracy_deg: float | None) -> list[Row]:
    """Every attitude of a Verification as Rows (the readings `v` was computed from)."""
    assert v.attitude_id is not None
    sc = scatter(v, readings)
    return [row(int(v.attitude_id[k]), {q: float(v.after.get(q)[k]) for q in QUANTITIES},
                sc[k], axis_accuracy_deg) for k in range(v.attitude_id.size)]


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

    @property
    def where(self) -> str:
        """"outside the tolerance" or "inside the guard band"."""
        return "outside the tolerance" if self.outside_tolerance else "inside the guard band"

    @property
    def unit(self) -> str:
        """deg or nT."""
        return UNITS[self.quantity]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (stored with a fit revision)."""
        return {"attitude": self.attitude, "quantity": self.quantity, "error": self.error,
                "u_k2": self.u_k2, "tolerance": self.tolerance, "unit": self.unit,
                "outside_tolerance": self.outside_tolerance}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Finding:
        """Inverse of to_dict."""
        return cls(int(d["attitude"]), str(d["quantity"]), float(d["error"]),
                   float(d["u_k2"]), float(d["tolerance"]))

    def sentence(self) -> str:
        """One line: which value, how far, against what."""
        u = self.unit
        return (f"{self.quantity.replace('_', ' ')} at attitude {self.attitude}: "
                f"|e| = {_txt(abs(self.error))} {u}, U = {_txt(self.u_k2)} {u}, "
                f"tolerance {_txt(self.tolerance)} {u} ({self.where})")


def _txt(x: float) -> str:
    return repr(0.0 if x == 0 else float(x))


def fails(error: float, u_k2: float, tolerance: float, rule: str) -> bool:
    """Does one value fail the rule?"""
    if rule == "simple":
        return abs(error) > tolerance
    return abs(error) + u_k2 > tolerance


def findings(rows_: Sequence[Row | Mapping[str, Any]], tolerance: Mapping[str, float],
             rule: str = DEFAULT_RULE) -> list[Finding]:
    """Every (attitude, quantity) whose after-correction error fails the rule.

    `rows_` are Rows, or dicts with ``id`` and ``after`` / ``u_k2`` keyed by quantity
    (the certificate's table rows), already rounded.
    """
    check_rule(rule)
    out: list[Finding] = []
    for r in rows_:
        rid, after, uk2 = ((r.id, r.after, r.u_k2) if isinstance(r, Row)
                           else (r["id"], r["after"], r["u_k2"]))
        for q in QUANTITIES:
            e = after.get(q)
            if e is None:
                continue
            u = uk2.get(q) or 0.0
            t = float(tolerance[q])
            if fails(e, u, t, rule):
                out.append(Finding(int(rid), q, float(e), float(u), t))
    return out


def worst(found: Sequence[Finding]) -> Finding | None:
    """The finding furthest beyond its tolerance (|e| + U - T), or None."""
    return max(found, key=lambda f: abs(f.error) + f.u_k2 - f.tolerance, default=None)


def reasons(found: Sequence[Finding]) -> list[str]:
    """One sentence per failing quantity, naming the worst attitude and how many failed."""
    out: list[str] = []
    for q in QUANTITIES:
        fs = [f for f in found if f.quantity == q]
        if not fs:
            continue
        w = max(fs, key=lambda f: abs(f.error) + f.u_k2)
        u = UNITS[q]
        n_out = sum(f.outside_tolerance for f in fs)
        n_guard = len(fs) - n_out
        parts = []
        if n_out:
            parts.append(f"{n_out} outside the tolerance")
        if n_guard:
            parts.append(f"{n_guard} within it but inside the guard band")
        out.append(
            f"{q.replace('_', ' ')} error after correction fails at {len(fs)} attitude(s) "
            f"({', '.join(parts)}); worst at attitude {w.attitude}: "
            f"|e| = {_txt(abs(w.error))} {u}, U = {_txt(w.u_k2)} {u}, "
            f"tolerance {_txt(w.tolerance)} {u}"
        )
    return out


@dataclass(frozen=True)
class Decision:
    """The verdict of one rule on a set of rows, with every finding behind it."""

    rule: str
    passed: bool
    findings: tuple[Finding, ...]

    @property
    def verdict(self) -> str:
        """PASS or FAIL."""
        return "PASS" if self.passed else "FAIL"

    @property
    def rule_name(self) -> str:
        """The rule as the certificate names it."""
        return RULE_NAMES[self.rule]

    @property
    def rule_text(self) -> str:
        """The rule as the certificate states it."""
        return RULE_TEXTS[self.rule]

    def reasons(self) -> list[str]:
        """One sentence per failing quantity."""
        return reasons(self.findings)


def decide(rows_: Sequence[Row | Mapping[str, Any]], tolerance: Mapping[str, float],
           rule: str = DEFAULT_RULE) -> Decision:
    """Apply `rule` to rounded rows against tolerances keyed by quantity."""
    found = findings(rows_, tolerance, rule)
    return Decision(rule, not found, tuple(found))
