"""The certificate's content as plain, versioned data (``certificate-v1``).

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

SCHEMA_ID = "https://magbench.example/schema/certificate-v1.json"
SCHEMA_VERSION = 1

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


def _verification(inp: CertificateInputs) -> dict[str, Any]:
    spec = inp.meta["specification"]
    qs = decision.QUANTITIES
    tol = {q: float(spec[decision.SPEC_KEYS[q]]) for q in qs}
    acc = float(inp.meta["traceability"]["turntable"]["axis_accuracy_deg"])
    rows: list[dict[str, Any]] = []
    raw_rows: list[dict[str, Any]] = []

    def err(x: float | None, q: str) -> float | None:
        if x is None or not math.isfinite(x):
            return None
        return _wrap180(x) if q in decision.ANGLES else float(x)

    for c in inp.checks:
        before = {q: err(c.before.get(q), q) for q in qs}
        after = {q: err(c.after.get(q), q) for q in qs}
        u = {
            q: (decision.expanded_uncertainty(acc if q in decision.ANGLES else 0.0,
                                              c.scatter.get(q))
                if after[q] is not None else None)
            for q in qs
        }
        # The rule is applied to the rounded numbers the certificate shows, so a reader can
        # redo every decision from the printed table.
        row = {
            "id": int(c.id),
            "alpha_deg": numbers.angle(c.alpha_deg),
            "theta_deg": numbers.angle(c.theta_deg),
            "phi_deg": numbers.angle(c.phi_deg),
            "before": {q: _opt(before[q], q) for q in qs},
            "after": {q: _opt(after[q], q) for q in qs},
            "u_k2": {q: _opt(u[q], q) for q in qs},
        }
        rows.append(row)
        raw_rows.append(row)
    found = decision.findings(raw_rows, tol)
    failing = {(f.attitude, f.quantity) for f in found}
    for row in rows:
        row["pass"] = not any((row["id"], q) in failing for q in qs)
    if not rows:
        raise ReportInputError(f"{inp.source}: no verification attitudes to certify")
    summary = {
        stage: {q: _stats([r[stage][q] for r in rows], q) for q in qs}
        for stage in ("before", "after")
    }
    return {
        "basis": inp.verified_on,
        "attitudes": rows,
        "summary": summary,
        "specification": {
            "model": str(spec.get("model", inp.meta["item"]["model"])),
            "source": str(spec.get("source", "probe model specification")),
            **{decision.SPEC_KEYS[q]: numbers.error(tol[q], decision.UNITS[q]) for q in qs},
        },
        "decision_rule": {"name": decision.RULE_NAME, "text": decision.RULE_TEXT},
        "verdict": "PASS" if not found else "FAIL",
        "reasons": decision.reasons(found),
    }


def _pick(meta: Mapping[str, Any], key: str, fields: Sequence[str]) -> dict[str, Any]:
    node = meta.get(key) or {}
    return {f: node[f] for f in fields if node.get(f) not in (None, "")}


def _num(x: Any, digits: int = 6) -> float | None:
    return None if x is None else numbers.significant(float(x), digits)


def build(inp: CertificateInputs) -> dict[str, Any]:
    """The certificate content dict (JSON types only), without its content digest."""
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
    return {
        "$schema": SCHEMA_ID,
        "schema_version": SCHEMA_VERSION,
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
        "verification": _verification(inp),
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
