"""Fit and verify a stored session: raw readings from the store to a new fit revision.

The fit uses the acquisition readings of complete attempts at `fit` attitudes; the
held-out `verify` attitudes are used only to verify. Pass/fail is the decision rule the
bench file states (calibration.acceptance: guarded |e| + U <= T by default, or simple
|e| <= T) on every held-out attitude's azimuth, zenith, toolface errors after correction
against the probe model's tolerances and |T| and dip against the field QC limits; the
certificate applies the same function to the same rows.

A session with temperature plateaus is fitted with the temperature model (the degrees and
T_ref its procedure's [model] states, else chosen automatically) over the readings of its
fit plateaus, verified with each held-out reading corrected at its own temperature, one
row per (attitude, plateau), and decided plateau by plateau too
(`FitSummary.plateaus`): the session passes only if every plateau's held-out readings do.

The field the fit expects is a choice (procedures.field_choice, `field=`): by default the
site field plus the variation a reference magnetometer saw when the session has its frames
(procedures.reference_align over the session's fit and held-out readings together, so one
origin and one clock serve both), else the constant site field as every older session.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from procedures import field_choice, ramp_holdout
from procedures.bench import Bench, Tolerance
from procedures.errors import ProceduresInputError
from procedures.fit_summary import Check, FieldUsed, FitSummary, PlateauVerdict
from procedures.procedure import LAG_ESTIMATE, RAMP_KEY, ModelSpec, parse_procedure
from procedures.reference_align import ReferenceAlignment, align
from procedures.reference_setup import ReferenceSetup
from procedures.store import Store
from procedures.store.rows import PlateauRow, ReferenceRow, ReferenceStatusRow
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


def readings_for(store: Store, session_id: int, role: str, acquisition: Any = None) -> Any:
    """calibration Readings of a session's complete attitudes with a role (None if none);
    `acquisition`: the session's `session_acquisition` rows when the caller has read them."""
    if acquisition is not None:
        return _readings_of(acquisition, role)[0]
    return readings_and_plateaus(store, session_id, role)[0]


def readings_and_plateaus(store: Store, session_id: int, role: str) -> tuple[Any, Any]:
    """`readings_for` and, per reading, the index of the session's plateau it was taken
    at (-1: room temperature); (None, None) if none."""
    return _readings_of(session_acquisition(store, session_id), role)


def session_acquisition(store: Store, session_id: int, proc: Any = None,
                        plateaus: list[PlateauRow] | None = None) -> Any:
    """`Store.acquisition` with a ramp's held-out band (`[ramp] holdout_c`) moved to the
    verify share (procedures.ramp_holdout.split): what every fit, verification and
    certificate of the session reads. `proc`: its parsed procedure when the caller has it;
    `plateaus`: its `Store.plateaus` rows likewise."""
    rows = store.acquisition(session_id)
    if proc is None:
        text = store.session(session_id).procedure_text
        if not _may_ramp(text):
            return rows
        proc = parse_procedure(text, f"<session {session_id} procedure>")
    if proc.ramp is None or proc.ramp.holdout_c is None:
        return rows
    q = store.plateaus(session_id) if plateaus is None else plateaus
    return ramp_holdout.split(rows, ramp_holdout.ramp_plateau(q), proc.ramp.holdout_c)


def held_out_at_sensors(acquisition: Any, ver_r: Any, lag: Any,
                        plateaus: list[PlateauRow]) -> Any:
    """The held-out readings `ver_r` (`_readings_of(acquisition, "verify")`) with those of
    a ramp's held-out band at the sensors' temperature the fit's channel lag gives (as the
    fit's own readings are), the slope taken over all the ramp's readings, fitted and held
    out, on the probe's clock; unchanged without a lag or a band."""
    from calibration.thermal_lag import sensor_temperature

    ramp_idx = ramp_holdout.ramp_plateau(plateaus)
    if ver_r is None or lag is None or ramp_idx is None:
        return ver_r
    mask = ramp_holdout.band_mask(acquisition, ramp_idx, "verify")
    if not mask.any():
        return ver_r
    rows = [(e.role, r) for e, _, rs in acquisition if e.plateau == ramp_idx for r in rs]
    clock = probe_clock_times(np.array([r.host_time for _, r in rows], dtype=float),
                              np.array([r.t_ms for _, r in rows], dtype=float))
    order = np.argsort(clock, kind="stable")
    sensors = np.empty(len(rows))
    sensors[order] = sensor_temperature(
        clock[order], np.array([r.temp_c for _, r in rows], dtype=float)[order], lag.tau_s,
        lag.smooth_s)
    temp = np.array(ver_r.temp_c, dtype=float)
    temp[mask] = sensors[np.array([role == "verify" for role, _ in rows], dtype=bool)]
    return replace(ver_r, temp_c=temp)


def _readings_of(acquisition: Any, role: str) -> tuple[Any, Any]:
    """`readings_and_plateaus` from a session's `Store.acquisition` rows (read once for
    both roles: a refit of a lab's sessions spends its time reading the store)."""
    from calibration.readings import Readings

    rows = [(p, rs) for p, _, rs in acquisition if p.role == role]
    if not rows:
        return None, None
    ang = np.array([(p.alpha_deg, p.theta_deg, p.phi_deg) for p, rs in rows for _ in rs])
    ids = np.array([p.idx for p, rs in rows for _ in rs])
    mag = np.array([r.mag for _, rs in rows for r in rs])
    acc = np.array([r.acc for _, rs in rows for r in rs])
    temp = np.array([r.temp_c for _, rs in rows for r in rs])
    plateau = np.array([-1 if p.plateau is None else p.plateau for p, rs in rows for _ in rs],
                       dtype=np.int64)
    return Readings.from_degrees(ang[:, 0], ang[:, 1], ang[:, 2], mag, acc, temp,
                                 attitude_id=ids), plateau


def reading_times(store: Store, session_id: int, role: str) -> np.ndarray:
    """Host times (s) of the readings `readings_for` returns, in the same order."""
    return _times_of(session_acquisition(store, session_id), role)


def _times_of(acquisition: Any, role: str) -> np.ndarray:
    """`reading_times` from a session's `Store.acquisition` rows (as `_readings_of`)."""
    return np.array([r.host_time for p, _, rs in acquisition if p.role == role for r in rs],
                    dtype=float)


def probe_clock_times(host_s: np.ndarray, t_ms: np.ndarray) -> np.ndarray:
    """Times (s) for the slope of the probe's temperature channel, in the readings' order:
    the probe's own clock (its channel is sampled on it; a simulated world runs 12 times
    faster than the host during a ramp, so host times made a 120 s lag look like 1440 s),
    steps where that clock went back (a power cycle, a resumed session's new probe, a
    wrap) bridged by the host's gap; starting at the first reading's host time."""
    host = np.asarray(host_s, dtype=float).reshape(-1)
    probe = np.asarray(t_ms, dtype=float).reshape(-1) / 1000.0
    order = np.argsort(host, kind="stable")
    dh, dp = np.diff(host[order]), np.diff(probe[order])
    steps = np.where(dp >= 0.0, dp, dh)
    out = np.empty_like(host)
    if host.size:
        out[order] = host[order[0]] + np.concatenate([[0.0], np.cumsum(steps)])
    return out


def clock_times(store: Store, session_id: int, role: str, acquisition: Any = None
                ) -> np.ndarray:
    """`probe_clock_times` of the readings `readings_for` returns, in the same order
    (`acquisition` as there)."""
    return _clock_of(session_acquisition(store, session_id) if acquisition is None
                     else acquisition, role)


def _clock_of(acquisition: Any, role: str) -> np.ndarray:
    """`probe_clock_times` of the readings `_readings_of` returns, in the same order."""
    rows = [r for p, _, rs in acquisition if p.role == role for r in rs]
    return probe_clock_times(np.array([r.host_time for r in rows], dtype=float),
                             np.array([r.t_ms for r in rows], dtype=float))


def reference_record(store: Store, session_id: int
                     ) -> tuple[list[ReferenceRow], list[ReferenceStatusRow]]:
    """A session's stored reference frames and line status rows (empty: none)."""
    return store.reference_samples(session_id), store.reference_status(session_id)


@dataclass(frozen=True)
class SessionAlignment:
    """The reference's alignment over a session's fit readings then its held-out ones
    (`readings_for` order): `fit` and `verify` are each role's share."""

    whole: ReferenceAlignment
    n_fit: int

    def part(self, role: str) -> ReferenceAlignment:
        """The alignment of one role's readings (conditions: the whole run's)."""
        sl = slice(0, self.n_fit) if role == "fit" else slice(self.n_fit, None)
        w = self.whole
        return replace(w, variation_nt=w.variation_nt[sl], covered=w.covered[sl],
                       rate_nt_per_s=w.rate_nt_per_s[sl], disturbed=w.disturbed[sl])


def session_alignment(
    store: Store, session_id: int, bench: Bench,
    record: tuple[list[ReferenceRow], list[ReferenceStatusRow]] | None = None,
    required: bool = True,
    acquisition: Any = None,
) -> SessionAlignment | None:
    """The reference's record (`record`, else read from the store) aligned with the
    session's readings (`acquisition`: its `Store.acquisition` rows when the caller has
    read them, else read here); None without frames, and when the frames cannot be
    aligned (too few) unless `required` (then the one-line ProceduresInputError says why)."""
    frames, status = reference_record(store, session_id) if record is None else record
    if not frames:
        return None
    setup = bench.reference or ReferenceSetup(profile="(not stated)")
    rows = session_acquisition(store, session_id) if acquisition is None else acquisition
    t_fit, t_ver = _times_of(rows, "fit"), _times_of(rows, "verify")
    try:
        return SessionAlignment(align(np.concatenate([t_fit, t_ver]), frames, status, setup),
                                t_fit.size)
    except ProceduresInputError as exc:
        if required:
            raise ProceduresInputError(f"session {session_id}: {exc}") from None
        return None


def in_site_field(readings: Any, role: str, aligned: SessionAlignment | None,
                  result: Any) -> Any:
    """A role's readings as the probe would have given them in the site field when its
    calibration was fitted with the reference's variation (calibration.field_variation.
    in_site_field; readings the reference did not cover are left as taken), so the
    held-out errors and the fit residuals against the site field hold no variation;
    unchanged otherwise."""
    from calibration.field_variation import in_site_field as remove_variation

    fm = getattr(result, "field_model", None)
    if aligned is None or fm is None or fm.source != "reference":
        return readings
    w = aligned.part(role).told_variation_nt
    return remove_variation(replace(readings, field_variation_nt=w), result)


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
    field: str | None = None,
    field_block_s: float | None = None,
) -> FitReport:
    """Fit the stored raw data, verify on the held-out attitudes, store a new revision."""
    return store_fit(store, prepare_fit(store, session_id, free, robust, reason, field,
                                        field_block_s))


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
    field: str | None = None,
    field_block_s: float | None = None,
) -> PendingFit:
    """Fit the stored raw data and verify on the held-out attitudes; nothing is stored.
    `field` (procedures.field_choice.FIELD_CHOICES, None: its default for the session)
    says which field the fit expects; `field_block_s` the block length of float-block."""
    from calibration import acceptance
    from calibration.result import CalibrationResult
    from calibration.verify import verify

    info = store.session(session_id)
    bench = Bench.from_dict(info.bench)
    ref = reference_of(bench)
    tol = bench.tolerance_for(info.probe_model)
    plateau_rows = store.plateaus(session_id)
    proc = (parse_procedure(info.procedure_text, f"<session {session_id} procedure>")
            if plateau_rows or _may_ramp(info.procedure_text) else None)
    acquisition = (session_acquisition(store, session_id, proc, plateau_rows)
                   if proc is not None else store.acquisition(session_id))
    fit_r, fit_p = _readings_of(acquisition, "fit")
    ramps = fit_while_ramping(proc, fit_p, bool(plateau_rows))
    model = proc.model if proc is not None and (plateau_rows or ramps) else None
    # the channel lag is fitted when the readings ramp or the procedure asks for it
    lag_fit = model is not None and (ramps or model.lag_s != 0)
    ver_r, ver_p = _readings_of(acquisition, "verify")
    if store.next_plan_index(session_id) is not None:
        raise ProceduresInputError(
            f"session {session_id} is not fully recorded yet: resume it first "
            f"(magbench resume {session_id})")
    options: dict[str, Any] = {"free": list(DEFAULT_FREE if free is None else free),
                               "robust": robust, "reason": reason,
                               "software_version": software_version(),
                               "reference": ref.to_dict()}
    if model is not None:
        options.update({"degrees": model.degrees, "t_ref_c": model.t_ref_c})
    if lag_fit:
        assert model is not None
        options["channel_lag"] = LAG_ESTIMATE if model.lag_s is None else model.lag_s
    field_used: FieldUsed | None = None
    aligned = None
    fit_r_sensors = fit_r
    if fit_r is not None:
        record = reference_record(store, session_id)
        choice, block_s = field_choice.check_choice(
            field, field_block_s, session_id, bool(record[0]), bool(plateau_rows))
        # another choice does not need the reference: a record too short to align is
        # then only not reported on
        aligned = session_alignment(store, session_id, bench, record,
                                    required=choice == field_choice.REFERENCE,
                                    acquisition=acquisition)
        if choice != field_choice.FIXED:  # old sessions' options unchanged
            options["field"] = choice
        if block_s is not None:
            options["field_block_s"] = block_s
        fp = field_choice.plan(choice, block_s, _times_of(acquisition, "fit"),
                               fit_p, None if aligned is None else aligned.part("fit"))
        spec = model or ModelSpec()
        fit_options: dict[str, Any] = dict(
            free=options["free"], robust=robust, source=f"session {session_id}",
            degrees=None if model is None else spec.degrees, t_ref_c=spec.t_ref_c)
        if lag_fit:
            result, fit_r_sensors = fit_lagged(fp, fit_r, _clock_of(acquisition, "fit"), ref,
                                               spec.lag_s, fit_options)
        else:
            result = field_choice.fit_planned(fp, fit_r, ref, **fit_options)
        result_json = result.to_json()
        fm = result.field_model
        field_used = FieldUsed(
            choice=choice, source="site" if fm is None else fm.source,
            floated=() if fm is None else fm.floated,
            n_blocks=0 if fm is None else len(fm.blocks), block_s=block_s,
            n_uncovered=fp.n_uncovered, n_disturbed=fp.n_disturbed,
            clock_offset_s=None if aligned is None else aligned.whole.clock.offset_s)
    else:
        # the stored text itself, not a re-serialisation of it
        result_json, origin = _stored_calibration(store, info.unit_serial, session_id)
        result = CalibrationResult.from_json(result_json)
        options.update({"mode": "verify-only", "calibration_from": origin})
    verification = None
    in_sample = ver_r is None
    if ver_r is None:
        # in-sample: corrected at the sensors' temperature when the fit modelled the lag
        ver_r, ver_p = (fit_r_sensors if lag_fit else fit_r), fit_p
    elif lag_fit and result.temperature is not None:
        ver_r = held_out_at_sensors(acquisition, ver_r, result.temperature.channel_lag,
                                    plateau_rows)
    ver_r = in_site_field(ver_r, "fit" if in_sample else "verify", aligned, result)
    verification = verify(ver_r, result, ref, plateau=ver_p if plateau_rows else None)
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
        "verified_on": "fit attitudes (no held-out set)" if in_sample else (
            "held-out attitudes and temperatures of the ramp"
            if proc is not None and proc.ramp is not None and proc.ramp.holdout_c
            else "held-out attitudes"),
        "n_fit_attitudes": 0 if fit_r is None else fit_r.n_attitudes,
        "n_verify_attitudes": ver_r.n_attitudes,
        "verification": verification.summary(),
        "alpha0_deg": math.degrees(result.alpha0),
        "dip_deg": math.degrees(result.dip),
        "raw_sha256": store.raw_digest(session_id),
        "plateaus": [p.to_dict() for p in plateau_verdicts(
            plateau_rows, verification, ver_r, fit_r, fit_p, bench, info.probe_model, tol,
            None if proc is None or proc.ramp is None else proc.ramp.holdout_c)],
        **({"temperature_model": temperature_summary(result)} if model is not None else {}),
    })
    summary = replace(FitSummary.from_dict(stored), field_used=field_used)
    ver_json = json.dumps(_clean(verification.to_dict()))
    return PendingFit(session_id, options, result_json, ver_json, passed, summary)


def fit_while_ramping(proc: Any, fit_p: Any, thermal: bool) -> bool:
    """Whether a session's fit readings were taken while the temperature moved: its
    procedure has [ramp], or it is thermal and fit readings belong to no plateau (the
    engine stores a ramp's visits so)."""
    if proc is not None and proc.ramp is not None:
        return True
    return thermal and fit_p is not None and bool(np.any(fit_p < 0))


def _may_ramp(procedure_text: str) -> bool:
    """Whether a procedure text may have a [ramp] table (parsed only then: an old room-
    temperature session's text is not parsed again to be refitted)."""
    return re.search(r"^\s*\[\s*ramp\s*\]", procedure_text, re.MULTILINE) is not None


def time_order(fp: field_choice.FieldPlan, readings: Any, host_time: np.ndarray
               ) -> tuple[np.ndarray, field_choice.FieldPlan, Any, np.ndarray]:
    """(the permutation into time order, the plan, readings and times in that order)."""
    order = np.argsort(host_time, kind="stable")
    plan = replace(
        fp, variation_nt=None if fp.variation_nt is None else fp.variation_nt[order],
        blocks=None if fp.blocks is None else fp.blocks[order])
    return order, plan, readings.subset(order), host_time[order]


def fit_lagged(fp: field_choice.FieldPlan, readings: Any, host_time: np.ndarray,
               reference: Any, lag_s: float | None, options: dict[str, Any]
               ) -> tuple[Any, Any]:
    """The fit of readings taken while the temperature moves: calibration.thermal_lag.
    fit_with_lag over them in time order (their host times), the channel lag `lag_s` given
    or (None) estimated, each reading at its sensors' temperature. Returns the result
    (its temperature model records the ChannelLag) and the readings, in their given order,
    with the sensors' temperature the fit used."""
    from calibration.thermal_lag import fit_with_lag

    _, plan, r, t = time_order(fp, readings, host_time)

    def fitter(rr: Any, *, plateaus: Any, **kw: Any) -> Any:
        return field_choice.fit_planned(plan, rr, reference, plateaus=plateaus, **kw)

    result, _ = fit_with_lag(r, t, fitter, tau_s=lag_s, **options)
    tm = result.temperature
    lag = None if tm is None else tm.channel_lag
    return result, readings if lag is None else at_sensor_temperature(readings, host_time, lag)


def at_sensor_temperature(readings: Any, host_time: np.ndarray, lag: Any) -> Any:
    """`readings` (in any order, taken at `host_time`) with each one's temperature the
    sensors' that a fit with channel lag `lag` (calibration.thermal_lag.ChannelLag) used:
    the fit's residuals and an in-sample verification are stated at it."""
    from calibration.thermal_lag import sensor_temperature

    order = np.argsort(host_time, kind="stable")
    sensors = np.empty(len(readings))
    sensors[order] = sensor_temperature(host_time[order], readings.temp_c[order], lag.tau_s,
                                        lag.smooth_s)
    return replace(readings, temp_c=sensors)


def model_of(procedure_text: str, session_id: int) -> ModelSpec:
    """The [model] of a session's stored procedure (its degrees and T_ref)."""
    return parse_procedure(procedure_text, f"<session {session_id} procedure>").model


def temperature_summary(result: Any) -> dict[str, Any] | None:
    """What a thermal fit's summary says of its temperature model: T_ref, validity range,
    how the degrees were chosen and the degrees per triad (the coefficients and their
    uncertainty are in the result JSON), and the channel lag when one was fitted."""
    tm = result.temperature
    if tm is None:
        return None
    out = {"t_ref_c": tm.t_ref_c, "valid_c": list(tm.valid_c), "choice": tm.choice,
           "degrees": {name: t.degrees.to_dict() for name, t in tm.triads.items()}}
    if tm.channel_lag is not None:
        out["channel_lag"] = lag_summary(tm.channel_lag)
    return out


def lag_summary(lag: Any) -> dict[str, Any]:
    """A fitted ChannelLag as the summary states it: tau (s), its U (k=2; 0 when given, not
    estimated; None when the readings could not tell it) and whether it was estimated."""
    return {"tau_s": lag.tau_s, "estimated": lag.u1_s > 0,
            "U_k2_s": 2.0 * lag.u1_s if math.isfinite(lag.u1_s) else None,
            "smooth_s": lag.smooth_s}


def plateau_verdicts(plateaus: Any, verification: Any, ver_r: Any, fit_r: Any, fit_p: Any,
                     bench: Bench, probe_model: str, tol: Tolerance,
                     band: tuple[float, float] | None = None) -> list[PlateauVerdict]:
    """Per plateau of the session (procedure order): the decision rule on its rows of
    `verification` (its held-out readings); a plateau without any: not decided (None).
    A ramp's held-out band (`band`) is its plateau's held-out readings: stated as a
    held-out plateau at the band's middle."""
    from calibration import acceptance

    out: list[PlateauVerdict] = []
    for q in sorted(plateaus, key=lambda q: q.idx):
        rows = np.flatnonzero(verification.plateau == q.idx)
        if rows.size == 0:
            temps = (fit_r.temp_c[fit_p == q.idx] if fit_r is not None
                     and fit_r.temp_c is not None else np.array([]))
            mean_t = float(np.mean(temps)) if temps.size else float(q.setpoint_c)
            out.append(PlateauVerdict(q.setpoint_c, mean_t, q.role, 0, None, None, {}))
            continue
        v = verification.select(rows)
        r = ver_r.subset(verification.reading_mask(rows))
        dec = decide(v, r, bench, probe_model)
        worst = acceptance.worst(dec.findings)
        checks = {k: Check.from_dict(_clean(c)) for k, c in checks_of(dec, v, tol).items()}
        mean_t = (float(np.mean(r.temp_c)) if r.temp_c is not None
                  and np.all(np.isfinite(r.temp_c)) else float(q.setpoint_c))
        in_band = band is not None and q.key == RAMP_KEY
        out.append(PlateauVerdict((band[0] + band[1]) / 2.0 if in_band and band else
                                  q.setpoint_c, mean_t, "verify" if in_band else q.role,
                                  int(rows.size), dec.passed,
                                  None if worst is None else worst.sentence(), checks))
    return out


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
