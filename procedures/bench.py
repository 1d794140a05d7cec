"""Bench files: which bench, where, what local field, which devices, what tolerances.

    [bench]      id, lab
    [location]   latitude_deg, longitude_deg, height_m
    [field]      source = "measured" (total_nt, dip_deg) | "igrf" | "wmm" (date); gravity_ms2
    [turntable]  profile (drivers profile name or file), speed_deg_s, accel_deg_s2,
                 axis_accuracy_deg (the table's stated accuracy per axis), ...
    [probe]      profile, port, min_c, max_c (the probe model's rated temperature range)
    [chamber]    profile (drivers chamber profile name or file), host, port, serial_port,
                 device_id (connection overrides), min_c, max_c (the rated range, inside
                 the profile's), ramp_c_per_min, probe_lag_s (for duration estimates)
    [tolerances] decision_rule = "guarded" (default, |e| + U <= T) | "simple" (|e| <= T)
    [tolerances.default], [tolerances."<probe model>"]
                 azimuth_deg, zenith_deg, toolface_deg, total_field_nt, dip_deg
    [certificate] template (a restyled typst template; relative to the bench file)
    [check_standard] serial (the reference probe the lab recalibrates to watch the bench)
    [reference]  profile (required: a drivers reference profile name, e.g. "refmag", or a
                 refmag profile file, relative to the bench file), port, axes (what the
                 reference's x, y, z point to, a right-handed set; default north, east,
                 down), optional, rate_limit_nt_per_s, field_limit_nt

A model field records the model, its version and the evaluation date with the session,
so a certificate can state the reference's traceability.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import asdict, dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from calibration.acceptance import DEFAULT_RULE, RULES, SPEC_KEYS
from calibration.limits import DIP_DEG, GRAVITY_MS2, TEMPERATURE_C, TOTAL_FIELD_NT
from calibration.reference import STANDARD_GRAVITY
from procedures.files import TomlDoc
from procedures.reference_setup import (
    AXIS_DIRECTIONS,
    DEFAULT_FIELD_LIMIT_NT,
    DEFAULT_RATE_LIMIT_NT_PER_S,
    NED_AXES,
    ReferenceSetup,
)


@dataclass(frozen=True)
class Location:
    """Bench location (geodetic)."""

    latitude_deg: float
    longitude_deg: float
    height_m: float


@dataclass(frozen=True)
class LocalField:
    """The reference field at the bench: measured, or from a named geomagnetic model."""

    source: str
    total_nt: float
    dip_deg: float
    declination_deg: float | None = None
    model: str | None = None
    model_version: str | None = None
    date: str | None = None
    gravity_ms2: float = STANDARD_GRAVITY


@dataclass(frozen=True)
class Tolerance:
    """Acceptance limits for one probe model (max abs error on the held-out attitudes)."""

    azimuth_deg: float = 0.3
    zenith_deg: float = 0.1
    toolface_deg: float = 0.1
    total_field_nt: float = 300.0
    dip_deg: float = 0.25


@dataclass(frozen=True)
class Kinematics:
    """Turntable axis kinematics for move-time estimates (same for every axis)."""

    speed_deg_s: float = 20.0
    accel_deg_s2: float = 40.0
    overhead_s: float = 0.2


@dataclass(frozen=True)
class Bench:
    """A validated bench description."""

    id: str
    lab: str
    location: Location
    field: LocalField
    kinematics: Kinematics
    turntable: dict[str, Any]
    probe: dict[str, Any]
    tolerances: dict[str, Tolerance] = dc_field(default_factory=dict)
    source: str = ""
    #: calibration.acceptance rule key; sessions recorded before it was stated: guarded.
    decision_rule: str = DEFAULT_RULE
    #: the turntable's stated axis accuracy (deg); None in sessions recorded before it
    #: was stated in the bench file (the certificate then takes the lab file's).
    axis_accuracy_deg: float | None = None
    #: certificate styling: {"template": absolute path} when the bench file names one.
    certificate: dict[str, Any] = dc_field(default_factory=dict)
    #: the thermal chamber ([chamber], CHAMBER_KEYS); empty on a bench without one.
    chamber: dict[str, Any] = dc_field(default_factory=dict)
    #: the serial of the bench's check standard ([check_standard] serial); None: not named.
    check_standard: str | None = None
    #: the reference magnetometer ([reference]); None on a bench without one.
    reference: ReferenceSetup | None = None

    def chamber_range(self) -> tuple[float, float] | None:
        """The chamber's rated range stated in the bench file (deg C), if stated."""
        return _range(self.chamber)

    def probe_range(self) -> tuple[float, float] | None:
        """The probe model's rated temperature range (deg C), if stated."""
        return _range(self.probe)

    def tolerance_for(self, probe_model: str) -> Tolerance:
        """The tolerances for a probe model (its own table, else `default`)."""
        return self.tolerances.get(probe_model) or self.tolerances.get("default") or Tolerance()

    def to_dict(self) -> dict[str, Any]:
        """A plain dict, as stored with a session (a bench without a chamber stores what it
        always has, so its bench digest is unchanged)."""
        d = asdict(self)
        if not d["chamber"]:
            del d["chamber"]
        if d["check_standard"] is None:  # likewise: older benches keep their digest
            del d["check_standard"]
        if self.reference is None:
            del d["reference"]
        else:
            d["reference"] = self.reference.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Bench:
        """The inverse of to_dict (for a stored session's bench)."""
        return cls(
            id=d["id"], lab=d["lab"], location=Location(**d["location"]),
            field=LocalField(**d["field"]), kinematics=Kinematics(**d["kinematics"]),
            turntable=dict(d["turntable"]), probe=dict(d["probe"]),
            tolerances={k: Tolerance(**v) for k, v in d["tolerances"].items()},
            source=d.get("source", ""),
            decision_rule=d.get("decision_rule", DEFAULT_RULE),
            axis_accuracy_deg=d.get("axis_accuracy_deg"),
            certificate=dict(d.get("certificate") or {}),
            chamber=dict(d.get("chamber") or {}),
            check_standard=d.get("check_standard"),
            reference=(ReferenceSetup.from_dict(d["reference"]) if d.get("reference")
                       else None),
        )

    def tolerance_limits(self, probe_model: str) -> dict[str, float]:
        """The tolerances for a probe model keyed by calibration.acceptance quantity."""
        t = self.tolerance_for(probe_model)
        return {q: float(getattr(t, key)) for q, key in SPEC_KEYS.items()}


def _range(table: dict[str, Any]) -> tuple[float, float] | None:
    if "min_c" in table and "max_c" in table:
        return (float(table["min_c"]), float(table["max_c"]))
    return None


def model_field(source: str, loc: Location, date: dt.date) -> LocalField:
    """T, dip and declination from IGRF (ppigrf) or WMM (pygeomag) at the bench."""
    if source == "igrf":
        import ppigrf

        be, bn, bu = ppigrf.igrf(loc.longitude_deg, loc.latitude_deg, loc.height_m / 1000.0,
                                 dt.datetime(date.year, date.month, date.day))
        e, n, u = float(be.ravel()[0]), float(bn.ravel()[0]), float(bu.ravel()[0])
        h = math.hypot(e, n)
        return LocalField(
            "igrf", math.sqrt(h * h + u * u), math.degrees(math.atan2(-u, h)),
            math.degrees(math.atan2(e, n)), "IGRF-14", f"ppigrf {_version('ppigrf')}",
            date.isoformat(),
        )
    from pygeomag import GeoMag

    gm = GeoMag()
    year = date.year + (date.timetuple().tm_yday - 1) / (366 if _leap(date.year) else 365)
    r = gm.calculate(glat=loc.latitude_deg, glon=loc.longitude_deg, alt=loc.height_m / 1000.0,
                     time=year)
    return LocalField("wmm", float(r.f), float(r.i), float(r.d), str(gm.model),
                      f"pygeomag {_version('pygeomag')}, released {gm.release_date}",
                      date.isoformat())


def _leap(y: int) -> bool:
    return y % 4 == 0 and (y % 100 != 0 or y % 400 == 0)


def _version(dist: str) -> str:
    from importlib.metadata import version

    try:
        return version(dist)
    except Exception:  # a vendored copy without metadata
        return "unknown"


#: What a bench's [turntable] may state: the profile, the kinematics for time estimates,
#: the stated accuracy and the connection overrides (procedures.api applies them).
TURNTABLE_KEYS = frozenset({"profile", "speed_deg_s", "accel_deg_s2", "overhead_s",
                            "axis_accuracy_deg", "host", "port", "serial_port", "device_id"})
#: What a bench's [probe] may state: the profile and the serial port override.
PROBE_KEYS = frozenset({"profile", "port", "min_c", "max_c"})
#: What a bench's [chamber] may state: the profile, connection overrides, the rated range
#: and the figures duration estimates use.
CHAMBER_KEYS = frozenset({"profile", "host", "port", "serial_port", "device_id", "min_c",
                          "max_c", "ramp_c_per_min", "probe_lag_s"})
#: A chamber's ramp and the probe core's lag, for estimates when the bench does not say
#: (the reference chamber's ramp register default; its simulator's probe lag).
DEFAULT_RAMP_C_PER_MIN = 1.0
DEFAULT_PROBE_LAG_S = 600.0
#: Bounds of the kinematics used for time estimates (a real table is far below them).
MAX_SPEED_DEG_S = 1000.0
MAX_ACCEL_DEG_S2 = 100_000.0
#: Tolerances past these would pass any unit (commercial probes quote 0.1 to 1 deg and
#: field QC 300 nT, DOMAIN.md).
MAX_TOLERANCE_DEG = 10.0
MAX_TOLERANCE_NT = 10_000.0
#: What a bench's [reference] may state (procedures.reference_setup.ReferenceSetup).
REFERENCE_KEYS = frozenset({"profile", "port", "axes", "optional", "rate_limit_nt_per_s",
                            "field_limit_nt"})
#: Bounds of the reference's limits: a field changing faster than 1000 nT/s is no
#: geomagnetic variation to correct (a storm's is a few nT/s), and a disagreement of
#: 100000 nT with the stated field is more than the Earth's whole field.
MAX_RATE_LIMIT_NT_PER_S = 1000.0
MAX_FIELD_LIMIT_NT = 100_000.0

_TOL_KEYS = set(SPEC_KEYS.values())


def parse_bench(text: str, source: str | Path) -> Bench:
    """Validate bench text; every error names the file and the key's line."""
    doc = TomlDoc.load(source, text)
    doc.known((), {"bench", "location", "field", "turntable", "probe", "tolerances",
                   "certificate", "chamber", "check_standard", "reference"})
    doc.known(("bench",), {"id", "lab"})
    bench_id = doc.identifier(("bench", "id"))
    lab = doc.string(("bench", "lab"))
    doc.known(("location",), {"latitude_deg", "longitude_deg", "height_m"})
    loc = Location(
        doc.number(("location", "latitude_deg"), min=-90, max=90, what="a latitude in degrees"),
        doc.number(("location", "longitude_deg"), min=-180, max=180,
                   what="a longitude in degrees"),
        doc.number(("location", "height_m"), 0.0, min=-500, max=10000, what="a height in m"),
    )
    doc.known(("field",), {"source", "total_nt", "dip_deg", "declination_deg", "date",
                           "gravity_ms2"})
    src = doc.string(("field", "source"), choices=("measured", "igrf", "wmm"))
    gravity = doc.quantity(("field", "gravity_ms2"), GRAVITY_MS2, STANDARD_GRAVITY)
    if src == "measured":
        lf = LocalField(
            "measured",
            doc.quantity(("field", "total_nt"), TOTAL_FIELD_NT),
            doc.quantity(("field", "dip_deg"), DIP_DEG),
            doc.number(("field", "declination_deg"), 0.0, min=-180, max=180,
                       what="a declination in degrees")
            if doc.has(("field", "declination_deg")) else None,
            gravity_ms2=gravity,
        )
    else:
        for k in ("total_nt", "dip_deg"):
            doc.check(("field", k), not doc.has(("field", k)),
                      f"not used with source = {src!r} (the model gives it); remove it or "
                      f"use source = \"measured\"")
        raw = doc.node(("field", "date")) if doc.has(("field", "date")) else None
        if raw is None:
            date = dt.date.today()
        elif isinstance(raw, dt.date) and not isinstance(raw, dt.datetime):
            date = raw
        else:
            raise doc.error(("field", "date"), f"expected a date like 2026-12-13, got {raw!r}")
        lo, hi = (1900, 2030) if src == "igrf" else (2010, 2030)
        doc.check(("field", "date"), lo <= date.year < hi,
                  f"{src.upper()} covers {lo} to {hi}, got {date.isoformat()}")
        m = model_field(src, loc, date)
        for rng, value in ((TOTAL_FIELD_NT, m.total_nt), (DIP_DEG, m.dip_deg)):
            # IGRF (ppigrf) gives NaN at a geographic pole; near the magnetic poles the dip
            # is steeper than any fit can use.
            doc.check(("field", "source"), rng.contains(value),
                      f"{src.upper()} gives {rng.what} of {value:g} {rng.unit} at latitude "
                      f"{loc.latitude_deg:g}, longitude {loc.longitude_deg:g} on "
                      f"{date.isoformat()}; expected {rng.expected()} (state the measured "
                      "field with source = \"measured\")")
        lf = LocalField(m.source, m.total_nt, m.dip_deg, m.declination_deg, m.model,
                        m.model_version, m.date, gravity)

    tt = doc.table(("turntable",), required=False)
    doc.known(("turntable",), TURNTABLE_KEYS)
    kin = Kinematics(
        doc.number(("turntable", "speed_deg_s"), 20.0, min=1e-3, max=MAX_SPEED_DEG_S,
                   what="a speed in deg/s"),
        doc.number(("turntable", "accel_deg_s2"), 40.0, min=1e-3, max=MAX_ACCEL_DEG_S2,
                   what="an acceleration in deg/s^2"),
        doc.number(("turntable", "overhead_s"), 0.2, min=0, max=60, what="seconds"),
    )
    for key in ("profile", "host", "serial_port"):
        if key in tt:
            doc.string(("turntable", key))
    if "port" in tt:
        doc.integer(("turntable", "port"), min=1, max=65535)
    if "device_id" in tt:
        doc.integer(("turntable", "device_id"), min=0, max=247)  # a Modbus unit id
    accuracy = (doc.number(("turntable", "axis_accuracy_deg"), positive=True, min=0, max=1,
                           what="the turntable's axis accuracy in degrees")
                if doc.has(("turntable", "axis_accuracy_deg")) else None)
    probe = doc.table(("probe",), required=False)
    doc.known(("probe",), PROBE_KEYS)
    for key in ("profile", "port"):
        if key in probe:
            doc.string(("probe", key))
    probe = {**probe, **_rated(doc, ("probe",), "the probe model's rated")}
    chamber = _chamber(doc)

    rule = doc.string(("tolerances", "decision_rule"), DEFAULT_RULE, choices=RULES)
    if rule == "guarded" and accuracy is None:
        where = ("tolerances", "decision_rule") if doc.has(("tolerances", "decision_rule")) \
            else ("turntable",) if doc.has(("turntable",)) else ()
        raise doc.error(where, "the guarded decision rule (the default) needs the turntable's "
                        "accuracy: add [turntable] axis_accuracy_deg = ... (degrees), or state "
                        "[tolerances] decision_rule = \"simple\"")
    doc.known(("certificate",), {"template"})
    cert: dict[str, Any] = {}
    if doc.has(("certificate", "template")):
        tpl = Path(doc.string(("certificate", "template")))
        if not tpl.is_absolute() and not str(source).startswith("<"):
            tpl = Path(source).resolve().parent / tpl
        doc.check(("certificate", "template"), tpl.is_file(),
                  f"no template file {str(tpl)!r}")
        cert["template"] = str(tpl)

    doc.known(("check_standard",), {"serial"})
    check_standard = (doc.identifier(("check_standard", "serial"))
                      if doc.has(("check_standard",)) else None)
    reference = _reference(doc, source)

    tolerances: dict[str, Tolerance] = {}
    for model in doc.table(("tolerances",), required=False):
        if model == "decision_rule":
            continue
        p = ("tolerances", model)
        doc.table(p)
        doc.known(p, _TOL_KEYS)
        d = Tolerance()
        tolerances[model] = Tolerance(**{
            k: doc.number((*p, k), getattr(d, k), positive=True, min=0,
                          max=MAX_TOLERANCE_NT if k.endswith("_nt") else MAX_TOLERANCE_DEG,
                          what="a tolerance in nT" if k.endswith("_nt")
                          else "a tolerance in degrees")
            for k in sorted(_TOL_KEYS)
        })
    return Bench(bench_id, lab, loc, lf, kin, dict(tt), dict(probe), tolerances, str(source),
                 rule, accuracy, cert, chamber, check_standard, reference)


def _rated(doc: TomlDoc, path: tuple[str, ...], whose: str) -> dict[str, float]:
    """`min_c` and `max_c` of a table (both or neither), inside TEMPERATURE_C, min < max."""
    has = [doc.has((*path, k)) for k in ("min_c", "max_c")]
    if not any(has):
        return {}
    missing = "max_c" if has[0] else "min_c"
    doc.check((*path, "min_c" if has[0] else "max_c"), all(has),
              f"{whose} range needs both min_c and max_c; add {missing}")
    lo = doc.quantity((*path, "min_c"), TEMPERATURE_C)
    hi = doc.quantity((*path, "max_c"), TEMPERATURE_C)
    doc.check((*path, "max_c"), hi > lo, f"expected max_c above min_c ({lo:g} deg C), "
              f"got {hi:g}")
    return {"min_c": lo, "max_c": hi}


def _chamber(doc: TomlDoc) -> dict[str, Any]:
    """The [chamber] table, checked (empty when the bench has no chamber)."""
    table = doc.table(("chamber",), required=False)
    doc.known(("chamber",), CHAMBER_KEYS)
    if not doc.has(("chamber",)):
        return {}
    for key in ("profile", "host", "serial_port"):
        if key in table:
            doc.string(("chamber", key))
    if "port" in table:
        doc.integer(("chamber", "port"), min=1, max=65535)
    if "device_id" in table:
        doc.integer(("chamber", "device_id"), min=0, max=247)  # a Modbus unit id
    out: dict[str, Any] = {k: table[k] for k in ("profile", "host", "port", "serial_port",
                                                 "device_id") if k in table}
    out.update(_rated(doc, ("chamber",), "the chamber's rated"))
    out["ramp_c_per_min"] = doc.number(("chamber", "ramp_c_per_min"), DEFAULT_RAMP_C_PER_MIN,
                                       positive=True, min=0, max=100,
                                       what="a ramp in deg C per minute")
    out["probe_lag_s"] = doc.number(("chamber", "probe_lag_s"), DEFAULT_PROBE_LAG_S, min=0,
                                    max=12 * 3600, what="a lag in seconds")
    return out


def _reference(doc: TomlDoc, source: str | Path) -> ReferenceSetup | None:
    """The [reference] table as a ReferenceSetup (None when the bench has none)."""
    doc.table(("reference",), required=False)
    doc.known(("reference",), REFERENCE_KEYS)
    if not doc.has(("reference",)):
        return None
    where = ("reference", "profile")
    doc.check(where, doc.has(where), "missing; expected a reference magnetometer profile "
              "(a reference profile name such as \"refmag\", or a profile file)")
    profile = _refmag_profile(doc, doc.string(where), source)
    port = doc.string(("reference", "port")) if doc.has(("reference", "port")) else None
    optional = False
    if doc.has(("reference", "optional")):
        optional = doc.node(("reference", "optional"))
        doc.check(("reference", "optional"), isinstance(optional, bool),
                  f"expected true or false, got {optional!r}")
    return ReferenceSetup(
        profile=profile, port=port, axes=_reference_axes(doc), optional=optional,
        rate_limit_nt_per_s=doc.number(
            ("reference", "rate_limit_nt_per_s"), DEFAULT_RATE_LIMIT_NT_PER_S, positive=True,
            min=0, max=MAX_RATE_LIMIT_NT_PER_S, what="a rate of change in nT/s"),
        field_limit_nt=doc.number(
            ("reference", "field_limit_nt"), DEFAULT_FIELD_LIMIT_NT, positive=True, min=0,
            max=MAX_FIELD_LIMIT_NT, what="a field difference in nT"),
    )


def _refmag_profile(doc: TomlDoc, value: str, source: str | Path) -> str:
    """A [reference] profile as stored: a file (next to the bench file, or as given) as
    its absolute path, else the name of a reference profile; either way one that loads as
    a reference magnetometer profile (the order of procedures.api.profile_path)."""
    from drivers.errors import ProfileError
    from drivers.profiles import REFERENCE_PROFILES, load_refmag_profile, reference_profile

    where = ("reference", "profile")
    p = Path(value)
    cands = [] if p.is_absolute() or str(source).startswith("<") else \
        [Path(source).resolve().parent / p]
    found = next((c for c in [*cands, p] if c.is_file()), None)
    if found is not None:
        stored, path = str(found.resolve()), found.resolve()
    elif value in REFERENCE_PROFILES:
        stored, path = value, reference_profile(value)
    else:
        raise doc.error(where, f"no profile file {value!r} and no reference profile of that "
                        f"name (expected a file or one of {', '.join(REFERENCE_PROFILES)})")
    try:
        load_refmag_profile(path)
    except ProfileError as exc:
        raise doc.error(where, f"not a usable reference magnetometer profile: {exc}") from None
    return stored


def _reference_axes(doc: TomlDoc) -> tuple[str, str, str]:
    """[reference] axes: three direction names (AXIS_DIRECTIONS) along three different
    axes, a right-handed set (a left-handed one would mirror the variation)."""
    where = ("reference", "axes")
    if not doc.has(where):
        return NED_AXES
    axes = doc.node(where)
    names = ", ".join(AXIS_DIRECTIONS)
    doc.check(where, isinstance(axes, list) and len(axes) == 3
              and all(isinstance(a, str) and a in AXIS_DIRECTIONS for a in axes),
              f"expected 3 direction names for the reference's x, y, z (each one of {names}), "
              f"got {axes!r}")
    m = np.array([AXIS_DIRECTIONS[a] for a in axes], dtype=float)
    doc.check(where, bool(np.all(np.abs(m).sum(axis=0) == 1.0)),
              f"expected 3 directions along 3 different axes (one of north/south, one of "
              f"east/west, one of down/up), got {axes!r}")
    doc.check(where, float(np.linalg.det(m)) > 0.0,
              f"{axes!r} is a left-handed set; a magnetometer's axes are right-handed "
              "(e.g. [\"north\", \"east\", \"down\"] or [\"east\", \"north\", \"up\"]): "
              "swap two axes or turn one round")
    return (str(axes[0]), str(axes[1]), str(axes[2]))


def load_bench(path: str | Path) -> Bench:
    """Read and validate a bench file."""
    doc = TomlDoc.load(path)
    return parse_bench(doc.text, path)


SIM_BENCH_TOML = """\
# The built-in simulated bench used by `magbench run --sim` without --bench.
[bench]
id = "SIM-1"
lab = "magbench simulated laboratory"

[location]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150

[field]
source = "measured"
total_nt = 50000.0
dip_deg = 70.0

[turntable]
# The simulated table runs 10x its reference profile (20 deg/s, 60 deg/s^2; the
# acceleration scales with the square): 200 deg/s, 6000 deg/s^2, so simulated runs stay short.
speed_deg_s = 200.0
accel_deg_s2 = 6000.0
overhead_s = 0.1
axis_accuracy_deg = 0.01  # the simulated table's stated accuracy (guarded rule's U)

[tolerances]
decision_rule = "guarded"

[tolerances.default]
azimuth_deg = 0.3
zenith_deg = 0.1
toolface_deg = 0.1
total_field_nt = 300
dip_deg = 0.25
"""


#: What the simulated bench adds for a thermal procedure: the simulated chamber (the
#: reference profile, -40 to 180 deg C) and a downhole probe rated to 175 deg C.
SIM_CHAMBER_TOML = """
[chamber]
min_c = -40.0
max_c = 180.0
ramp_c_per_min = 1.0   # the reference chamber's default ramp
probe_lag_s = 600.0    # the simulated probe's core lag behind the air

[probe]
min_c = -20.0
max_c = 175.0
"""


#: What the simulated bench adds with a reference magnetometer: the reference profile's
#: fluxgate, mounted east-north-up (so the rotation to NED is exercised); its simulator
#: is started by procedures.simbench and reached at its pty, whatever `port` says.
SIM_REFERENCE_TOML = """
[reference]
profile = "refmag"
axes = ["east", "north", "up"]
"""


def sim_bench(thermal: bool = False, reference: bool = False) -> Bench:
    """The built-in simulated bench (with its chamber when `thermal`, with a reference
    magnetometer when `reference`)."""
    text = SIM_BENCH_TOML + (SIM_CHAMBER_TOML if thermal else "") + \
        (SIM_REFERENCE_TOML if reference else "")
    parts = [w for w, on in (("chamber", thermal), ("reference magnetometer", reference)) if on]
    return parse_bench(text, "<built-in simulated bench"
                       + (" with " + " and ".join(parts) if parts else "") + ">")
