"""Procedure files: which attitudes, how to settle, how much to acquire, in what order.

A procedure is TOML (format 1):

    [procedure]   name, title
    [settle]      dwell_s, window, mag_spread_nt, acc_spread_ms2, timeout_s
    [acquisition] readings = N  or  seconds = S; rate_hz
    [ordering]    mode = "optimised" | "as-written"
    [[attitudes]] alpha, theta, phi (deg), role = "fit" | "verify", key, reversal
    [[grids]]     alpha, theta, phi as lists or {start, stop, step}; role, reversal

`reversal` lists the partners added to each attitude: "azimuth" (alpha + 180) and
"zenith" (180 - theta, phi + 180); both together give the four-attitude reversal set
that separates offsets, alpha0 and misalignment. Attitudes with role "verify" are held
out of the fit and used only to verify it.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.kinematics import dcm
from calibration.limits import GRAVITY_MS2, TOTAL_FIELD_NT
from procedures.errors import ProceduresInputError
from procedures.files import KeyPath, TomlDoc, dotted, line_of

BUILTIN_DIR = Path(__file__).with_name("builtin")
ROLES = ("fit", "verify")
REVERSALS = ("azimuth", "zenith")
#: Attitudes in one procedure: 12 to 72 in practice (DOMAIN.md). Ordering is quadratic in
#: memory and worse in time (500 take about 7 s to order, 1000 about 35 s); beyond this a
#: file is a mistake (a grid step typed in the wrong unit), refused before it is built.
MAX_ATTITUDES = 500
#: Longest wait a procedure may ask for at one attitude (a settle timeout, a dwell, an
#: acquisition): an hour; beyond it a run would seem to hang at its first attitude.
MAX_WAIT_S = 3600.0
#: Most readings per attitude (an hour at the probe's 1000 Hz ceiling is 3.6e6; more than
#: 1e5 is a typing mistake) and in a stability window.
MAX_READINGS = 100_000
MAX_WINDOW = 10_000


@dataclass(frozen=True)
class Attitude:
    """One commanded attitude (degrees) with a key unique in its procedure."""

    key: str
    alpha_deg: float
    theta_deg: float
    phi_deg: float
    role: str = "fit"

    @property
    def angles(self) -> tuple[float, float, float]:
        """(alpha, theta, phi) in degrees."""
        return (self.alpha_deg, self.theta_deg, self.phi_deg)


@dataclass(frozen=True)
class SettleRule:
    """In position, then a dwell, then stable: spread of the last N readings under limits."""

    dwell_s: float = 0.3
    window: int = 10
    mag_spread_nt: float = 100.0
    acc_spread_ms2: float = 0.05
    timeout_s: float = 10.0


@dataclass(frozen=True)
class Acquisition:
    """How much to record per attitude: a number of readings or a duration."""

    rate_hz: float = 50.0
    readings: int | None = 50
    seconds: float | None = None

    def duration_s(self) -> float:
        """The expected acquisition time per attitude."""
        if self.seconds is not None:
            return self.seconds
        return (self.readings or 0) / self.rate_hz


@dataclass(frozen=True)
class Procedure:
    """A validated procedure with the exact text it came from."""

    name: str
    title: str
    attitudes: tuple[Attitude, ...]
    settle: SettleRule
    acquisition: Acquisition
    ordering: str
    text: str
    source: str

    @property
    def sha256(self) -> str:
        """SHA-256 of the procedure text, as stored with a session."""
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    @property
    def fit_attitudes(self) -> tuple[Attitude, ...]:
        """The attitudes the fit uses."""
        return tuple(a for a in self.attitudes if a.role == "fit")

    @property
    def verify_attitudes(self) -> tuple[Attitude, ...]:
        """The held-out attitudes used only for verification."""
        return tuple(a for a in self.attitudes if a.role == "verify")


def _norm360(x: float) -> float:
    v = x % 360.0
    return 0.0 if abs(v - 360.0) < 1e-9 else v


def _partners(a: Attitude, kinds: tuple[str, ...]) -> list[Attitude]:
    """An attitude and its reversal partners (closed under the requested reversals)."""
    out = [a]
    if "azimuth" in kinds:
        out += [Attitude(x.key + "~az", _norm360(x.alpha_deg + 180), x.theta_deg, x.phi_deg,
                         x.role) for x in list(out)]
    if "zenith" in kinds:
        out += [Attitude(x.key + "~zen", x.alpha_deg, 180.0 - x.theta_deg,
                         _norm360(x.phi_deg + 180), x.role) for x in list(out)]
    return out


def _angle_values(doc: TomlDoc, path: KeyPath, lo: float, hi: float) -> list[float]:
    """A grid axis: a number, a list of numbers, or {start, stop, step} (stop excluded)."""
    if not doc.has(path):
        raise doc.error(path, "missing; expected a list of angles in degrees")
    v = doc.node(path)
    if isinstance(v, dict):
        doc.known(path, {"start", "stop", "step"})
        start = doc.number((*path, "start"), min=lo, max=hi, what="an angle in degrees")
        stop = doc.number((*path, "stop"), min=lo, max=hi, what="an angle in degrees")
        step = doc.number((*path, "step"), positive=True)
        doc.check(path, stop > start, f"expected stop > start, got {start:g}..{stop:g}")
        n = int((stop - start) / step + 1e-9)
        doc.check(path, n <= MAX_ATTITUDES,
                  f"a grid axis of {n} values from {start:g} to {stop:g} by {step:g}; a "
                  f"procedure holds at most {MAX_ATTITUDES} attitudes")
        vals = [start + i * step for i in range(n + 1) if start + i * step < stop - 1e-9]
        return vals
    if isinstance(v, list):
        doc.check(path, len(v) > 0, "expected at least one angle")
        return [doc.number((*path, i), min=lo, max=hi, what="an angle in degrees")
                for i in range(len(v))]
    return [doc.number(path, min=lo, max=hi, what="an angle in degrees")]


def _reversal(doc: TomlDoc, path: KeyPath) -> tuple[str, ...]:
    if not doc.has(path):
        return ()
    v = doc.node(path)
    if isinstance(v, bool):
        return REVERSALS if v else ()
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or any(x not in REVERSALS for x in v):
        raise doc.error(path, f"expected true, false or a list of {', '.join(REVERSALS)}, "
                        f"got {v!r}")
    return tuple(v)


def _check_size(doc: TomlDoc, where: KeyPath, n: int) -> None:
    doc.check(where, n <= MAX_ATTITUDES,
              f"{n} attitudes so far; a procedure holds at most {MAX_ATTITUDES} (ordering a "
              "run grows with the square of its attitudes)")


def _same_place(a: Attitude) -> tuple[float, ...]:
    """Where the case points, whatever the angles say: at theta 0 or 180 only alpha +- phi
    counts, so compare the rotation matrix (to 1e-6) rather than the angles."""
    m = dcm(*np.radians(a.angles))
    return tuple(float(x) + 0.0 for x in np.round(m, 6).ravel())  # + 0.0: no -0.0


def _check_duplicates(doc: TomlDoc, attitudes: list[tuple[Attitude, KeyPath]]) -> None:
    """Refuse the same commanded angles twice, and a verify attitude at a fit attitude's
    place (it would not be held out of the fit)."""
    angles: dict[tuple[float, ...], tuple[Attitude, KeyPath]] = {}
    fit_places: dict[tuple[float, ...], tuple[Attitude, KeyPath]] = {}
    for att, where in attitudes:
        if att.role == "fit":
            fit_places.setdefault(_same_place(att), (att, where))
    for att, where in attitudes:
        shown = f"(alpha {att.alpha_deg:g}, theta {att.theta_deg:g}, phi {att.phi_deg:g})"
        if att.role == "verify" and _same_place(att) in fit_places:
            first, first_where = fit_places[_same_place(att)]
            raise doc.error(where, f"verify attitude {att.key!r} {shown} is where fit "
                            f"attitude {first.key!r} is ({dotted(first_where)}, line "
                            f"{line_of(doc.text, first_where)}): it would not be held out "
                            "of the fit")
        key = tuple(round(x, 6) + 0.0 for x in att.angles)
        if key in angles:
            first, first_where = angles[key]
            raise doc.error(where, f"attitude {att.key!r} {shown} is the same attitude as "
                            f"{first.key!r} ({dotted(first_where)}, line "
                            f"{line_of(doc.text, first_where)}); each attitude once")
        angles[key] = (att, where)


_DEG = "an angle in degrees"
_TOP = {"procedure", "settle", "acquisition", "ordering", "attitudes", "grids"}


def parse_procedure(text: str, source: str | Path) -> Procedure:
    """Validate procedure text; every error names the source file and the key's line."""
    doc = TomlDoc.load(source, text)
    doc.known((), _TOP)
    doc.known(("procedure",), {"name", "title", "format"})
    name = doc.identifier(("procedure", "name"))
    title = doc.string(("procedure", "title"), name)
    fmt = doc.integer(("procedure", "format"), 1)
    doc.check(("procedure", "format"), fmt == 1, f"expected format 1, got {fmt}")

    doc.known(("settle",), {"dwell_s", "window", "mag_spread_nt", "acc_spread_ms2", "timeout_s"})
    d = SettleRule()
    settle = SettleRule(
        dwell_s=doc.number(("settle", "dwell_s"), d.dwell_s, min=0, max=MAX_WAIT_S,
                           what="a dwell in seconds"),
        window=doc.integer(("settle", "window"), d.window, min=2, max=MAX_WINDOW),
        # A spread wider than the whole field (or twice g) would call anything stable.
        mag_spread_nt=doc.number(("settle", "mag_spread_nt"), d.mag_spread_nt, positive=True,
                                 min=0, max=TOTAL_FIELD_NT.hi, what="a spread in nT"),
        acc_spread_ms2=doc.number(("settle", "acc_spread_ms2"), d.acc_spread_ms2,
                                  positive=True, min=0, max=2 * GRAVITY_MS2.hi,
                                  what="a spread in m/s^2"),
        timeout_s=doc.number(("settle", "timeout_s"), d.timeout_s, positive=True, min=0,
                             max=MAX_WAIT_S, what="a timeout in seconds"),
    )

    doc.known(("acquisition",), {"readings", "seconds", "rate_hz"})
    rate = doc.number(("acquisition", "rate_hz"), 50.0, min=1, max=1000, what="a rate in Hz")
    has_n = doc.has(("acquisition", "readings"))
    has_s = doc.has(("acquisition", "seconds"))
    doc.check(("acquisition", "seconds"), not (has_n and has_s),
              "give either readings or seconds, not both")
    if has_s:
        acq = Acquisition(rate, None, doc.number(("acquisition", "seconds"), positive=True,
                                                 min=0, max=MAX_WAIT_S,
                                                 what="a duration in seconds"))
    else:
        acq = Acquisition(rate, doc.integer(("acquisition", "readings"), 50, min=1,
                                            max=MAX_READINGS), None)

    doc.known(("ordering",), {"mode"})
    ordering = doc.string(("ordering", "mode"), "optimised", choices=("optimised", "as-written"))

    attitudes: list[tuple[Attitude, KeyPath]] = []
    listed = doc.node(("attitudes",)) if doc.has(("attitudes",)) else []
    if not isinstance(listed, list):
        raise doc.error(("attitudes",), "expected an array of tables [[attitudes]]")
    for i in range(len(listed)):
        p: KeyPath = ("attitudes", i)
        doc.check(p, isinstance(listed[i], dict), "expected a table with alpha, theta, phi")
        doc.known(p, {"key", "alpha", "theta", "phi", "role", "reversal"})
        base = Attitude(
            key=doc.identifier((*p, "key"), f"A{i + 1:02d}"),
            alpha_deg=_norm360(doc.number((*p, "alpha"), min=0, max=360, what=_DEG)),
            theta_deg=doc.number((*p, "theta"), min=0, max=180, what=_DEG),
            phi_deg=_norm360(doc.number((*p, "phi"), min=0, max=360, what=_DEG)),
            role=doc.string((*p, "role"), "fit", choices=ROLES),
        )
        attitudes += [(a, p) for a in _partners(base, _reversal(doc, (*p, "reversal")))]
        _check_size(doc, p, len(attitudes))
    grids = doc.node(("grids",)) if doc.has(("grids",)) else []
    if not isinstance(grids, list):
        raise doc.error(("grids",), "expected an array of tables [[grids]]")
    for g in range(len(grids)):
        p = ("grids", g)
        doc.known(p, {"alpha", "theta", "phi", "role", "reversal", "key"})
        prefix = doc.identifier((*p, "key"), f"G{g + 1}")
        role = doc.string((*p, "role"), "fit", choices=ROLES)
        kinds = _reversal(doc, (*p, "reversal"))
        axes = [_angle_values(doc, (*p, "alpha"), 0, 360),
                _angle_values(doc, (*p, "theta"), 0, 180),
                _angle_values(doc, (*p, "phi"), 0, 360)]
        _check_size(doc, p, len(attitudes) + math.prod(map(len, axes)) * 2 ** len(kinds))
        for n, (a, t, f) in enumerate(itertools.product(*axes)):
            base = Attitude(f"{prefix}-{n + 1:02d}", _norm360(a), t, _norm360(f), role)
            attitudes += [(x, p) for x in _partners(base, kinds)]

    if not attitudes:
        raise doc.error((), "no attitudes: add [[attitudes]] or [[grids]]")
    seen: dict[str, KeyPath] = {}
    for att, where in attitudes:
        if att.key in seen:
            raise doc.error(where, f"attitude key {att.key!r} is used twice")
        seen[att.key] = where
    _check_duplicates(doc, attitudes)
    return Procedure(name, title, tuple(a for a, _ in attitudes), settle, acq, ordering, text,
                     str(source))


def builtin_names() -> list[str]:
    """Names of the built-in procedures."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def load_procedure(name_or_path: str | Path) -> Procedure:
    """A procedure by built-in name or file path."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and (BUILTIN_DIR / f"{name_or_path}.toml").exists():
        p = BUILTIN_DIR / f"{name_or_path}.toml"
    elif not p.exists():
        raise ProceduresInputError(
            f"procedure {str(name_or_path)!r}: no such file and no built-in of that name "
            f"(built-ins: {', '.join(builtin_names())})"
        )
    doc = TomlDoc.load(p)
    return parse_procedure(doc.text, p)


def describe(proc: Procedure) -> dict[str, Any]:
    """A short description for listings."""
    return {
        "name": proc.name,
        "title": proc.title,
        "fit": len(proc.fit_attitudes),
        "verify": len(proc.verify_attitudes),
        "ordering": proc.ordering,
    }
