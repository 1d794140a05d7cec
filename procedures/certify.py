"""Certification: issue a session's certificate through the register, or check one.

reports/ never opens the store (docs/architecture.md); this module reads a session, its
fit revision and its raw data, chooses each metadata field's source, and hands plain data
to reports. The CLI (app/commands/certificate.py, verify.py) and the GUI only adapt it.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from calibration.readings import Readings
from calibration.result import CalibrationResult
from calibration.verify import Verification, verify
from procedures import ramp_holdout
from procedures.analysis import (
    SessionAlignment,
    at_sensor_temperature,
    clock_times,
    held_out_at_sensors,
    in_site_field,
    readings_for,
    reference_of,
    session_acquisition,
    session_alignment,
    software_version,
)
from procedures.bench import Bench
from procedures.field_choice import CHOICE_TEXTS
from procedures.fit_summary import FieldUsed, FitSummary, PlateauVerdict
from procedures.outputs import check_output, same_file, store_files, write_atomic
from procedures.reference_align import ORIGIN_TEXT
from procedures.store import FitRevision, PlanEntry, SessionInfo, Store
from procedures.store.rows import REFERENCE_PROFILE_KIND
from procedures.store.select import is_url, open_store, read_notice
from reports import (
    assemble,
    content,
    digest,
    firmware,
    jsonfile,
    labfile,
    numbers,
    pdf,
    register,
)
from reports.errors import ReportInputError

READING_DIGEST_HEX = 12  # 48 bits per reading: enough to tell which one changed
RAW_DATA_METHOD = (
    "SHA-256 of the store's canonical serialisation of the session's raw data "
    "(session identity, plan, every attempt and every reading; procedures.store, "
    "format {fmt}); per attitude, SHA-256 of that attitude's plan, attempt and reading lines."
)


# ------------------------------------------------------------------- reading the session
@dataclass(frozen=True)
class SessionRecord:
    """What a certificate needs from one session and one of its fit revisions."""

    info: SessionInfo
    bench: Bench
    plan: list[PlanEntry]
    fits: list[FitRevision]
    fit: FitRevision
    result: CalibrationResult
    verification: Verification
    verified_on: str
    fit_readings: Readings
    verify_readings: Readings | None
    temp_range: tuple[float | None, float | None]
    run_start: str
    run_end: str
    raw_digest: str
    raw_format: str
    attitude_digests: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the reference magnetometer's record aligned with the readings (None: no frames),
    #: what it said it was (its stored `reference` event) and its profile as stored
    alignment: SessionAlignment | None = None
    reference_event: dict[str, Any] | None = None
    reference_profile: str = ""


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds")


def _iso_ms(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds")


def attitude_digests(lines: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Per plan index: SHA-256 of that attitude's raw-data lines, and a short digest of
    each of its readings (so a check can name the reading that changed).

    Lines are the store's canonical serialisation: ``plan|idx|...``,
    ``attempt|id|plan_idx|...`` and ``reading|id|attempt_id|...``.
    """
    attempt_plan: dict[str, str] = {}
    groups: dict[str, list[str]] = {}
    readings: dict[str, list[str]] = {}
    for line in lines:
        parts = line.split("|")
        if parts[0] == "plan":
            groups.setdefault(parts[1], []).append(line)
        elif parts[0] == "attempt":
            attempt_plan[parts[1]] = parts[2]
            groups.setdefault(parts[2], []).append(line)
        elif parts[0] == "reading":
            idx = attempt_plan.get(parts[2])
            if idx is not None:
                groups.setdefault(idx, []).append(line)
                short = hashlib.sha256(line.encode("utf-8")).hexdigest()[:READING_DIGEST_HEX]
                readings.setdefault(idx, []).append(f"{parts[1]}:{short}")
    out: dict[str, dict[str, Any]] = {}
    for idx in sorted(groups, key=int):
        h = hashlib.sha256()
        for line in groups[idx]:
            h.update(line.encode("utf-8") + b"\n")
        out[idx] = {"sha256": h.hexdigest(), "readings": readings.get(idx, [])}
    return out


def reading_changes(then: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """Which readings of one attitude changed, were added or are gone (by store id)."""
    a = dict(x.split(":") for x in then.get("readings", []))
    b = dict(x.split(":") for x in now.get("readings", []))
    out = []
    order = {rid: i for i, rid in enumerate(a)}
    for rid in sorted(set(a) | set(b), key=int):
        if rid not in b:
            out.append(f"reading {rid} is gone")
        elif rid not in a:
            out.append(f"reading {rid} was added")
        elif a[rid] != b[rid]:
            out.append(f"reading {rid} ({order[rid] + 1} of {len(a)}) changed")
    return out


def verification_of(readings: Readings, result: CalibrationResult, bench: Bench) -> Verification:
    """Verification at the given readings' attitudes against the bench's reference, as
    procedures.analysis does when it stores a fit (calibration.verify applies a model over
    temperature at each reading's own temperature)."""
    return verify(readings, result, reference_of(bench))


def load_session(store: Store, ref: str | int, revision: int | None) -> SessionRecord:
    """Read a session and one fit revision (the latest when `revision` is None)."""
    sid = store.resolve(ref)
    info = store.session(sid)
    fits = store.fits(sid)
    if not fits:
        raise ReportInputError(
            f"session {sid} in {store.identity} has no fit yet: run "
            f"`magbench reanalyze {sid}` first"
        )
    if revision is None:
        fit = fits[-1]
    else:
        match = [f for f in fits if f.revision == revision]
        if not match:
            have = ", ".join(str(f.revision) for f in fits)
            raise ReportInputError(
                f"--revision {revision}: session {sid} has fit revisions {have}"
            )
        fit = match[0]
    result = CalibrationResult.from_json(fit.result_json, f"session {sid} fit {fit.revision}")
    # the stored rows read once: the readings of both roles, their clock, the alignment
    # and the end time
    acquisition = session_acquisition(store, sid)
    plateau_rows = store.plateaus(sid)
    fit_readings = readings_for(store, sid, "fit", acquisition)
    if fit_readings is None:
        raise ReportInputError(
            f"session {sid}: no completed fit attitudes to certify (a verification-only "
            "session is certified through the session that fitted the probe)"
        )
    verify_readings = readings_for(store, sid, "verify", acquisition)
    temps = [float(t) for r in (fit_readings, verify_readings) if r is not None
             for t in (r.temp_c if r.temp_c is not None else [])]
    lag = None if result.temperature is None else result.temperature.channel_lag
    if lag is not None:  # residuals at the sensors' temperature the fit used (issue 13);
        # the conditions above state the probe's own readings
        fit_readings = at_sensor_temperature(
            fit_readings, clock_times(store, sid, "fit", acquisition), lag)
        verify_readings = held_out_at_sensors(acquisition, verify_readings, lag,
                                              plateau_rows)
    # Recomputed from the stored readings (deterministic, so it equals what the fit step
    # stored); held-out attitudes when the procedure has them, else the fit attitudes.
    ramp_band = ramp_holdout.band_mask(
        acquisition, ramp_holdout.ramp_plateau(plateau_rows), "verify").any()
    verified_on = ("held-out verification attitudes" + (
        " and temperatures of the ramp" if ramp_band else "")
        if verify_readings is not None else
        "the fit attitudes (the procedure has no held-out attitudes)")
    bench = Bench.from_dict(info.bench)
    # required only when the fit used it (a record too short to align: no section)
    alignment = session_alignment(store, sid, bench, required=result.field_model is not None
                                  and result.field_model.source == "reference",
                                  acquisition=acquisition)
    # a calibration fitted with the reference's variation is verified, and its residuals
    # stated, on the readings as they would have been in the site field (as the fit step)
    fit_readings = in_site_field(fit_readings, "fit", alignment, result)
    if verify_readings is not None:
        verify_readings = in_site_field(verify_readings, "verify", alignment, result)
    verification = verification_of(verify_readings or fit_readings, result, bench)
    events = store.events(sid)
    starts = [e[0] for e in events if e[1] == "start"]
    lines = list(store.raw_lines(sid))
    raw = store.raw_digest(sid)  # the store defines the canonical digest
    end_candidates = [e[0] for e in events] + [
        r.host_time for _p, _d, rows in acquisition for r in rows[-1:]
    ]
    ref_events = [e[3] for e in events if e[1] == "reference"]
    return SessionRecord(
        info=info,
        bench=bench,
        plan=store.plan(sid),
        fits=fits,
        fit=fit,
        result=result,
        verification=verification,
        verified_on=verified_on,
        fit_readings=fit_readings,
        verify_readings=verify_readings,
        temp_range=(min(temps), max(temps)) if temps else (None, None),
        run_start=_iso(min(starts)) if starts else info.created_at,
        run_end=_iso(max(end_candidates)) if end_candidates else info.created_at,
        raw_digest=raw,
        raw_format=lines[0] if lines else "",
        attitude_digests=attitude_digests(lines),
        alignment=alignment,
        reference_event=ref_events[0] if ref_events else None,
        reference_profile=_reference_profile(store, sid, bench) if alignment else "",
    )


def _reference_profile(store: Store, sid: int, bench: Bench) -> str:
    """The reference's profile as the certificate names it: the stored file (its source
    and SHA-256), else the name the bench file gives."""
    for f in store.session_files(sid):
        if f.kind == REFERENCE_PROFILE_KIND:
            return f"{f.source} (SHA-256 {f.sha256})"
    return bench.reference.profile if bench.reference is not None else "(not stated)"


# ------------------------------------------------------------------ building the inputs
def _field_text(rec: SessionRecord) -> str:
    f = rec.bench.field
    if f.source == "measured":
        how = "stated in the bench file as measured at the bench"
    else:
        how = f"from {f.model} ({f.model_version}) for {f.date} at the bench location"
    dip = rec.result.bench.get("dip")
    if dip is not None and dip.free:
        d = dip.to_dict()
        v, u = numbers.with_uncertainty(d["value"], d["U_k2"])
        how += (f"; dip re-estimated in the fit: {numbers.text(v)} deg "
                f"(U = {numbers.text(u)} deg, k=2)")
    return how


def _geomagnetic(rec: SessionRecord) -> dict[str, Any]:
    f = rec.bench.field
    loc = rec.bench.location
    if f.source != "measured" and f.model:
        return {"name": str(f.model), "version": str(f.model_version), "date": str(f.date),
                "total_nt": f.total_nt, "dip_deg": f.dip_deg,
                "latitude_deg": loc.latitude_deg, "longitude_deg": loc.longitude_deg}
    # A measured field: state what the model gives here, as the QC check it is.
    from procedures.bench import model_field

    date = datetime.fromisoformat(rec.run_start).date()
    try:
        m = model_field("igrf", loc, date)
    except Exception as exc:  # a model outside its validity must not stop a certificate
        return {"name": "IGRF", "version": f"not evaluated ({type(exc).__name__})",
                "date": date.isoformat(), "total_nt": None, "dip_deg": None,
                "latitude_deg": loc.latitude_deg, "longitude_deg": loc.longitude_deg}
    return {"name": str(m.model), "version": str(m.model_version), "date": str(m.date),
            "total_nt": m.total_nt, "dip_deg": m.dip_deg,
            "latitude_deg": loc.latitude_deg, "longitude_deg": loc.longitude_deg}


def _pick(*sources: Mapping[str, Any], key: str) -> Any:
    for s in sources:
        if s.get(key) not in (None, ""):
            return s[key]
    return None


def session_meta(
    rec: SessionRecord,
    lab: Mapping[str, Any],
    customer: str | None = None,
    authoriser: str | None = None,
) -> dict[str, Any]:
    """Certificate metadata: from the session, the bench it stored, and the lab file."""
    info = rec.info
    tt_bench = rec.bench.turntable
    tt_lab = lab.get("turntable", {})
    cert_lab = lab.get("certificate", {})
    fr = lab.get("field_reference", {})
    tol = rec.bench.tolerance_for(info.probe_model)
    spec_table = (f'[tolerances."{info.probe_model}"]'
                  if info.probe_model in rec.bench.tolerances else "[tolerances.default]")
    return {
        "lab": dict(lab.get("lab", {})),
        "bench": {"id": info.bench_id, "location": (
            f"{rec.bench.location.latitude_deg:.4f} N, {rec.bench.location.longitude_deg:.4f} E"
        )},
        "customer": {"name": customer or cert_lab.get("customer"),
                     "address": cert_lab.get("customer_address")},
        "item": {"model": info.probe_model, "serial": info.probe_serial,
                 "firmware": info.probe_firmware},
        "procedure": {"name": info.procedure_name, "sha256": info.procedure_sha256},
        "dates": {"run_start": rec.run_start, "run_end": rec.run_end},
        "people": {"operator": info.operator,
                   "authoriser": authoriser or cert_lab.get("authoriser")},
        "conditions": {
            "temperature_c": {"min": rec.temp_range[0], "max": rec.temp_range[1]},
            "local_field": {"total_nt": rec.bench.field.total_nt,
                            "dip_deg": rec.bench.field.dip_deg, "method": _field_text(rec)},
            "gravity_m_s2": rec.bench.field.gravity_ms2,
        },
        "traceability": {
            "turntable": {
                "model": _pick(tt_lab, tt_bench, key="model"),
                "serial": _pick(tt_lab, tt_bench, key="serial"),
                # what the run decided with (the session's bench); the lab file's only
                # for sessions recorded before the bench file stated it
                "axis_accuracy_deg": (rec.bench.axis_accuracy_deg
                                      if rec.bench.axis_accuracy_deg is not None
                                      else _pick(tt_lab, tt_bench, key="axis_accuracy_deg")),
                "calibration": _pick(tt_lab, tt_bench, key="calibration"),
            },
            "field_reference": {"description": fr.get("description"),
                                "calibration": fr.get("calibration")},
            "geomagnetic_model": _geomagnetic(rec),
        },
        "specification": {
            "model": info.probe_model,
            "source": cert_lab.get("specification_source", "bench file") + f" {spec_table}",
            "azimuth_deg": tol.azimuth_deg,
            "zenith_deg": tol.zenith_deg,
            "toolface_deg": tol.toolface_deg,
            "total_field_nt": tol.total_field_nt,
            "dip_deg": tol.dip_deg,
            "decision_rule": rec.bench.decision_rule,
        },
    }


def certificate_inputs(
    rec: SessionRecord,
    meta: Mapping[str, Any],
    number: str,
    issued: str,
    replaces: Iterable[str] = (),
    source: str = "certificate metadata",
    schema_version: int = content.SCHEMA_VERSION,
) -> content.CertificateInputs:
    """Everything the certificate is built from; `schema_version` 1 as the code before
    certificate-v2 built it (a model over temperature applied as its T_ref constants), so
    `check` compares a v1 file with what it was issued as (without field_variation)."""
    res = rec.result
    at_temperature = schema_version >= 2
    # v1 applied a model over temperature as its T_ref constants: the result without it
    verification = rec.verification if at_temperature else verify(
        rec.verify_readings or rec.fit_readings, replace(res, temperature=None),
        reference_of(rec.bench))
    return content.CertificateInputs(
        number=number,
        session=rec.info.uid,
        revision=rec.fit.revision,
        issued=issued,
        meta=meta,
        magnetometer=assemble.triad_input(res.magnetometer),
        accelerometer=(None if res.accelerometer is None
                       else assemble.triad_input(res.accelerometer)),
        fit=assemble.fit_input(res, rec.fit_readings, at_temperature),
        checks=assemble.attitude_checks(
            verification, rec.verify_readings or rec.fit_readings
        ),
        revisions=[_revision(f) for f in rec.fits],
        raw_data={"sha256": rec.raw_digest,
                  "method": RAW_DATA_METHOD.format(fmt=rec.raw_format),
                  "attitudes": rec.attitude_digests},
        software_version=software_version(),
        replaces=tuple(replaces),
        source=source,
        verified_on=rec.verified_on,
        temperature=assemble.thermal_input(res, plateau_decisions(rec.fit)),
        field_variation=(field_variation_input(rec)
                         if schema_version >= content.FIELD_VARIATION_VERSION else None),
    )


def field_variation_input(rec: SessionRecord) -> content.FieldVariationInput | None:
    """The certificate's field_variation section of a session with reference frames
    (None without): who the reference is, which field the fit used, the field during
    the run, the disturbed readings and the held-out verification without them."""
    from calibration.disturbance import Disturbance, verify_undisturbed
    from calibration.errors import CalibrationInputError

    al = rec.alignment
    if al is None:
        return None
    ev = rec.reference_event or {}
    summary = FitSummary.from_dict(rec.fit.summary)
    used = summary.field_used or FieldUsed("fixed", "site")
    fm = rec.result.field_model
    c = al.whole.conditions
    ver_role = "verify" if rec.verify_readings is not None else "fit"
    ver_r = rec.verify_readings or rec.fit_readings
    part = al.part(ver_role)
    n_dist = int(part.disturbed.sum())
    checks: list[content.AttitudeCheck] | None = None
    if n_dist == 0:
        note = "no verification reading was taken in a disturbed field"
    else:
        try:
            d = Disturbance(part.rate_nt_per_s, part.disturbed, c.rate_limit_nt_per_s)
            v = verify_undisturbed(ver_r, rec.result, d, reference_of(rec.bench))
            checks = assemble.attitude_checks(v, ver_r.subset(~part.disturbed))
            note = (f"recomputed without the {n_dist} verification reading(s) taken in a "
                    "disturbed field")
        except CalibrationInputError as exc:
            note = f"not recomputed: {exc}"
    text = CHOICE_TEXTS.get(used.choice, used.choice)
    if used.n_uncovered:
        text += (f"; {used.n_uncovered} fit reading(s) outside the reference's record had "
                 "their field floated")
    return content.FieldVariationInput(
        model=str(ev.get("model") or "(not identified)"),
        serial=str(ev.get("serial") or ""),
        firmware=str(ev.get("firmware") or ""),
        profile=rec.reference_profile,
        axes=list(ev.get("axes") or (rec.bench.reference.axes if rec.bench.reference
                                     else ("north", "east", "down"))),
        choice=used.choice, choice_text=text,
        floated=list(fm.floated) if fm is not None else [],
        n_blocks=len(fm.blocks) if fm is not None else 0,
        origin=ORIGIN_TEXT,
        clock_offset_s=al.whole.clock.offset_s,
        clock_source=al.whole.clock_source,
        frame_period_s=c.frame_period_s,
        n_frames=c.n_frames, start=_iso(c.start_host_time), end=_iso(c.end_host_time),
        n_uncovered=c.n_uncovered,
        range_ned_nt=list(c.range_ned_nt), total_range_nt=c.total_range_nt,
        max_rate_nt_per_s=c.max_rate_nt_per_s, rate_limit_nt_per_s=c.rate_limit_nt_per_s,
        # to the ms: a step's span lasts a fraction of a second
        disturbed=[content.DisturbedSpanInput(_iso_ms(s.start_host_time),
                                              _iso_ms(s.end_host_time), s.n_readings,
                                              s.max_rate_nt_per_s)
                   for s in c.disturbed],
        n_disturbed_verify=n_dist,
        undisturbed_checks=checks,
        undisturbed_note=note,
    )


def plateau_decision(p: PlateauVerdict) -> content.PlateauDecision:
    """A stored plateau verdict as the certificate's plain input."""
    return content.PlateauDecision(
        setpoint_c=p.setpoint_c, mean_temp_c=p.mean_temp_c, role=p.role,
        n_attitudes=p.n_attitudes, passed=p.passed, worst_finding=p.worst_finding,
        checks={q: (c.max_abs, c.limit, c.unit, c.ok) for q, c in p.checks.items()})


def plateau_decisions(fit: FitRevision) -> list[content.PlateauDecision]:
    """The per-plateau decisions the stored fit revision made (none at room temperature)."""
    return [plateau_decision(p) for p in FitSummary.from_dict(fit.summary).plateaus]


def _revision(f: FitRevision) -> dict[str, Any]:
    o = f.options
    parts = [str(o.get("reason") or "fit")]
    if o.get("free") is not None:
        parts.append("free: " + (", ".join(o["free"]) or "none"))
    if o.get("robust"):
        parts.append(f"robust: {o['robust']}")
    if o.get("mode"):
        parts.append(str(o["mode"]))
    if o.get("field"):  # fits before the field choice have no such option: notes unchanged
        parts.append(f"field: {o['field']}")
    note = str(f.summary.get("note") or "; ".join(parts))
    out: dict[str, Any] = {"revision": f.revision, "created": f.created_at, "note": note}
    try:
        r = CalibrationResult.from_json(f.result_json)
    except Exception:  # an unreadable old revision still appears in the history
        return out
    out["mag_residual_rms"] = math.sqrt(sum(x * x for x in r.magnetometer.residuals.rms) / 3)
    if r.accelerometer is not None:
        out["acc_residual_rms"] = math.sqrt(sum(x * x for x in r.accelerometer.residuals.rms) / 3)
    return out


# ---------------------------------------------------------------------------- issuing
@dataclass(frozen=True)
class IssuedFiles:
    """The files one `magbench certificate` wrote."""

    number: str
    verdict: str
    json: Path
    pdf: Path
    header: Path
    coefficients: Path


def find_lab_file(lab: Path | None, db: str | Path) -> Path:
    """The lab file to use: --lab, else lab.toml next to the session store (a file)."""
    if lab is not None:
        return lab
    if is_url(db):
        raise ReportInputError("no lab file: pass --lab FILE (the session store is a "
                               "PostgreSQL database, with no folder to find lab.toml in)")
    here = Path(db).resolve().parent / "lab.toml"
    if here.is_file():
        return here
    raise ReportInputError(
        f"no lab file: pass --lab FILE or put lab.toml next to {db} "
        "(see reports/example-lab.toml)"
    )


def _register_path(db: Path, register_path: Path | None) -> Path:
    reg = register_path or register.default_path(db)
    if same_file(reg, db):
        raise ReportInputError(f"--register {reg}: is the session store {db}; a register "
                               "is a file of its own")
    return reg


def _check_store(db: str | Path) -> None:
    if not is_url(db) and not Path(db).is_file():
        raise ReportInputError(f"--db {db}: no session store there")


@contextlib.contextmanager
def _opened(db: str | Path, read_only: bool = False) -> Iterator[Store]:
    store = open_store(db, create=False, read_only=read_only)
    try:
        yield store
    finally:
        store.close()


def open_register(db: str | Path, store: Store, register_path: Path | None = None,
                  readonly: bool = False) -> register.Register:
    """The register certificates of store `db` are numbered in: with a PostgreSQL store
    the lab register in its database (shared by every bench); with an SQLite store the
    file `register_path`, else certificates.sqlite next to the store. `verify` may name a
    register file with a PostgreSQL store too: the one a bench issued from before its
    store was copied into the lab database."""
    if is_url(db) and (register_path is None or not readonly):
        if register_path is not None:
            raise ReportInputError(
                f"--register {register_path}: the session store {store.identity} numbers "
                "certificates in the lab register in its database; --register names an "
                "SQLite store's register file")
        from reports.lab_register import LabRegister  # psycopg only when asked for

        return LabRegister(str(db), store.identity, readonly=readonly)
    if is_url(db):
        assert register_path is not None
        return register.CertificateRegister(register_path, readonly=True)
    return register.CertificateRegister(_register_path(Path(db), register_path),
                                        readonly=readonly)


def import_register(url: str, where: str, register_path: Path) -> tuple[int, int, int]:
    """Bring a bench's register file into the lab register of the database at `url`
    (`magbench db copy`): (numbers added, issue records added, entries already there).
    The file is only read; a second import adds nothing."""
    from reports.lab_register import LabRegister  # psycopg only when asked for

    with register.CertificateRegister(register_path, readonly=True) as bench:
        entries = bench.entries()
    with LabRegister(url, where) as lab:
        got = lab.import_entries(entries, str(Path(register_path).resolve()))
    return got.numbers, got.issued, got.already_there


def issue(
    db: str | Path,
    session: str | int,
    out_dir: Path,
    revision: int | None = None,
    lab_path: Path | None = None,
    register_path: Path | None = None,
    customer: str | None = None,
    authoriser: str | None = None,
    template: Path | None = None,
    now: datetime | None = None,
) -> IssuedFiles:
    """Build, number, seal and write a certificate for a session's fit revision.

    Each file is written atomically and never over an existing file, the store, the
    register, the lab file or the template (procedures.outputs). `db` is an SQLite file
    or a PostgreSQL URL (then the number comes from the lab register in that database)."""
    _check_store(db)
    lab_file = find_lab_file(lab_path, db)
    url = is_url(db)
    reg_files = [] if url else store_files(_register_path(Path(db), register_path))
    lab = labfile.load(lab_file)
    protected: list[tuple[str, str | Path]] = [
        *(("the session store", p) for p in ([] if url else store_files(Path(db)))),
        *(("the certificate register", p) for p in reg_files),
        ("the lab file", lab_file)]
    with _opened(db) as store:
        rec = load_session(store, session, revision)
        meta = session_meta(rec, lab, customer, authoriser)
        source = f"session {rec.info.id} with lab file {lab_file}"
        content.check_meta(meta, source)  # before a number is taken
        with contextlib.closing(open_register(db, store, register_path)) as reg:
            return _issue(rec, reg, lab, meta, source, out_dir, template, now, protected)


def _issue(rec: SessionRecord, reg: register.Register, lab: Mapping[str, Any],
           meta: Mapping[str, Any], source: str, out_dir: Path, template: Path | None,
           now: datetime | None, protected: list[tuple[str, str | Path]]) -> IssuedFiles:
    # --template, else the session's bench file's [certificate] template, else the lab's
    tpl_text = rec.bench.certificate.get("template") or lab.get("certificate", {}).get(
        "template")
    tpl = template or (Path(tpl_text) if tpl_text else None)
    issued_at = (now or datetime.now(UTC)).isoformat(timespec="seconds")
    if tpl is not None:
        protected = [*protected, ("the certificate template", tpl)]
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportInputError(f"--out {out_dir}: cannot create the folder ({exc.strerror})") \
            from None
    replaces = [i.number for i in reg.issued_for(rec.info.uid)]
    number = reg.reserve(str(lab["lab"]["code"]), rec.info.uid, rec.fit.revision)
    cert = digest.seal(content.build(
        certificate_inputs(rec, meta, number, issued_at, replaces, source)
    ))
    jsonfile.validate(cert, f"certificate {number}")
    pdf_bytes = pdf.render(cert, tpl)  # shows the content digest, so rendered first
    cert["digests"]["pdf_sha256"] = digest.sha256_hex(pdf_bytes)
    jsonfile.validate(cert, f"certificate {number}")
    stem = out_dir / number
    files = IssuedFiles(
        number=number,
        verdict=cert["verification"]["verdict"],
        json=stem.with_suffix(".json"),
        pdf=stem.with_suffix(".pdf"),
        header=out_dir / f"{number}_coefficients.h",
        coefficients=out_dir / f"{number}_coefficients.txt",
    )
    outputs: list[tuple[Path, str | bytes]] = [
        (files.json, jsonfile.dumps(cert)), (files.pdf, pdf_bytes),
        (files.header, firmware.c_header(cert)),
        (files.coefficients, firmware.coefficient_file(cert))]
    for path, _ in outputs:  # all refused before any is written
        check_output(path, protected, exclusive=True)
    # A failure from here on leaves the number void in the register, never reused.
    for path, data in outputs:
        write_atomic(path, data, protected, exclusive=True)
    reg.mark_issued(number, cert["digests"]["content"], cert["digests"]["pdf_sha256"])
    return files


# ---------------------------------------------------------------------------- checking
@dataclass
class CheckReport:
    """What `magbench verify` found: one line per check, every difference, and what could
    not be checked (then the certificate is not reported intact)."""

    number: str
    passed: list[str] = field(default_factory=list)
    altered: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    unchecked: list[str] = field(default_factory=list)

    @property
    def intact(self) -> bool:
        """True when nothing was found altered (see `complete` for what was checked)."""
        return not self.altered

    @property
    def complete(self) -> bool:
        """True when every check could be made."""
        return not self.unchecked

    @property
    def verdict(self) -> str:
        """'ALTERED', 'NOT FULLY CHECKED' or 'intact' (only when fully checked)."""
        if self.altered:
            return "ALTERED"
        return "intact" if self.complete else "NOT FULLY CHECKED"

    @property
    def exit_code(self) -> int:
        """VERIFY_INTACT, VERIFY_ALTERED or VERIFY_INCOMPLETE."""
        if self.altered:
            return VERIFY_ALTERED
        return VERIFY_INTACT if self.complete else VERIFY_INCOMPLETE


# magbench verify's exit codes (2 is every command's user error, app/cli.py)
VERIFY_INTACT = 0
VERIFY_ALTERED = 1
VERIFY_INCOMPLETE = 3


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out or {prefix: {}}
    if isinstance(data, list):
        out = {}
        for i, v in enumerate(data):
            out.update(_flatten(v, f"{prefix}[{i}]"))
        return out or {prefix: []}
    return {prefix: data}


def _show(x: Any) -> str:
    if x is _MISSING:
        return "(absent)"
    return numbers.text(x) if isinstance(x, float) else repr(x) if isinstance(x, str) else str(x)


_MISSING = object()


def differences(stated: Mapping[str, Any], expected: Mapping[str, Any]) -> list[str]:
    """Every leaf where two certificates differ, as 'path: stated X, expected Y', in the
    certificate's own order (results before the fit details and verification)."""
    a, b = _flatten(dict(stated)), _flatten(dict(expected))
    out = []
    for key in [*a, *(k for k in b if k not in a)]:
        va, vb = a.get(key, _MISSING), b.get(key, _MISSING)
        if va != vb or type(va) is not type(vb):
            out.append(f"{key}: certificate says {_show(va)}, the session gives {_show(vb)}")
    return out


def _meta_from_certificate(cert: Mapping[str, Any], rec: SessionRecord) -> dict[str, Any]:
    """Session metadata as issued, with what no session holds taken from the certificate."""
    lab = {
        "lab": cert["lab"],
        "certificate": {"authoriser": cert["people"]["authoriser"],
                        "customer": cert["customer"]["name"],
                        "customer_address": cert["customer"].get("address")},
        "turntable": cert["traceability"]["turntable"],
        "field_reference": cert["traceability"]["field_reference"],
    }
    meta = session_meta(rec, lab)
    meta["customer"] = dict(cert["customer"])
    meta["specification"]["source"] = cert["verification"]["specification"]["source"]
    return meta


def _check_register(rep: CheckReport, cert: Mapping[str, Any], db: str | Path, store: Store,
                    register_path: Path | None) -> str | None:
    """The register's checks; returns the PDF digest it recorded (None if none)."""
    number = cert["certificate"]["number"]
    stated = cert["digests"]["content"]
    file = (register_path if is_url(db) else _register_path(Path(db), register_path))
    if file is not None and not file.is_file():
        rep.unchecked.append(
            f"no certificate register at {file}: whether {number} was issued, and with "
            "this content, was not checked (a resealed edit of customer, authoriser, "
            "accreditation or dates would go unseen); pass --register FILE")
        return None
    with contextlib.closing(open_register(db, store, register_path, readonly=True)) as reg:
        reg_path = reg.where
        uid = cert["certificate"]["session"]
        known = reg.issued(number, uid)
        reserved = known is not None or reg.reserved(number, uid)
    if known is None and reserved:
        rep.altered.append(f"{number} was reserved but never issued by the register "
                           f"{reg_path} (its issue failed: the number is void)")
    elif known is None:
        rep.unchecked.append(
            f"{number} is not in the register {reg_path}: whether it was issued, and with "
            "this content, was not checked (is this the lab's register? pass --register)")
    elif known.content_sha256 != stated:
        rep.altered.append(
            f"{number}: the register {reg_path} recorded content digest "
            f"{known.content_sha256} at issue, the certificate states {stated}"
        )
    else:
        rep.passed.append(f"register {reg_path}: {number} issued with this digest")
    return None if known is None else known.pdf_sha256


def _check_pdf(rep: CheckReport, cert: Mapping[str, Any], pdf_path: Path,
               registered: str | None, named: bool) -> None:
    stated = cert["digests"].get("pdf_sha256")
    if stated is None and registered is None:
        rep.notes.append("issued before magbench recorded the PDF's digest: the PDF was "
                         "not checked (the JSON is the certificate's record)")
        return
    if registered is not None and stated != registered:
        rep.altered.append(f"digests.pdf_sha256: the certificate states {stated}, the "
                           f"register recorded {registered} at issue")
    expected = registered or stated
    if not pdf_path.is_file():
        if named:
            raise ReportInputError(f"--pdf {pdf_path}: no such file")
        rep.unchecked.append(f"no PDF at {pdf_path}: the PDF was not checked (pass --pdf FILE)")
        return
    try:
        actual = digest.sha256_hex(pdf_path.read_bytes())
    except OSError as exc:
        raise ReportInputError(f"{pdf_path}: cannot read ({exc.strerror})") from None
    if actual == expected:
        rep.passed.append(f"PDF {pdf_path} is the one issued ({actual[:16]}...)")
    else:
        rep.altered.append(f"{pdf_path}: PDF altered: its SHA-256 is {actual}, issued "
                           f"{expected}")


def check(cert_path: Path, db: str | Path, register_path: Path | None = None,
          limit: int = 12, pdf_path: Path | None = None) -> CheckReport:
    """Recompute a certificate's digests and content from the session store (an SQLite
    file or a PostgreSQL URL) and compare; check the register's issue record (`open_register`)
    and the PDF (`pdf_path`, default: the .pdf next to the JSON). What could not be
    checked is listed in `unchecked`, never passed over."""
    cert = jsonfile.load(cert_path)
    _check_store(db)
    number = cert["certificate"]["number"]
    rep = CheckReport(number)
    stated = cert["digests"]["content"]
    actual = digest.content_digest(cert)
    if stated == actual:
        rep.passed.append(f"content digest matches ({actual[:16]}...)")
    else:
        rep.altered.append(
            f"{cert_path}: content altered: its SHA-256 is {actual}, the certificate states "
            f"{stated}"
        )
    with _opened(db, read_only=True) as store:  # a check never migrates the store
        if (notice := read_notice(store)) is not None:
            rep.notes.append(notice)
        registered_pdf = _check_register(rep, cert, db, store, register_path)
        _check_pdf(rep, cert, pdf_path or Path(cert_path).with_suffix(".pdf"), registered_pdf,
                   named=pdf_path is not None)
        uid = cert["certificate"]["session"]
        rec = load_session(store, uid, cert["certificate"]["fit_revision"])
        plan = {str(p.idx): p for p in rec.plan}
    if rec.raw_digest == cert["digests"]["raw_data"]:
        rep.passed.append(f"raw-data digest matches ({rec.raw_digest[:16]}...)")
    else:
        rep.altered.append(
            f"session {rec.info.id} raw data altered: SHA-256 now {rec.raw_digest}, "
            f"certified {cert['digests']['raw_data']}"
        )
        then = cert["digests"]["attitudes"]
        now = rec.attitude_digests
        for idx in sorted(set(then) | set(now), key=int):
            if (then.get(idx) or {}).get("sha256") == (now.get(idx) or {}).get("sha256"):
                continue
            p = plan.get(idx)
            where = (f"attitude {idx} ({p.key}: alpha {p.alpha_deg:g}, theta {p.theta_deg:g}, "
                     f"phi {p.phi_deg:g} deg)" if p else f"attitude {idx}")
            if idx not in now:
                rep.altered.append(f"{where}: certified raw data no longer in the store")
            elif idx not in then:
                rep.altered.append(f"{where}: raw data in the store that was not certified")
            else:
                what = reading_changes(then[idx], now[idx]) or [
                    "its plan entry or attempt record changed"]
                rep.altered.append(f"{where}: {'; '.join(what)}")
    # rebuilt in the schema version the file states (a v1 certificate has no temperature
    # section, the attitudes' verdict alone and a thermal model applied at T_ref)
    version = jsonfile.version_of(cert, str(cert_path))
    rebuilt = digest.seal(content.build(certificate_inputs(
        rec, _meta_from_certificate(cert, rec), number, cert["certificate"]["issued"],
        cert["certificate"]["replaces"], schema_version=version,
    ), schema_version=version))
    body = {k: v for k, v in cert.items()}
    body["digests"] = {k: v for k, v in cert["digests"].items() if k != "content"}
    rebuilt["digests"].pop("content", None)
    diffs = [d for d in differences(body, rebuilt)
             if not d.startswith(("digests.raw_data", "digests.attitudes", "digests.pdf_sha256",
                                  "software.version"))]
    if not diffs:
        rep.passed.append(
            f"content matches session {rec.info.id} fit revision {rec.fit.revision} "
            "recomputed from the store"
        )
    else:
        rep.altered.append(
            f"{len(diffs)} value(s) differ from session {rec.info.id} fit revision "
            f"{rec.fit.revision} recomputed from the store:"
        )
        rep.altered.extend("  " + d for d in diffs[:limit])
        if len(diffs) > limit:
            rep.altered.append(f"  ... and {len(diffs) - limit} more")
    return rep
