"""Fit and verify a stored session: raw readings from the store to a new fit revision.

The fit uses the acquisition readings of complete attempts at `fit` attitudes; the
held-out `verify` attitudes are used only to verify. Pass/fail is the decision rule the
bench file states (calibration.acceptance: guarded |e| + U <= T by default, or simple
|e| <= T) on every held-out attitude's azimuth, zenith, toolface errors after correction
against the probe model's tolerances and |T| and dip against the field QC limits; the
certificate applies the same function to the same rows.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from procedures.bench import Bench, Tolerance
from procedures.errors import ProceduresInputError
from procedures.fit_summary import FitSummary
from procedures.store import Store
from procedures.version import software_version

DEFAULT_FREE = ("dip", "alpha0")
#: the robust loss a refit uses when asked for one without naming it (CLI and GUI alike)
DEFAULT_ROBUST = "soft_l1"


@dataclass(frozen=True)
class FitReport:
    """One stored fit revision and what it says."""

    session_id: int
    revision: int
    passed: bool | None
    summary: FitSummary
    result_json: str
    verification_json: str | None


def readings_for(store: Store, session_id: int, role: str) -> Any:
    """calibration Readings of a session's complete attitudes with a role (None if none)."""
    from calibration.readings import Readings

    rows = [(p, rs) for p, _, rs in store.acquisition(session_id) if p.role == role]
    if not rows:
        return None
    ang = np.array([(p.alpha_deg, p.theta_deg, p.phi_deg) for p, rs in rows for _ in rs])
    ids = np.array([p.idx for p, rs in rows for _ in rs])
    mag = np.array([r.mag for _, rs in rows for r in rs])
    acc = np.array([r.acc for _, rs in rows for r in rs])
    temp = np.array([r.temp_c for _, rs in rows for r in rs])
    return Readings.from_degrees(ang[:, 0], ang[:, 1], ang[:, 2], mag, acc, temp,
                                 attitude_id=ids)


def reference_of(bench: Bench) -> Any:
    """The calibration FieldReference of a bench."""
    from calibration.reference import FieldReference

    return FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)


def decide(verification: Any, readings: Any, bench: Bench, probe_model: str) -> Any:
    """The bench's decision rule on a Verification (of `readings`): an acceptance.Decision."""
    from calibration import acceptance

    rows = acceptance.rows(verification, readings, bench.axis_accuracy_deg)
    return acceptance.decide(rows, bench.tolerance_limits(probe_model), bench.decision_rule)


def checks_of(decision: Any, verification: Any, tol: Tolerance) -> dict[str, Any]:
    """Per quantity: worst |error| after correction, its limit, and whether it meets the rule
    (the per-check view the CLI and GUI print; the findings say why)."""
    from calibration import acceptance

    failing = {f.quantity for f in decision.findings}
    checks: dict[str, Any] = {}
    for quantity, limit_name in acceptance.SPEC_KEYS.items():
        errs = np.asarray(verification.after.get(quantity), dtype=float)
        if quantity in acceptance.ANGLES:
            errs = (errs + 180.0) % 360.0 - 180.0
        ok_vals = errs[np.isfinite(errs)]
        worst = float(np.abs(ok_vals).max()) if ok_vals.size else math.nan
        checks[quantity] = {"max_abs": None if math.isnan(worst) else worst,
                            "limit": float(getattr(tol, limit_name)),
                            "unit": acceptance.UNITS[quantity], "ok": quantity not in failing}
    return checks


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


@dataclass(frozen=True)
class PendingFit:
    """A fit revision computed and not yet stored (what `store_fit` writes): a process of a
    parallel reanalysis computes it, the one that stores keeps the order of revisions."""

    session_id: int
    options: dict[str, Any]
    result_json: str
    verification_json: str
    passed: bool | None
    summary: FitSummary


def analyse(
    store: Store,
    session_id: int,
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
    reason: str = "run",
) -> FitReport:
    """Fit the stored raw data, verify on the held-out attitudes, store a new revision."""
    return store_fit(store, prepare_fit(store, session_id, free, robust, reason))


def store_fit(store: Store, p: PendingFit) -> FitReport:
    """Store a computed fit as its session's next revision."""
    rev = store.add_fit(p.session_id, p.options, p.result_json, p.verification_json,
                        p.passed, p.summary.to_dict())
    return FitReport(p.session_id, rev, p.passed, p.summary, p.result_json,
                     p.verification_json)


def verifies_another_calibration(store: Store, session_id: int) -> bool:
    """Whether a session has no fit attitudes: its fit is another session's stored one (so
    it depends on what the store holds of that unit when it is analysed)."""
    return not any(p.role == "fit" for p in store.plan(session_id))


def prepare_fit(
    store: Store,
    session_id: int,
    free: tuple[str, ...] | None = None,
    robust: str | None = None,
    reason: str = "run",
) -> PendingFit:
    """Fit the stored raw data and verify on the held-out attitudes; nothing is stored."""
    from calibration import acceptance
    from calibration.fit import fit
    from calibration.result import CalibrationResult
    from calibration.verify import verify

    info = store.session(session_id)
    bench = Bench.from_dict(info.bench)
    ref = reference_of(bench)
    tol = bench.tolerance_for(info.probe_model)
    fit_r = readings_for(store, session_id, "fit")
    ver_r = readings_for(store, session_id, "verify")
    if store.next_plan_index(session_id) is not None:
        raise ProceduresInputError(
            f"session {session_id} is not fully recorded yet: resume it first "
            f"(magbench resume {session_id})")
    options: dict[str, Any] = {"free": list(DEFAULT_FREE if free is None else free),
                               "robust": robust, "reason": reason,
                               "software_version": software_version(),
                               "reference": ref.to_dict()}
    if fit_r is not None:
        result = fit(fit_r, ref, free=options["free"], robust=robust,
                     source=f"session {session_id}")
        result_json = result.to_json()
    else:
        # the stored text itself, not a re-serialisation of it
        result_json, origin = _stored_calibration(store, info.unit_serial, session_id)
        result = CalibrationResult.from_json(result_json)
        options.update({"mode": "verify-only", "calibration_from": origin})
    verification = None
    in_sample = ver_r is None
    if ver_r is None:
        ver_r = fit_r
    verification = verify(ver_r, result, ref)
    dec = decide(verification, ver_r, bench, info.probe_model)
    passed = dec.passed
    checks = checks_of(dec, verification, tol)
    worst = acceptance.worst(dec.findings)
    stored = _clean({
        "passed": passed,
        "verdict": dec.verdict,
        "rule": dec.rule,
        "decision_rule": dec.rule_name,
        "decision_rule_text": dec.rule_text,
        "axis_accuracy_deg": bench.axis_accuracy_deg,
        "findings": [f.to_dict() for f in dec.findings],
        "worst_finding": None if worst is None else worst.sentence(),
        "reasons": dec.reasons(),
        "tolerance_model": info.probe_model if info.probe_model in bench.tolerances
        else "default",
        "checks": checks,
        "verified_on": "fit attitudes (no held-out set)" if in_sample else "held-out attitudes",
        "n_fit_attitudes": 0 if fit_r is None else fit_r.n_attitudes,
        "n_verify_attitudes": ver_r.n_attitudes,
        "verification": verification.summary(),
        "alpha0_deg": math.degrees(result.alpha0),
        "dip_deg": math.degrees(result.dip),
        "raw_sha256": store.raw_digest(session_id),
    })
    summary = FitSummary.from_dict(stored)
    ver_json = json.dumps(_clean(verification.to_dict()))
    return PendingFit(session_id, options, result_json, ver_json, passed, summary)


def _stored_calibration(store: Store, serial: str, not_session: int) -> tuple[str, dict]:
    """The latest fitted calibration (JSON text) of a unit in the store, and where from."""
    for sid in reversed(store.session_ids()):
        if sid == not_session or store.session(sid).unit_serial != serial:
            continue
        for f in reversed(store.fits(sid)):
            if f.options.get("mode") != "verify-only":
                origin = {"session": sid, "uid": store.session(sid).uid,
                          "revision": f.revision}
                return f.result_json, origin
    raise ProceduresInputError(
        f"unit {serial}: no stored calibration to verify; run a calibration procedure first")
