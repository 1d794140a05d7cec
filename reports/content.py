"""The certificate's content as plain, versioned data (``certificate-v2``, with the optional
``field_variation`` section for a run with a reference magnetometer; v1 rebuilt for the
certificates issued before the temperature model).

Built once from plain inputs (fit result, verification, session metadata); every number
is rounded here through :mod:`reports.numbers`, so the JSON, the PDF and the firmware
files all show the same values. The dict this module returns is what the JSON file holds
and what the PDF template reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from reports import decision, numbers
from reports.errors import ReportInputError

#: the schema id of each certificate version this code writes or rebuilds (verify rebuilds
#: a certificate in the version it states, so an old file still compares field by field).
SCHEMA_IDS = {1: "https://magbench.example/schema/certificate-v1.json",
              2: "https://magbench.example/schema/certificate-v2.json"}
SCHEMA_VERSION = 2  # 2: the "temperature" section (null at room temperature)
SCHEMA_ID = SCHEMA_IDS[SCHEMA_VERSION]
#: the first version with the optional "field_variation" section (a new field old readers
#: may ignore keeps the version: docs/certificate-json.md "Versioning"); it is written only
#: for a run with a reference magnetometer, so a run without one is certified as before
FIELD_VARIATION_VERSION = 2
#: the verdict word of a plateau whose stored fit made no decision
NOT_VERIFIED = "NOT VERIFIED"
#: how a thermal certificate's verdict combines the plateaus (the certificate states it)
PLATEAU_RULE = ("A certificate over temperature is PASS only if the decision rule passes at "
                "every temperature plateau (and on the verification attitudes); a plateau "
                "that FAILs or was not verified makes it FAIL.")
#: how the degrees were chosen, in words (calibration.thermal_result.CHOICES)
CHOICE_TEXTS = {"bic": "chosen automatically per triad by the Bayesian information criterion "
                       "(lowest BIC among the degrees the plateaus support)",
                "given": "given by the procedure or the operator"}

#: the six misalignment angles of a triad, in the order TriadParams holds them.
MISALIGNMENT_NAMES = ("x toward y", "x toward z", "y toward x", "y toward z", "z toward x",
                      "z toward y")
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class TriadInput:
    """One triad's fitted correction, as plain numbers (matrix M, offset o: v3 = M (raw - o))."""

    matrix: Sequence[Sequence[float]]
    offset: Sequence[float]
    misalignment_deg: Sequence[float]
    misalignment_u_k2_deg: Sequence[float]
    sensitivity: Sequence[float]
    sensitivity_u_k2: Sequence[float]
    offset_u_k2: Sequence[float]
    unit: str
    raw_unit: str
    residual_rms: float


@dataclass(frozen=True)
class AttitudeCheck:
    """One verification attitude: commanded angles and the probe's errors before/after.

    Errors are degrees keyed by ``azimuth``, ``zenith``, ``toolface``; None where the angle
    is undefined (toolface and azimuth at zenith 0); total_field in nT. ``scatter`` is the standard
    uncertainty of each error from the readings' scatter (type A), if known.
    """

    id: int
    alpha_deg: float
    theta_deg: float
    phi_deg: float
    before: Mapping[str, float | None]
    after: Mapping[str, float | None]
    scatter: Mapping[str, float | None] = field(default_factory=dict)


@dataclass(frozen=True)
class AttitudeResidual:
    """Length of the fit residual at one fitted attitude, physical units (nT, m/s^2)."""

    id: int
    alpha_deg: float
    theta_deg: float
    phi_deg: float
    mag: float
    acc: float | None = None


@dataclass(frozen=True)
class FitInput:
    """How the fit was made: free bench quantities, readings used, residual per attitude.

    ``bench`` maps a bench quantity (e.g. ``dip``, ``alpha0``, ``total_field``) to
    (value, U k=2, unit, estimated?) with angles in degrees.
    """

    free: Sequence[str]
    robust: str | None
    n_readings: int
    n_attitudes: int
    bench: Mapping[str, tuple[float, float, str, bool]]
    residuals: Sequence[AttitudeResidual]


@dataclass(frozen=True)
class ParameterValue:
    """A physical parameter (calibration.error_model.PARAM_NAMES) at one temperature:
    misalignments in degrees, U with k=2 in the value's unit."""

    name: str
    value: float
    u_k2: float
    unit: str


@dataclass(frozen=True)
class Coefficient:
    """Coefficient of dT^power (dT = T - T_ref) in one model element (K_xy, offset_x)."""

    element: str
    power: int
    value: float
    u_k2: float
    unit: str


@dataclass(frozen=True)
class ThermalTriadInput:
    """One triad's temperature model: degrees per group, coefficients, the degrees the
    choice compared (degrees, BIC) and each parameter along the validity range."""

    unit: str
    raw_unit: str
    degrees: Mapping[str, int]
    coefficients: Sequence[Coefficient]
    selection: Sequence[tuple[Mapping[str, int], float]]
    curve_temps_c: Sequence[float]
    curve: Sequence[Sequence[ParameterValue]]  # per temperature, the 12 parameters


@dataclass(frozen=True)
class PlateauDiagnostic:
    """One fitted plateau: its temperatures, the joint model's residual RMS on its readings
    per triad, and (diagnostic) the parameters of a fit of its readings alone."""

    mean_c: float
    min_c: float
    max_c: float
    n_readings: int
    n_attitudes: int
    residual_rms: Mapping[str, float]
    alone: Mapping[str, Sequence[ParameterValue]]
    error: str | None = None


@dataclass(frozen=True)
class ParametersAt:
    """The model's parameters at one plateau temperature (``role`` fit or verify)."""

    temp_c: float
    role: str
    in_range: bool
    triads: Mapping[str, Sequence[ParameterValue]]


@dataclass(frozen=True)
class PlateauDecision:
    """The stored fit's decision at one plateau (procedures.fit_summary.PlateauVerdict as
    plain data): ``checks`` maps a quantity to (max |error|, limit, unit, ok)."""

    setpoint_c: float
    mean_temp_c: float
    role: str
    n_attitudes: int
    passed: bool | None
    worst_finding: str | None
    checks: Mapping[str, tuple[float | None, float, str, bool]]


@dataclass(frozen=True)
class ChannelLagInput:
    """The channel lag a thermal fit used: ``tau_s``, its ``u_k2_s`` (k=2; 0 when given,
    inf when the readings could not tell it), whether ``estimated``, the slope width."""

    tau_s: float
    u_k2_s: float
    estimated: bool
    smooth_s: float


@dataclass(frozen=True)
class ThermalInput:
    """A certificate's temperature model (absent for a room-temperature calibration)."""

    t_ref_c: float
    valid_c: tuple[float, float]
    choice: str
    triads: Mapping[str, ThermalTriadInput]
    plateaus: Sequence[PlateauDiagnostic]
    parameters_at: Sequence[ParametersAt]
    decisions: Sequence[PlateauDecision]
    #: the probe temperature channel's lag behind its sensors the fit used (issue 13);
    #: None when the fit did not model it
    channel_lag: ChannelLagInput | None = None


@dataclass(frozen=True)
class DisturbedSpanInput:
    """Readings taken one after the other while the field changed faster than the limit:
    ISO times of the first and last, how many, the largest rate (nT/s)."""

    start: str
    end: str
    n_readings: int
    max_rate_nt_per_s: float


@dataclass(frozen=True)
class FieldVariationInput:
    """The reference magnetometer of a run and the field it saw (``field_variation``).

    Who the reference is (from the run's stored identification and its profile), which
    field the fit expected (``choice`` of procedures.field_choice and its words), the
    clock offset found (host minus reference, s), the record's span, the range of each
    NED component and of the total field (nT) and the largest rate (nT/s) over the run,
    the disturbed spans, and the verification recomputed without the disturbed held-out
    readings (``undisturbed_checks``; None when none was disturbed or none is left, then
    ``undisturbed_note`` says which)."""

    model: str
    serial: str
    firmware: str
    profile: str
    axes: Sequence[str]
    choice: str
    choice_text: str
    floated: Sequence[str]
    n_blocks: int
    origin: str
    clock_offset_s: float
    clock_source: str
    frame_period_s: float
    n_frames: int
    start: str
    end: str
    n_uncovered: int
    range_ned_nt: Sequence[float]
    total_range_nt: float
    max_rate_nt_per_s: float
    rate_limit_nt_per_s: float
    disturbed: Sequence[DisturbedSpanInput]
    n_disturbed_verify: int
    undisturbed_checks: Sequence[AttitudeCheck] | None
    undisturbed_note: str


@dataclass(frozen=True)
class CertificateInputs:
    """Everything a certificate is made of, as plain data the app gathers from the store."""

    number: str
    session: str
    revision: int
    issued: str
    meta: Mapping[str, Any]
    magnetometer: TriadInput
    accelerometer: TriadInput | None
    fit: FitInput
    checks: Sequence[AttitudeCheck]
    revisions: Sequence[Mapping[str, Any]]
    raw_data: Mapping[str, Any]
    software_version: str
    replaces: Sequence[str] = ()
    source: str = "session metadata"
    verified_on: str = "held-out verification attitudes"
    temperature: ThermalInput | None = None
    #: the reference magnetometer and the field it saw; None: a run without one
    field_variation: FieldVariationInput | None = None


# (dotted field, expected type, what it should hold) for every metadata field a
# certificate needs; checked up front so a missing one is named before anything renders.
REQUIRED_META: tuple[tuple[str, type | tuple[type, ...], str], ...] = (
    ("lab.name", str, "the laboratory's name"),
    ("lab.address", str, "the laboratory's address"),
    ("bench.id", str, "the bench identifier"),
    ("customer.name", str, "the customer's name"),
    ("item.model", str, "the probe model"),
    ("item.serial", str, "the probe serial number"),
    ("item.firmware", str, "the probe firmware version"),
    ("procedure.name", str, "the procedure name"),
    ("procedure.sha256", str, "the procedure file's SHA-256"),
    ("dates.run_start", str, "an ISO 8601 date-time"),
    ("dates.run_end", str, "an ISO 8601 date-time"),
    ("people.operator", str, "the operator's name"),
    ("people.authoriser", str, "the authorising signatory's name"),
    ("conditions.local_field.total_nt", (int, float), "a total field in nT"),
    ("conditions.local_field.dip_deg", (int, float), "a dip angle in degrees"),
    ("conditions.local_field.method", str, "how the local field was obtained"),
    ("traceability.turntable.model", str, "the turntable model"),
    ("traceability.turntable.axis_accuracy_deg", (int, float), "axis accuracy in degrees"),
    ("traceability.field_reference.description", str, "the field reference"),
    ("traceability.geomagnetic_model.name", str, "the geomagnetic model's name"),
    ("traceability.geomagnetic_model.version", str, "the geomagnetic model's version"),
    ("specification.azimuth_deg", (int, float), "the azimuth tolerance in degrees"),
    ("specification.zenith_deg", (int, float), "the zenith-angle tolerance in degrees"),
    ("specification.toolface_deg", (int, float), "the toolface tolerance in degrees"),
    ("specification.total_field_nt", (int, float), "the total-field QC limit in nT"),
    ("specification.dip_deg", (int, float), "the dip QC limit in degrees"),
)


def _get(meta: Mapping[str, Any], dotted: str) -> Any:
    node: Any = meta
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def check_meta(meta: Mapping[str, Any], source: str = "session metadata") -> None:
    """Raise ReportInputError naming the first missing or mistyped metadata field."""
    for dotted, typ, what in REQUIRED_META:
        value = _get(meta, dotted)
        if value is None or value == "":
            raise ReportInputError(f"{source}: field '{dotted}' is missing (expected {what})")
        if isinstance(value, bool) or not isinstance(value, typ):
            raise ReportInputError(
                f"{source}: field '{dotted}' is {value!r} (expected {what})"
            )
    for q in decision.QUANTITIES:
        key = decision.SPEC_KEYS[q]
        if _get(meta, f"specification.{key}") <= 0:
            raise ReportInputError(
                f"{source}: field 'specification.{key}' must be a tolerance > 0 "
                f"({decision.UNITS[q]})"
            )


def _opt(x: float | None, q: str) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return numbers.error(x, decision.UNITS[q])


def _wrap180(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return (x + 180.0) % 360.0 - 180.0


def _triad(t: TriadInput, name: str) -> dict[str, Any]:
    def measured(values: Sequence[float], us: Sequence[float]) -> list[dict[str, float]]:
        out = []
        for v, u in zip(values, us, strict=True):
            rv, ru = numbers.with_uncertainty(v, u)
            out.append({"value": rv, "u_k2": ru})
        return out

    if len(t.misalignment_deg) != 6 or len(t.sensitivity) != 3 or len(t.offset) != 3:
        raise ReportInputError(f"{name}: expected 6 misalignment angles, 3 sensitivities, "
                               "3 offsets")
    mis = measured(t.misalignment_deg, t.misalignment_u_k2_deg)
    return {
        "unit": t.unit,
        "raw_unit": t.raw_unit,
        "misalignment_deg": [
            {"name": n, **m} for n, m in zip(MISALIGNMENT_NAMES, mis, strict=True)
        ],
        "sensitivity": [
            {"axis": a, **m}
            for a, m in zip(AXES, measured(t.sensitivity, t.sensitivity_u_k2), strict=True)
        ],
        "offset": [
            {"axis": a, **m}
            for a, m in zip(AXES, measured(t.offset, t.offset_u_k2), strict=True)
        ],
        "matrix": [[numbers.coefficient(x) for x in row] for row in t.matrix],
        "offset_vector": [numbers.coefficient(x) for x in t.offset],
        "residual_rms": numbers.significant(t.residual_rms, 3),
    }


def _stats(values: Sequence[float | None], q: str) -> dict[str, float | None]:
    xs = [abs(v) for v in values if v is not None and math.isfinite(v)]
    if not xs:
        return {"rms": None, "max": None}
    rms = math.sqrt(sum(x * x for x in xs) / len(xs))
    unit = decision.UNITS[q]
    return {"rms": numbers.error(rms, unit), "max": numbers.error(max(xs), unit)}


def _verification(inp: CertificateInputs, with_plateaus: bool = True) -> dict[str, Any]:
    spec = inp.meta["specification"]
    qs = decision.QUANTITIES
    tol = {q: float(spec[decision.SPEC_KEYS[q]]) for q in qs}
    acc = float(inp.meta["traceability"]["turntable"]["axis_accuracy_deg"])
    rule = str(spec.get("decision_rule") or decision.DEFAULT_RULE)
    if rule not in decision.RULES:
        raise ReportInputError(f"{inp.source}: field 'specification.decision_rule' is "
                               f"{rule!r} (expected one of {', '.join(decision.RULES)})")
    rows: list[dict[str, Any]] = []

    for c in inp.checks:
        # The rule is applied to the rounded numbers the certificate shows (the same
        # calibration.acceptance rows the stored fit was decided on), so a reader can
        # redo every decision from the printed table.
        r = decision.row(c.id, c.after, c.scatter, acc)
        rows.append({
            "id": int(c.id),
            "alpha_deg": numbers.angle(c.alpha_deg),
            "theta_deg": numbers.angle(c.theta_deg),
            "phi_deg": numbers.angle(c.phi_deg),
            "before": {q: _opt(_wrap180(c.before.get(q)) if q in decision.ANGLES
                               else c.before.get(q), q) for q in qs},
            "after": dict(r.after),
            "u_k2": dict(r.u_k2),
        })
    dec = decision.decide(rows, tol, rule)
    failing = {(f.attitude, f.quantity) for f in dec.findings}
    for row in rows:
        row["pass"] = not any((row["id"], q) in failing for q in qs)
    if not rows:
        raise ReportInputError(f"{inp.source}: no verification attitudes to certify")
    summary = {
        stage: {q: _stats([r[stage][q] for r in rows], q) for q in qs}
        for stage in ("before", "after")
    }
    verdict, reasons = dec.verdict, dec.reasons()
    if with_plateaus and inp.temperature is not None:
        verdict, reasons = over_plateaus(verdict, reasons, inp.temperature.decisions)
    return {
        "basis": inp.verified_on,
        "attitudes": rows,
        "summary": summary,
        "specification": {
            "model": str(spec.get("model", inp.meta["item"]["model"])),
            "source": str(spec.get("source", "probe model specification")),
            **{decision.SPEC_KEYS[q]: numbers.error(tol[q], decision.UNITS[q]) for q in qs},
        },
        "decision_rule": {"key": rule, "name": dec.rule_name, "text": dec.rule_text},
        "verdict": verdict,
        "reasons": reasons,
    }


def plateau_verdict_word(passed: bool | None) -> str:
    """PASS, FAIL or NOT VERIFIED for one plateau."""
    return NOT_VERIFIED if passed is None else "PASS" if passed else "FAIL"


def over_plateaus(verdict: str, reasons: list[str],
                     decisions: Sequence[PlateauDecision]) -> tuple[str, list[str]]:
    """The certificate's verdict over temperature: PASS only if every plateau passes."""
    out = list(reasons)
    for d in decisions:
        if d.passed:
            continue
        word = plateau_verdict_word(d.passed)
        why = f": {d.worst_finding}" if d.worst_finding else ""
        out.append(f"plateau {numbers.text(_temp(d.setpoint_c))} deg C ({d.role}, mean "
                   f"{numbers.text(_temp(d.mean_temp_c))} deg C): {word}{why}")
    return ("FAIL" if len(out) > len(reasons) else verdict), out


def _pick(meta: Mapping[str, Any], key: str, fields: Sequence[str]) -> dict[str, Any]:
    node = meta.get(key) or {}
    return {f: node[f] for f in fields if node.get(f) not in (None, "")}


def _num(x: Any, digits: int = 6) -> float | None:
    return None if x is None else numbers.significant(float(x), digits)


def build(inp: CertificateInputs, schema_version: int = SCHEMA_VERSION) -> dict[str, Any]:
    """The certificate content dict (JSON types only), without its content digest.

    ``schema_version`` 1 rebuilds a certificate as the code before the temperature model
    made it (no temperature section, the verdict of the attitudes alone, no
    field_variation), so that `verify` compares an old file with what it was issued as."""
    if schema_version not in SCHEMA_IDS:
        raise ReportInputError(f"{inp.source}: unknown certificate schema version "
                               f"{schema_version!r} (this magbench reads "
                               f"{', '.join(map(str, SCHEMA_IDS))})")
    meta = inp.meta
    check_meta(meta, inp.source)
    cond = meta["conditions"]
    temp = cond.get("temperature_c") or {}
    lf = cond["local_field"]
    tr = meta["traceability"]
    geo = tr["geomagnetic_model"]
    tt = tr["turntable"]
    results: dict[str, Any] = {"magnetometer": _triad(inp.magnetometer, "magnetometer")}
    if inp.accelerometer is not None:
        results["accelerometer"] = _triad(inp.accelerometer, "accelerometer")
    out = {
        "$schema": SCHEMA_IDS[schema_version],
        "schema_version": schema_version,
        "certificate": {
            "number": inp.number,
            "issued": inp.issued,
            "session": inp.session,
            "fit_revision": int(inp.revision),
            "replaces": list(inp.replaces),
        },
        "lab": _pick(meta, "lab", ("name", "address", "accreditation", "code")),
        "bench": _pick(meta, "bench", ("id", "location")),
        "customer": _pick(meta, "customer", ("name", "address", "order")),
        "item": _pick(meta, "item", ("model", "serial", "firmware", "description")),
        "procedure": _pick(meta, "procedure", ("name", "version", "sha256", "method")),
        "dates": _pick(meta, "dates", ("run_start", "run_end", "received")),
        "people": _pick(meta, "people", ("operator", "authoriser")),
        "conditions": {
            "temperature_c": {"min": _num(temp.get("min"), 4), "max": _num(temp.get("max"), 4)},
            "local_field": {
                "total_nt": _num(lf["total_nt"], 7),
                "dip_deg": numbers.angle(float(lf["dip_deg"])),
                "method": str(lf["method"]),
            },
            "gravity_m_s2": _num(cond.get("gravity_m_s2", 9.80665), 7),
        },
        "traceability": {
            "turntable": {
                **_pick(tr, "turntable", ("model", "serial", "calibration")),
                "axis_accuracy_deg": numbers.angle(float(tt["axis_accuracy_deg"])),
            },
            "field_reference": _pick(tr, "field_reference", ("description", "calibration")),
            "geomagnetic_model": {
                **_pick(tr, "geomagnetic_model", ("name", "version", "date")),
                "total_nt": _num(geo.get("total_nt"), 6),
                "dip_deg": None if geo.get("dip_deg") is None else numbers.angle(geo["dip_deg"]),
                "latitude_deg": _num(geo.get("latitude_deg"), 7),
                "longitude_deg": _num(geo.get("longitude_deg"), 7),
            },
        },
        "results": results,
        "fit": _fit(inp.fit),
        "verification": _verification(inp, with_plateaus=schema_version >= 2),
        "revisions": [_revision(r) for r in inp.revisions],
        "software": {"name": "magbench", "version": inp.software_version},
        "digests": {
            "algorithm": "sha256",
            "raw_data": str(inp.raw_data["sha256"]),
            "raw_data_method": str(inp.raw_data.get("method", "")),
            "attitudes": {
                str(k): {"sha256": str(v["sha256"]), "readings": [str(r) for r in v["readings"]]}
                for k, v in inp.raw_data.get("attitudes", {}).items()
            },
        },
    }
    if schema_version >= 2:
        # after "results", where a reader looks for the coefficients (the dict keeps order)
        items = list(out.items())
        at = [k for k, _ in items].index("fit")
        temperature = None if inp.temperature is None else _temperature(inp.temperature)
        out = dict([*items[:at], ("temperature", temperature), *items[at:]])
    if schema_version >= FIELD_VARIATION_VERSION and inp.field_variation is not None:
        # after the verification it qualifies
        items = list(out.items())
        at = [k for k, _ in items].index("revisions")
        section = _field_variation(inp.field_variation, inp)
        out = dict([*items[:at], ("field_variation", section), *items[at:]])
    return out


def _nt(x: float) -> float:
    """A field (variation) in nT as the certificate shows it (0.1 nT)."""
    return numbers.error(x, "nT")


def _field_variation(fv: FieldVariationInput, inp: CertificateInputs) -> dict[str, Any]:
    from dataclasses import replace

    undisturbed: dict[str, Any] | None = None
    if fv.undisturbed_checks is not None:
        v = _verification(replace(inp, checks=fv.undisturbed_checks, temperature=None),
                          with_plateaus=False)
        undisturbed = {"n_attitudes": len(v["attitudes"]), "summary": v["summary"],
                       "verdict": v["verdict"], "reasons": v["reasons"]}
    return {
        "reference_magnetometer": {
            "model": fv.model, "serial": fv.serial, "firmware": fv.firmware,
            "profile": fv.profile, "axes": [str(a) for a in fv.axes],
        },
        "field_model": {
            "choice": fv.choice, "text": fv.choice_text,
            "floated": [str(q) for q in fv.floated], "n_blocks": int(fv.n_blocks),
            "origin": fv.origin,
        },
        "clock": {"offset_s": numbers.exact(round(float(fv.clock_offset_s), 3)),
                  "source": fv.clock_source,
                  "frame_period_s": numbers.significant(float(fv.frame_period_s), 3)},
        "record": {"n_frames": int(fv.n_frames), "start": fv.start, "end": fv.end,
                   "n_readings_uncovered": int(fv.n_uncovered)},
        "range_nt": {"north": _nt(fv.range_ned_nt[0]), "east": _nt(fv.range_ned_nt[1]),
                     "down": _nt(fv.range_ned_nt[2]), "total": _nt(fv.total_range_nt)},
        "max_rate_nt_per_s": numbers.significant(float(fv.max_rate_nt_per_s), 3),
        "rate_limit_nt_per_s": numbers.significant(float(fv.rate_limit_nt_per_s), 6),
        "disturbed": {
            "n_readings": sum(int(d.n_readings) for d in fv.disturbed),
            "n_verification_readings": int(fv.n_disturbed_verify),
            "spans": [{"start": d.start, "end": d.end, "n_readings": int(d.n_readings),
                       "max_rate_nt_per_s": numbers.significant(float(d.max_rate_nt_per_s), 3)}
                      for d in fv.disturbed],
        },
        "undisturbed_verification": undisturbed,
        "undisturbed_note": fv.undisturbed_note,
    }


def _temp(x: float) -> float:
    """A temperature in deg C as a certificate shows it (0.01 deg C)."""
    return numbers.temperature(x)


def _params(ps: Sequence[ParameterValue]) -> list[dict[str, Any]]:
    out = []
    for p in ps:
        v, u = numbers.with_uncertainty(p.value, p.u_k2)
        out.append({"name": p.name, "value": v, "u_k2": u, "unit": p.unit})
    return out


def _thermal_triad(t: ThermalTriadInput) -> dict[str, Any]:
    names = [p.name for p in t.curve[0]] if t.curve else []
    return {
        "unit": t.unit,
        "raw_unit": t.raw_unit,
        "degrees": {g: int(d) for g, d in t.degrees.items()},
        # coefficients at coefficient resolution (they are applied, like M and o), U to two
        # significant digits
        "coefficients": [
            {"element": c.element, "power": int(c.power),
             "value": numbers.coefficient(c.value),
             "u_k2": numbers.significant(abs(c.u_k2), numbers.UNCERTAINTY_DIGITS)
             if c.u_k2 else 0.0,
             "unit": c.unit}
            for c in t.coefficients
        ],
        "selection": [{"degrees": {g: int(d) for g, d in deg.items()},
                       "bic": numbers.significant(bic, 7)} for deg, bic in t.selection],
        "curve": {
            "temp_c": [_temp(x) for x in t.curve_temps_c],
            "parameters": [
                {"name": n, "unit": t.curve[0][i].unit,
                 "value": [q["value"] for q in qs], "u_k2": [q["u_k2"] for q in qs]}
                for i, n in enumerate(names)
                for qs in [[_params([row[i]])[0] for row in t.curve]]
            ],
        },
    }


def _temperature(th: ThermalInput) -> dict[str, Any]:
    lo, hi = th.valid_c
    if th.choice not in CHOICE_TEXTS:
        raise ReportInputError(f"temperature model: unknown degree choice {th.choice!r}")
    return {
        "t_ref_c": _temp(th.t_ref_c),
        # the limits exactly as the calibration applies them (shortest repr of the double),
        # so the firmware's range check flags the same readings as `magbench correct`
        "valid_c": {"min": numbers.exact(lo), "max": numbers.exact(hi)},
        "degree_choice": {"key": th.choice, "text": CHOICE_TEXTS[th.choice]},
        "triads": {name: _thermal_triad(t) for name, t in th.triads.items()},
        "plateaus": [
            {"mean_c": _temp(p.mean_c), "min_c": _temp(p.min_c), "max_c": _temp(p.max_c),
             "n_readings": int(p.n_readings), "n_attitudes": int(p.n_attitudes),
             "residual_rms": {k: numbers.significant(v, 3) for k, v in p.residual_rms.items()},
             "alone": {k: _params(v) for k, v in p.alone.items()},
             "error": p.error}
            for p in th.plateaus
        ],
        "parameters_at": [
            {"temp_c": _temp(a.temp_c), "role": a.role, "in_range": bool(a.in_range),
             "triads": {k: _params(v) for k, v in a.triads.items()}}
            for a in th.parameters_at
        ],
        "decisions": [
            {"setpoint_c": _temp(d.setpoint_c), "mean_temp_c": _temp(d.mean_temp_c),
             "role": d.role, "n_attitudes": int(d.n_attitudes),
             "verdict": plateau_verdict_word(d.passed), "worst_finding": d.worst_finding,
             "checks": [
                 {"quantity": q, "max_abs": None if m is None else numbers.error(m, unit),
                  "limit": numbers.error(lim, unit), "unit": unit, "ok": bool(ok)}
                 for q, (m, lim, unit, ok) in d.checks.items()
             ]}
            for d in th.decisions
        ],
        "decision_rule": PLATEAU_RULE,
        **({"channel_lag": _channel_lag(th.channel_lag)} if th.channel_lag else {}),
    }


def _channel_lag(lag: ChannelLagInput) -> dict[str, Any]:
    """The channel lag as a certificate states it: 0.1 s, U (k=2) to two significant
    digits (None: the readings could not tell it), whether estimated or given."""
    u = lag.u_k2_s
    return {"tau_s": round(lag.tau_s, 1),
            "u_k2_s": (numbers.significant(u, numbers.UNCERTAINTY_DIGITS) if u > 0 else 0.0)
            if math.isfinite(u) else None,
            "estimated": bool(lag.estimated), "smooth_s": round(lag.smooth_s, 1)}


def _fit(f: FitInput) -> dict[str, Any]:
    bench = []
    for name, (value, u, unit, estimated) in f.bench.items():
        v, uu = numbers.with_uncertainty(value, u) if estimated else (
            numbers.coefficient(value), 0.0)
        bench.append({"name": name, "value": v, "u_k2": uu, "unit": unit,
                      "estimated": bool(estimated)})
    return {
        "free": list(f.free),
        "robust": f.robust,
        "n_readings": int(f.n_readings),
        "n_attitudes": int(f.n_attitudes),
        "bench": bench,
        "residuals": [
            {
                "id": int(r.id),
                "alpha_deg": numbers.angle(r.alpha_deg),
                "theta_deg": numbers.angle(r.theta_deg),
                "phi_deg": numbers.angle(r.phi_deg),
                "mag": numbers.significant(r.mag, 3),
                "acc": None if r.acc is None else numbers.significant(r.acc, 3),
            }
            for r in f.residuals
        ],
    }


def _revision(r: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"revision": int(r["revision"]), "created": str(r.get("created", ""))}
    out["note"] = str(r.get("note", ""))
    for k in ("mag_residual_rms", "acc_residual_rms"):
        if r.get(k) is not None:
            out[k] = numbers.significant(float(r[k]), 3)
    return out
