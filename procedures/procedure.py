"""Procedure files: which attitudes, how to settle, how much to acquire, in what order.

A procedure is TOML (format 1):

    [procedure]   name, title
    [settle]      dwell_s, window, mag_spread_nt, acc_spread_ms2, timeout_s
    [acquisition] readings = N  or  seconds = S; rate_hz
    [ordering]    mode = "optimised" | "as-written"
    [[attitudes]] alpha, theta, phi (deg), role = "fit" | "verify", key, reversal
    [[grids]]     alpha, theta, phi as lists or {start, stop, step}; role, reversal
    [subsets]     name = [attitude or grid keys]   (named attitude sets for plateaus)
    [soak]        band_c, max_slope_c_per_min, window_s, timeout_s   (plateaus only)
    [[plateau]]   key, setpoint_c, role = "fit" | "verify", attitudes = "all" | a subset
                  name | [attitude or grid keys], [plateau.soak] overrides [soak]
    [model]       degrees = "auto" | "2,1,1" | "offset=2,sensitivity=1,misalignment=1",
                  t_ref_c (the temperature model's reference temperature, deg C),
                  lag = "estimate" | "ignore" | seconds (the probe temperature channel's
                  lag behind its sensors; default "estimate" with [ramp], else "ignore")
    [stop]        target_u_az_deg, target_u_zen_deg, target_u_tf_deg (any of them): stop
                  acquiring once the predicted U (k=2) at the held-out attitudes meets each
                  target and the held-out attitudes pass (procedures.adaptive)
    [ramp]        from_c, to_c, rate_c_per_min, hold_min, down_to_c, attitudes, readings:
                  acquire while the chamber ramps (RampSpec; docs/procedures.md "Ramps")

`reversal` lists the partners added to each attitude: "azimuth" (alpha + 180) and
"zenith" (180 - theta, phi + 180); both together give the four-attitude reversal set
that separates offsets, alpha0 and misalignment. Attitudes with role "verify" are held
out of the fit and used only to verify it.

Without `[[plateau]]` a procedure runs at the bench's room temperature, as it always has.
With plateaus the run visits them in the order written: the chamber is set to each
setpoint, the probe's own temperature is soaked (within `band_c` of the setpoint, its
slope under `max_slope_c_per_min` over the last `window_s`; `timeout_s` ends the wait and
is recorded), then the plateau's attitudes are run. A "verify" plateau is held out: all
its attitudes are verify attitudes.

`[model]` sets the temperature model the plateaus are fitted with (default: degrees chosen
automatically, T_ref 25 deg C). A degree d needs fitted readings at d + 1 distinct
temperatures: a procedure whose fit plateaus cannot support its degrees is refused here,
before anything moves.

With `[ramp]` the run first soaks at `from_c`, then tours the ramp's attitudes while the
chamber ramps (`RampSpec`); the ramp is the first of `Procedure.plateaus` (key `RAMP_KEY`,
role fit, setpoint `from_c`, `Plateau.ramp` set), so its plan entries are
`ramp.<attitude>` and the [[plateau]]s (typically held-out ones) run after it, in the
order written.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.errors import CalibrationInputError
from calibration.kinematics import dcm
from calibration.limits import GRAVITY_MS2, TEMPERATURE_C, TOTAL_FIELD_NT
from calibration.thermal import (
    PLATEAU_GAP_C,
    T_REF_C,
    find_plateaus,
    parse_degrees,
    unsupported_terms,
)
from calibration.thermal_lag import BIN_C, MAX_LAG_S
from drivers.identifiers import identifier_problem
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
#: Temperature plateaus in one procedure: 3 to 8 in practice (25 to 150 deg C); each costs
#: an hour or more of soak, so more than this is a mistake.
MAX_PLATEAUS = 16
#: Longest soak a plateau may wait for before its timeout is recorded: 12 h (a probe core
#: lags its chamber by minutes to an hour, DOMAIN.md "Temperature").
MAX_SOAK_S = 12 * 3600.0
#: Widest soak band and steepest slope a soak rule may accept: beyond them the probe is not
#: at the plateau's temperature at all.
MAX_SOAK_BAND_C = 20.0
MAX_SOAK_SLOPE_C_PER_MIN = 10.0
#: Two plateaus closer than this are the same plateau, deg C.
SAME_PLATEAU_C = 0.5
#: Loosest target uncertainty [stop] accepts, deg: beyond it any fit meets it (a typing
#: mistake, e.g. a target in arc minutes); the tightest is any positive number.
MAX_TARGET_U_DEG = 10.0
#: The key of a ramp's plateau (its soak at from_c) and the prefix of its plan entries.
RAMP_KEY = "ramp"
#: Steepest ramp a procedure may ask for, deg C per minute (the reference chamber
#: profiles' max_ramp_c_min; a probe's core could not follow a faster one anyway).
MAX_RAMP_C_PER_MIN = 10.0
#: Longest hold at the top of a ramp, minutes (a soak's bound, MAX_SOAK_S).
MAX_HOLD_MIN = MAX_SOAK_S / 60.0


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
class SoakRule:
    """When the probe is at a plateau: its own temperature within `band_c` of the setpoint
    and its slope under `max_slope_c_per_min` over the last `window_s`, else `timeout_s`
    (seconds of bench time) ends the wait, recorded as not soaked."""

    band_c: float = 1.0
    max_slope_c_per_min: float = 0.05
    window_s: float = 300.0
    timeout_s: float = 7200.0


@dataclass(frozen=True)
class Plateau:
    """One temperature plateau: the setpoint, its role, the attitude keys run at it (in
    procedure order) and its soak rule."""

    key: str
    setpoint_c: float
    role: str
    attitudes: tuple[str, ...]
    soak: SoakRule
    #: set on a ramp's plateau (key RAMP_KEY): soaked at from_c, then toured while ramping
    ramp: RampSpec | None = None


@dataclass(frozen=True)
class ModelSpec:
    """[model]: the temperature model's degrees ("auto", or text for
    calibration.thermal.parse_degrees) and its reference temperature (deg C); `lag_s`: the
    probe temperature channel's lag behind its sensors (calibration.thermal_lag), None to
    estimate it (a procedure with [ramp]), 0 to ignore it, else given in seconds."""

    degrees: str = "auto"
    t_ref_c: float = T_REF_C
    lag_s: float | None = None


@dataclass(frozen=True)
class RampSpec:
    """[ramp]: acquire while the chamber ramps instead of soaking at every fit plateau.

    The probe is first soaked at `from_c` (the [soak] rule); the chamber's setpoint then goes
    to `to_c` at `rate_c_per_min`, is held `hold_min`, and (with `down_to_c`) comes back
    down at the same rate. All the while the table tours `attitudes` (keys, in procedure
    order) over and over, taking `readings` readings at each visit. Held-out plateaus
    ([[plateau]] role = "verify") are soaked and run as in a plateau procedure."""

    from_c: float
    to_c: float
    rate_c_per_min: float
    hold_min: float
    down_to_c: float | None
    attitudes: tuple[str, ...]
    readings: int
    #: (low, high) deg C of the probe's channel: readings of the ramp inside it are held out
    #: of the fit and verify it at temperatures it never saw (None: none held out)
    holdout_c: tuple[float, float] | None = None

    def temperatures(self) -> tuple[float, ...]:
        """The setpoints the chamber is sent: from_c, to_c and down_to_c if given."""
        return (self.from_c, self.to_c) + (() if self.down_to_c is None else
                                           (self.down_to_c,))

    @property
    def end_c(self) -> float:
        """Where the chamber is when the ramp is over."""
        return self.to_c if self.down_to_c is None else self.down_to_c

    def schedule_s(self) -> float:
        """Seconds of the chamber's schedule after the soak at from_c: up, hold, down."""
        down = 0.0 if self.down_to_c is None else abs(self.to_c - self.down_to_c)
        return ((abs(self.to_c - self.from_c) + down) / self.rate_c_per_min
                + self.hold_min) * 60.0

    def span_groups(self) -> int:
        """How many temperature groups of the fit's degree checks the ramp's span makes
        (calibration.thermal_lag.BIN_C wide, as temperature_groups cuts a ramp)."""
        t = self.temperatures()
        return max(1, math.ceil((max(t) - min(t)) / BIN_C - 1e-9))

    def describe(self) -> str:
        """One line: `ramp 25 -> 150 deg C at 2 deg C/min, hold 15 min, down to 60 deg C,
        12 attitudes x 10 readings per visit`."""
        down = "" if self.down_to_c is None else f", down to {self.down_to_c:g} deg C"
        held = ("" if self.holdout_c is None else
                f", {self.holdout_c[0]:g}-{self.holdout_c[1]:g} deg C held out")
        return (f"ramp {self.from_c:g} -> {self.to_c:g} deg C at {self.rate_c_per_min:g} "
                f"deg C/min, hold {self.hold_min:g} min{down}, {len(self.attitudes)} "
                f"attitudes x {self.readings} readings per visit{held}")


@dataclass(frozen=True)
class StopRule:
    """[stop]: target expanded uncertainties (k=2, deg) of azimuth, zenith angle and
    toolface at the held-out attitudes; None: no target for that quantity."""

    target_u_az_deg: float | None = None
    target_u_zen_deg: float | None = None
    target_u_tf_deg: float | None = None


@dataclass(frozen=True)
class PlanItem:
    """One entry of a procedure's plan: an attitude, at a plateau (None: room temperature).
    `key` is unique in the plan; `role` is verify at a held-out plateau."""

    key: str
    role: str
    attitude: Attitude
    plateau: Plateau | None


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
    plateaus: tuple[Plateau, ...] = ()
    model: ModelSpec = ModelSpec()
    stop: StopRule | None = None
    ramp: RampSpec | None = None

    def plan_items(self) -> list[PlanItem]:
        """The plan in procedure order: each attitude once, or each plateau's attitudes
        plateau by plateau (keys `<plateau>.<attitude>`)."""
        if not self.plateaus:
            return [PlanItem(a.key, a.role, a, None) for a in self.attitudes]
        by_key = {a.key: a for a in self.attitudes}
        return [PlanItem(f"{p.key}.{k}", "verify" if p.role == "verify" else by_key[k].role,
                         by_key[k], p)
                for p in self.plateaus for k in p.attitudes]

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
_TOP = {"procedure", "settle", "acquisition", "ordering", "attitudes", "grids", "subsets",
        "soak", "plateau", "model", "stop", "ramp"}
_STOP_KEYS = ("target_u_az_deg", "target_u_zen_deg", "target_u_tf_deg")


def _stop(doc: TomlDoc, attitudes: tuple[Attitude, ...], plateaus: tuple[Plateau, ...]
          ) -> StopRule | None:
    """[stop], refused where the stop rule cannot work: no target, no held-out attitudes
    to predict U at and to check, or temperature plateaus (the incremental fit is the
    room-temperature model)."""
    if not doc.has(("stop",)):
        return None
    doc.table(("stop",))
    doc.known(("stop",), set(_STOP_KEYS))
    values = [doc.number(("stop", k), None, min=0, max=MAX_TARGET_U_DEG, positive=True,
                         what="a target expanded uncertainty in degrees")
              if doc.has(("stop", k)) else None for k in _STOP_KEYS]
    doc.check(("stop",), any(v is not None for v in values),
              f"expected a target: any of {', '.join(_STOP_KEYS)}")
    doc.check(("stop",), not doc.has(("ramp",)), "a stop rule works at room temperature "
              "only; remove [stop] or [ramp]")
    doc.check(("stop",), any(a.role == "verify" for a in attitudes),
              'a stop rule needs held-out attitudes (role = "verify") to predict U at '
              "and to check before it stops")
    doc.check(("stop",), not plateaus, "a stop rule works at room temperature only; "
              "remove [stop] or the [[plateau]] tables")
    return StopRule(*values)
_SOAK_KEYS = {"band_c", "max_slope_c_per_min", "window_s", "timeout_s"}


def _soak_rule(doc: TomlDoc, path: KeyPath, base: SoakRule) -> SoakRule:
    """A soak rule at `path` (a table), each key defaulting to `base`'s."""
    doc.known(path, _SOAK_KEYS)
    window = doc.number((*path, "window_s"), base.window_s, positive=True, min=0,
                        max=MAX_SOAK_S, what="a window in seconds")
    timeout = doc.number((*path, "timeout_s"), base.timeout_s, positive=True, min=0,
                         max=MAX_SOAK_S, what="a timeout in seconds")
    doc.check((*path, "timeout_s") if doc.has((*path, "timeout_s")) else path,
              timeout >= window, f"a soak timeout of {timeout:g} s is shorter than its "
              f"window of {window:g} s; it could never be met")
    return SoakRule(
        band_c=doc.number((*path, "band_c"), base.band_c, positive=True, min=0,
                          max=MAX_SOAK_BAND_C, what="a band in deg C"),
        max_slope_c_per_min=doc.number((*path, "max_slope_c_per_min"),
                                       base.max_slope_c_per_min, positive=True, min=0,
                                       max=MAX_SOAK_SLOPE_C_PER_MIN,
                                       what="a slope in deg C per minute"),
        window_s=window, timeout_s=timeout)


def _selection(doc: TomlDoc, path: KeyPath, groups: dict[str, list[str]],
               subsets: dict[str, list[str]], what: str) -> list[str]:
    """Attitude keys from a list of attitude or grid keys (a grid's or a reversal entry's
    key selects every attitude it made)."""
    v = doc.node(path)
    doc.check(path, isinstance(v, list) and len(v) > 0,
              f"expected {what}, got {v!r}")
    out: list[str] = []
    for i, k in enumerate(v):
        if not isinstance(k, str) or k not in groups:
            known = ", ".join(sorted(groups)[:8]) + (", ..." if len(groups) > 8 else "")
            raise doc.error((*path, i), f"{k!r} is not an attitude or grid key of this "
                            f"procedure (keys: {known})")
        out += [x for x in groups[k] if x not in out]
    return out


def _attitude_keys(doc: TomlDoc, sel: KeyPath, groups: dict[str, list[str]],
                   subsets: dict[str, list[str]], order: list[str]) -> list[str]:
    """The attitude keys `sel` chooses ("all" when absent, a subset name or a list of
    attitude or grid keys), in procedure order, each once."""
    if not doc.has(sel) or doc.node(sel) == "all":
        keys = list(order)
    elif isinstance(doc.node(sel), str):
        name = doc.node(sel)
        if name not in subsets:
            raise doc.error(sel, f"{name!r} is not \"all\" or a subset name (subsets: "
                            f"{', '.join(sorted(subsets)) or 'none'})")
        keys = subsets[name]
    else:
        keys = _selection(doc, sel, groups, subsets,
                          "\"all\", a subset name or a list of attitude or grid keys")
    chosen = set(keys)
    return [k for k in order if k in chosen]


def _plateaus(doc: TomlDoc, groups: dict[str, list[str]], order: list[str],
              roles: dict[str, str] | None = None) -> tuple[Plateau, ...]:
    """The [[plateau]] tables, with [soak] as every plateau's default rule; with [ramp]
    (`roles`: each attitude's role) the ramp's plateau first."""
    subsets: dict[str, list[str]] = {}
    doc.table(("subsets",), required=False)
    for name in doc.table(("subsets",), required=False):
        problem = identifier_problem(name)
        doc.check(("subsets", name), problem is None,
                  f"subset name {name!r} is not an identifier ({problem})")
        subsets[name] = _selection(doc, ("subsets", name), groups, subsets,
                                   "a list of attitude or grid keys")
    default = _soak_rule(doc, ("soak",), SoakRule()) if doc.has(("soak",)) else SoakRule()
    ramp = _ramp(doc, groups, subsets, order, roles or {}, default)
    if not doc.has(("plateau",)):
        doc.check(("soak",), ramp is not None or not doc.has(("soak",)),
                  "a soak rule without [[plateau]] or [ramp]; add plateaus or remove [soak]")
        doc.check(("subsets",), ramp is not None or not subsets,
                  "subsets are chosen by [[plateau]] or [ramp] attitudes; add plateaus or "
                  "remove [subsets]")
        return () if ramp is None else (ramp,)
    listed = doc.node(("plateau",))
    if not isinstance(listed, list):
        raise doc.error(("plateau",), "expected an array of tables [[plateau]]")
    doc.check(("plateau", min(len(listed) - 1, MAX_PLATEAUS)), 0 < len(listed) <= MAX_PLATEAUS,
              f"{len(listed)} plateaus; a procedure holds 1 to {MAX_PLATEAUS}")
    out: list[Plateau] = []
    where: dict[str, KeyPath] = {}
    for i in range(len(listed)):
        p: KeyPath = ("plateau", i)
        doc.check(p, isinstance(listed[i], dict), "expected a table with setpoint_c")
        doc.known(p, {"key", "setpoint_c", "role", "attitudes", "soak"})
        sp = doc.quantity((*p, "setpoint_c"), TEMPERATURE_C)
        key = doc.identifier((*p, "key"), f"T{i + 1}")
        role = doc.string((*p, "role"), "fit", choices=ROLES)
        doc.check((*p, "key"), ramp is None or key != RAMP_KEY,
                  f"plateau key {RAMP_KEY!r} is the [ramp]'s; choose another key")
        if key in where:
            raise doc.error((*p, "key"), f"plateau key {key!r} is used twice (first at "
                            f"line {line_of(doc.text, where[key])})")
        for q in out:
            doc.check((*p, "setpoint_c"), abs(q.setpoint_c - sp) >= SAME_PLATEAU_C,
                      f"{sp:g} deg C is plateau {q.key!r}'s setpoint ({q.setpoint_c:g} deg "
                      f"C, line {line_of(doc.text, where[q.key])}); each plateau once")
        keys = _attitude_keys(doc, (*p, "attitudes"), groups, subsets, order)
        soak = _soak_rule(doc, (*p, "soak"), default) if doc.has((*p, "soak")) else default
        out.append(Plateau(key, sp, role, tuple(keys), soak))
        where[key] = p
    doc.check(("plateau", 0), ramp is not None or any(q.role == "fit" for q in out),
              "every plateau is held out (role = \"verify\"); at least one must be fitted")
    if ramp is not None:
        out.insert(0, ramp)
    n = sum(len(q.attitudes) for q in out)
    doc.check(("plateau", len(listed) - 1), n <= MAX_ATTITUDES,
              f"{n} attitudes over {len(out)} plateaus; a plan holds at most {MAX_ATTITUDES}")
    return tuple(out)


_RAMP_KEYS = {"from_c", "to_c", "rate_c_per_min", "hold_min", "down_to_c", "attitudes",
              "readings", "holdout_c"}
#: Narrowest held-out band of a ramp, deg C: a few visits' worth of readings at 2 deg C/min
MIN_HOLDOUT_C = 5.0


def _ramp(doc: TomlDoc, groups: dict[str, list[str]], subsets: dict[str, list[str]],
          order: list[str], roles: dict[str, str], soak: SoakRule) -> Plateau | None:
    """[ramp] as the plateau of its soak at from_c (None without one)."""
    path: KeyPath = ("ramp",)
    if not doc.has(path):
        return None
    doc.table(path)
    doc.known(path, _RAMP_KEYS)
    from_c = doc.quantity((*path, "from_c"), TEMPERATURE_C)
    to_c = doc.quantity((*path, "to_c"), TEMPERATURE_C)
    doc.check((*path, "to_c"), abs(to_c - from_c) >= SAME_PLATEAU_C,
              f"{to_c:g} deg C is from_c ({from_c:g} deg C): a ramp must change the "
              f"temperature (at least {SAME_PLATEAU_C:g} deg C)")
    rate = doc.number((*path, "rate_c_per_min"), positive=True, min=0, max=MAX_RAMP_C_PER_MIN,
                      what="a ramp in deg C per minute")
    hold = doc.number((*path, "hold_min"), 0.0, min=0, max=MAX_HOLD_MIN,
                      what="a hold in minutes")
    down: float | None = None
    if doc.has((*path, "down_to_c")):
        down = doc.quantity((*path, "down_to_c"), TEMPERATURE_C)
        doc.check((*path, "down_to_c"), (to_c - down) * (to_c - from_c) > 0
                  and abs(to_c - down) >= SAME_PLATEAU_C,
                  f"{down:g} deg C is not back from to_c ({to_c:g} deg C) towards from_c "
                  f"({from_c:g} deg C)")
    readings = doc.integer((*path, "readings"), 10, min=1, max=MAX_READINGS)
    sel = (*path, "attitudes")
    if not doc.has(sel) or doc.node(sel) == "all":  # every attitude the fit may use
        keys = [k for k in order if roles.get(k) != "verify"]
    else:
        keys = _attitude_keys(doc, sel, groups, subsets, order)
    held = [k for k in keys if roles.get(k) == "verify"]
    doc.check((*path, "attitudes"), not held,
              f"held-out attitude{'s' if len(held) > 1 else ''} {', '.join(held[:3])}"
              f"{' ...' if len(held) > 3 else ''} in the ramp's set: a ramp is fitted; hold "
              "attitudes out at a [[plateau]] with role = \"verify\"")
    band = _holdout_band(doc, (*path, "holdout_c"), (from_c, to_c) + (
        () if down is None else (down,)))
    spec = RampSpec(from_c, to_c, rate, hold, down, tuple(keys), readings, band)
    return Plateau(RAMP_KEY, from_c, "fit", tuple(keys), soak, spec)


def _holdout_band(doc: TomlDoc, path: KeyPath, temps: tuple[float, ...]
                  ) -> tuple[float, float] | None:
    """[ramp] holdout_c = [low, high]: at least MIN_HOLDOUT_C wide and inside the ramp's
    span with room either side, so the fit has readings below and above it (None: absent)."""
    if not doc.has(path):
        return None
    v = doc.node(path)
    expected = "[low, high] in deg C"
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(x, bool) or not isinstance(x, int | float) for x in v)
            or not all(TEMPERATURE_C.contains(float(x)) for x in v)):
        raise doc.error(path, f"expected {expected} ({TEMPERATURE_C.expected()}), got {v!r}")
    lo, hi = float(v[0]), float(v[1])
    doc.check(path, hi - lo >= MIN_HOLDOUT_C,
              f"expected {expected} with high at least {MIN_HOLDOUT_C:g} deg C above low, "
              f"got {v!r}")
    doc.check(path, min(temps) + MIN_HOLDOUT_C <= lo and hi <= max(temps) - MIN_HOLDOUT_C,
              f"{lo:g}-{hi:g} deg C is not inside the ramp's {min(temps):g}-{max(temps):g} "
              f"deg C with {MIN_HOLDOUT_C:g} deg C either side: the fit needs readings below "
              "and above the temperatures it is verified at")
    return lo, hi


def fit_temperatures(attitudes: tuple[Attitude, ...], plateaus: tuple[Plateau, ...]
                     ) -> list[float]:
    """The setpoints at which the fit gets readings: fit plateaus with a fit attitude (the
    bench's room temperature, 25 deg C nominal, for a procedure without plateaus); a
    ramp's plateau is not one (its readings span the ramp: `RampSpec.span_groups`)."""
    if not plateaus:
        return [T_REF_C]
    fit_keys = {a.key for a in attitudes if a.role == "fit"}
    return [q.setpoint_c for q in plateaus
            if q.role == "fit" and q.ramp is None and any(k in fit_keys for k in q.attitudes)]


def _fit_groups(attitudes: tuple[Attitude, ...], plateaus: tuple[Plateau, ...]
                ) -> tuple[int, str]:
    """How many distinct temperatures the fit gets readings at, and where: a ramp counts
    its span in BIN_C-wide groups, and each fit plateau outside its span (by more than the
    fitter's plateau gap) one more."""
    ramp = next((q.ramp for q in plateaus if q.ramp is not None), None)
    temps = fit_temperatures(attitudes, plateaus)
    if ramp is None:
        found = find_plateaus(temps)
        return len(found), (found.describe() if plateaus
                            else "room temperature, no [[plateau]]")
    lo, hi = min(ramp.temperatures()), max(ramp.temperatures())
    outside = [t for t in temps if not lo - PLATEAU_GAP_C <= t <= hi + PLATEAU_GAP_C]
    found = find_plateaus(outside)
    shown = (f"ramp {lo:g}..{hi:g} deg C: {ramp.span_groups()} groups of {BIN_C:g} deg C"
             + (f"; plateaus {found.describe()}" if outside else ""))
    return ramp.span_groups() + len(found), shown


def _model(doc: TomlDoc, attitudes: tuple[Attitude, ...], plateaus: tuple[Plateau, ...]
           ) -> ModelSpec:
    """[model], refused when the fit plateaus cannot support its degrees (the fitter's own
    rule: degree d needs d + 1 plateaus, temperatures closer than its gap being one)."""
    path: KeyPath = ("model",)
    doc.known(path, {"degrees", "t_ref_c", "lag"})
    text = doc.string((*path, "degrees"), "auto")
    try:
        degrees = parse_degrees(text)
    except CalibrationInputError as exc:
        raise doc.error((*path, "degrees"), str(exc).removeprefix("degrees: ")) from None
    t_ref = doc.quantity((*path, "t_ref_c"), TEMPERATURE_C, T_REF_C)
    if degrees is not None:
        n, shown = _fit_groups(attitudes, plateaus)
        groups = unsupported_terms(degrees, n)
        need = max((getattr(degrees, g) for g in groups), default=0) + 1
        doc.check((*path, "degrees"), not groups,
                  f"{' and '.join(f'{g} degree {getattr(degrees, g)}' for g in groups)} "
                  f"need{'s' if len(groups) == 1 else ''} fitted readings at {need} or more "
                  f"distinct temperatures; this procedure fits at {n} ({shown}): "
                  f"add fit plateaus, widen the ramp or lower the degree to {max(n - 1, 0)}")
    return ModelSpec(text.strip(), t_ref, _lag(doc, plateaus))


#: [model] lag's words: estimate the channel lag (ModelSpec.lag_s None), or ignore it (0)
LAG_ESTIMATE, LAG_IGNORE = "estimate", "ignore"


def _lag(doc: TomlDoc, plateaus: tuple[Plateau, ...]) -> float | None:
    """[model] lag: "estimate" (None, the default with [ramp]: readings taken while the
    temperature moves need the channel's lag), "ignore" (0, the default otherwise: soaked
    plateaus do not see it) or seconds (0..calibration.thermal_lag.MAX_LAG_S)."""
    path: KeyPath = ("model", "lag")
    ramps = doc.has(("ramp",))
    if not doc.has(path):
        return None if ramps else 0.0
    doc.check(path, ramps or bool(plateaus), "a channel lag needs readings at temperatures "
              "([[plateau]] or [ramp]); this procedure runs at room temperature")
    v = doc.node(path)
    if isinstance(v, str):
        word = v.strip().lower()
        doc.check(path, word in (LAG_ESTIMATE, LAG_IGNORE),
                  f'expected "{LAG_ESTIMATE}", "{LAG_IGNORE}" or a lag in seconds, got {v!r}')
        return None if word == LAG_ESTIMATE else 0.0
    return doc.number(path, min=0, max=MAX_LAG_S,
                      what=f'"{LAG_ESTIMATE}", "{LAG_IGNORE}" or a lag in seconds')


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
    groups: dict[str, list[str]] = {}  # a key written in the file -> the attitudes it made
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
        made = _partners(base, _reversal(doc, (*p, "reversal")))
        attitudes += [(m, p) for m in made]
        for m in made:
            groups.setdefault(m.key, []).append(m.key)
        groups[base.key] = [m.key for m in made]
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
            made = _partners(base, kinds)
            attitudes += [(x, p) for x in made]
            for m in made:
                groups.setdefault(m.key, []).append(m.key)
            groups.setdefault(prefix, []).extend(m.key for m in made)

    if not attitudes:
        raise doc.error((), "no attitudes: add [[attitudes]] or [[grids]]")
    seen: dict[str, KeyPath] = {}
    for att, where in attitudes:
        if att.key in seen:
            raise doc.error(where, f"attitude key {att.key!r} is used twice")
        seen[att.key] = where
    _check_duplicates(doc, attitudes)
    plateaus = _plateaus(doc, groups, [a.key for a, _ in attitudes],
                         {a.key: a.role for a, _ in attitudes})
    atts = tuple(a for a, _ in attitudes)
    return Procedure(name, title, atts, settle, acq, ordering, text, str(source), plateaus,
                     _model(doc, atts, plateaus), _stop(doc, atts, plateaus),
                     next((q.ramp for q in plateaus if q.ramp is not None), None))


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
        "ramp": None if proc.ramp is None else proc.ramp.describe(),
    }
