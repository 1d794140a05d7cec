"""What a stored fit revision says, typed: the verdict, the rule, the checks, the findings.

The store keeps it as JSON with the keys `to_dict()` writes (the keys stored sessions have
always had, so old sessions load); the CLI, the GUI and certification read it through
`FitSummary.from_dict`, and the CLI and GUI word the verdict with the same `lines()`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from calibration.acceptance import Finding


@dataclass(frozen=True)
class Check:
    """One checked quantity: worst |error| after correction, its limit, the rule's answer."""

    max_abs: float | None
    limit: float
    unit: str
    ok: bool

    def to_dict(self) -> dict[str, Any]:
        """The stored form."""
        return {"max_abs": self.max_abs, "limit": self.limit, "unit": self.unit, "ok": self.ok}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Check:
        """Inverse of to_dict."""
        v = d.get("max_abs")
        return cls(None if v is None else float(v), float(d["limit"]), str(d["unit"]),
                   bool(d["ok"]))


@dataclass(frozen=True)
class PlateauVerdict:
    """The decision rule applied to the held-out readings of one temperature plateau of a
    thermal session (the session's verdict passes only if every plateau's does)."""

    setpoint_c: float
    mean_temp_c: float
    role: str  # the plateau's role in the procedure: "fit" or "verify"
    n_attitudes: int
    passed: bool | None
    worst_finding: str | None
    checks: dict[str, Check]

    def to_dict(self) -> dict[str, Any]:
        """The stored form."""
        return {"setpoint_c": self.setpoint_c, "mean_temp_c": self.mean_temp_c,
                "role": self.role, "n_attitudes": self.n_attitudes, "passed": self.passed,
                "worst_finding": self.worst_finding,
                "checks": {q: c.to_dict() for q, c in self.checks.items()}}

    def line(self) -> str:
        """One line: the plateau, its verdict, its worst azimuth error and why it fails."""
        head = (f"plateau {self.setpoint_c:g} deg C ({self.role}, probe "
                f"{_num(self.mean_temp_c, 1)} deg C, {self.n_attitudes} held-out "
                f"attitude{'' if self.n_attitudes == 1 else 's'}): {verdict_word(self.passed)}")
        az = self.checks.get("azimuth")
        if az is not None and az.max_abs is not None:
            head += f", azimuth max |error| {az.max_abs:.4f} {az.unit}"
        if self.passed is False and self.worst_finding:
            head += f"; FAIL because {self.worst_finding}"
        return head

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PlateauVerdict:
        """Inverse of to_dict."""
        passed = d.get("passed")
        return cls(float(d["setpoint_c"]), float(d["mean_temp_c"]), str(d["role"]),
                   int(d["n_attitudes"]), None if passed is None else bool(passed),
                   d.get("worst_finding"),
                   {str(q): Check.from_dict(c) for q, c in (d.get("checks") or {}).items()})


@dataclass(frozen=True)
class FieldUsed:
    """Which field the fit expected (procedures.field_choice): the choice, what the
    per-reading variation came from ("site" or "reference"), the quantities floated per
    block and how many blocks, the block length (float-block), the fit readings the
    reference did not cover (floated) and flagged as disturbed, and the clock offset of
    the reference (host minus reference, s) when it had one."""

    choice: str
    source: str
    floated: tuple[str, ...] = ()
    n_blocks: int = 0
    block_s: float | None = None
    n_uncovered: int = 0
    n_disturbed: int = 0
    clock_offset_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The stored form."""
        return {"choice": self.choice, "source": self.source, "floated": list(self.floated),
                "n_blocks": self.n_blocks, "block_s": self.block_s,
                "n_uncovered": self.n_uncovered, "n_disturbed": self.n_disturbed,
                "clock_offset_s": self.clock_offset_s}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FieldUsed:
        """Inverse of to_dict."""
        b, c = d.get("block_s"), d.get("clock_offset_s")
        return cls(str(d["choice"]), str(d.get("source", "site")),
                   tuple(str(q) for q in d.get("floated") or ()), int(d.get("n_blocks", 0)),
                   None if b is None else float(b), int(d.get("n_uncovered", 0)),
                   int(d.get("n_disturbed", 0)), None if c is None else float(c))

    def line(self) -> str:
        """One line: which field, and what was floated or flagged."""
        from procedures.field_choice import CHOICE_TEXTS, FLOAT_BLOCK

        head = CHOICE_TEXTS.get(self.choice, self.choice)
        if self.choice == FLOAT_BLOCK:
            head += f" ({_num(self.block_s, 0)} s)"
        out = f"field: {self.choice}: {head}"
        if self.floated and self.n_blocks > 1:
            out += f"; {' and '.join(q.replace('_', ' ') for q in self.floated)} floated " \
                   f"in {self.n_blocks} blocks"
        if self.n_uncovered:
            out += (f"; {self.n_uncovered} reading(s) without reference frames, their field "
                    "floated")
        if self.clock_offset_s is not None:
            out += f"; reference clock offset {self.clock_offset_s:+.3f} s"
        if self.n_disturbed:
            out += f"; {self.n_disturbed} fit reading(s) in a disturbed field"
        return out


#: the stored keys FitSummary reads; any other key of a stored summary is kept in `extra`
_KEYS = ("passed", "verdict", "rule", "decision_rule", "decision_rule_text",
         "axis_accuracy_deg", "findings", "worst_finding", "reasons", "tolerance_model",
         "checks", "verified_on", "n_fit_attitudes", "n_verify_attitudes", "verification",
         "alpha0_deg", "dip_deg", "raw_sha256", "plateaus", "field")


@dataclass(frozen=True)
class FitSummary:
    """A fit revision's decision and the numbers behind it (degrees, nT)."""

    passed: bool | None
    verdict: str
    rule: str | None
    decision_rule: str | None
    decision_rule_text: str | None
    axis_accuracy_deg: float | None
    findings: tuple[Finding, ...]
    worst_finding: str | None
    reasons: tuple[str, ...]
    tolerance_model: str | None
    checks: dict[str, Check]
    verified_on: str
    n_fit_attitudes: int | None
    n_verify_attitudes: int | None
    verification: dict[str, Any]  # calibration.verify.Verification.summary()
    alpha0_deg: float | None
    dip_deg: float | None
    raw_sha256: str | None
    # per plateau of a thermal session, in procedure order; () for a room-temperature one
    plateaus: tuple[PlateauVerdict, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)  # keys written by other versions
    #: which field the fit expected; None: a summary stored before the choice existed
    field_used: FieldUsed | None = None

    def to_dict(self) -> dict[str, Any]:
        """The stored form (the keys of every stored session)."""
        return {
            **self.extra,
            "passed": self.passed,
            "verdict": self.verdict,
            "rule": self.rule,
            "decision_rule": self.decision_rule,
            "decision_rule_text": self.decision_rule_text,
            "axis_accuracy_deg": self.axis_accuracy_deg,
            "findings": [f.to_dict() for f in self.findings],
            "worst_finding": self.worst_finding,
            "reasons": list(self.reasons),
            "tolerance_model": self.tolerance_model,
            "checks": {q: c.to_dict() for q, c in self.checks.items()},
            "verified_on": self.verified_on,
            "n_fit_attitudes": self.n_fit_attitudes,
            "n_verify_attitudes": self.n_verify_attitudes,
            "verification": self.verification,
            "alpha0_deg": self.alpha0_deg,
            "dip_deg": self.dip_deg,
            "raw_sha256": self.raw_sha256,
            **({"plateaus": [p.to_dict() for p in self.plateaus]} if self.plateaus else {}),
            **({"field": self.field_used.to_dict()} if self.field_used is not None else {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FitSummary:
        """A stored summary (keys an older version did not write read as unknown)."""
        passed = d.get("passed")
        return cls(
            passed=None if passed is None else bool(passed),
            verdict=str(d.get("verdict") or verdict_word(passed)),
            rule=d.get("rule"),
            decision_rule=d.get("decision_rule"),
            decision_rule_text=d.get("decision_rule_text"),
            axis_accuracy_deg=d.get("axis_accuracy_deg"),
            findings=tuple(Finding.from_dict(f) for f in d.get("findings") or ()),
            worst_finding=d.get("worst_finding"),
            reasons=tuple(str(r) for r in d.get("reasons") or ()),
            tolerance_model=d.get("tolerance_model"),
            checks={str(q): Check.from_dict(c) for q, c in (d.get("checks") or {}).items()},
            verified_on=str(d.get("verified_on") or ""),
            n_fit_attitudes=d.get("n_fit_attitudes"),
            n_verify_attitudes=d.get("n_verify_attitudes"),
            verification=dict(d.get("verification") or {}),
            alpha0_deg=d.get("alpha0_deg"),
            dip_deg=d.get("dip_deg"),
            raw_sha256=d.get("raw_sha256"),
            plateaus=tuple(PlateauVerdict.from_dict(p) for p in d.get("plateaus") or ()),
            extra={k: v for k, v in d.items() if k not in _KEYS},
            field_used=FieldUsed.from_dict(d["field"]) if d.get("field") else None,
        )

    # -- how a person reads it (the CLI prints these lines, the GUI shows them) ------------
    def headline(self) -> str:
        """"PASS (held-out attitudes, 4 attitudes)" and the like."""
        n = "?" if self.n_verify_attitudes is None else self.n_verify_attitudes
        return f"{verdict_word(self.passed)} ({self.verified_on}, {n} attitudes)"

    def check_state(self, quantity: str) -> str:
        """ok, OUT (outside the tolerance) or GUARD BAND (inside it, but not by U)."""
        if self.checks[quantity].ok:
            return "ok"
        mine = [f for f in self.findings if f.quantity == quantity]
        return "OUT" if not mine or any(f.outside_tolerance for f in mine) else "GUARD BAND"

    def lines(self) -> list[str]:
        """The decision, check by check, in the words both the CLI and the GUI use; for a
        thermal session then one line per plateau (`PlateauVerdict.line`)."""
        out = [f"decision rule: {self.decision_rule or 'not stated'}"]
        if not self.passed and self.worst_finding:
            n = len(self.findings)
            out.append(f"FAIL because {self.worst_finding}"
                       f"{f' (and {n - 1} more finding(s))' if n > 1 else ''}")
        for name, c in self.checks.items():
            vs = "n/a" if c.max_abs is None else f"{c.max_abs:.4f}"
            out.append(f"{name:<12} max |error| {vs:>10} {c.unit:<3} limit {c.limit:g} "
                       f"{self.check_state(name)}")
        after = self.verification.get("after", {}).get("azimuth", {})
        if after:
            out.append(f"azimuth RMS after correction {_num(after.get('rms'), 4)} deg; "
                       f"alpha0 {_num(self.alpha0_deg, 3)} deg, "
                       f"dip {_num(self.dip_deg, 3)} deg")
        if self.field_used is not None and self.field_used.choice != "fixed":
            out.append(self.field_used.line())
        lag = (self.extra.get("temperature_model") or {}).get("channel_lag")
        if lag:
            out.append(lag_line(lag))
        return out + [p.line() for p in self.plateaus]


def lag_line(lag: Mapping[str, Any]) -> str:
    """The channel lag a thermal fit used (procedures.analysis.lag_summary) in words."""
    tau = _num(lag.get("tau_s"), 1)
    if not lag.get("estimated"):
        return f"temperature channel lag: {tau} s (given, not estimated)"
    u = lag.get("U_k2_s")
    if u is None:
        return (f"temperature channel lag: not determined by these readings (a ramp too "
                f"short or too slow to show it), {tau} s used")
    return f"temperature channel lag: {tau} s, U (k=2) {_num(u, 1)} s (estimated)"


def verdict_word(passed: bool | None) -> str:
    """PASS, FAIL, or NOT VERIFIED (no decision)."""
    return {True: "PASS", False: "FAIL"}.get(passed, "NOT VERIFIED")  # type: ignore[arg-type]


def _num(x: float | None, decimals: int) -> str:
    return "nan" if x is None or not math.isfinite(x) else f"{x:.{decimals}f}"
