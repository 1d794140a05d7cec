"""`magbench design`: an ordinary procedure file whose attitudes `calibration.design` chose
for a target uncertainty in the least bench time on a given bench.

This module supplies what calibration must not know: the bench time of a set of attitudes
(the bench's kinematics, the template procedure's settle rule and acquisition rate, and
for a thermal model its plateaus and soaks; `procedures.estimate`), the candidates as a
grid, and the procedure text. The figures in the file's header are the predicted U (k=2)
and `procedures.estimate.estimate_s` of the written procedure, the same estimate that
`magbench procedures` prints.

With `stop` (`magbench design --stop`) the file also carries a `[stop]` section with the
targets, so the run stops acquiring once they are met (procedures.adaptive). Both then
mean the same U: the calibration's own part (the parameters' covariance propagated to the
corrected azimuth, zenith and toolface), worst over the file's held-out attitudes, which is
what the stop rule predicts after each attitude. The design predicts it from the assumed
noise before anything moves; the stop rule from the fitted residual sigma as readings come.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.design import (
    QUANTITIES,
    Design,
    DesignModel,
    FloatArray,
    Predictor,
    TimeCost,
    reversal_sets,
    select,
    select_readings,
)
from calibration.designs import heldout_36
from calibration.errors import CalibrationInputError
from calibration.kinematics import dcm
from calibration.thermal import parse_degrees
from procedures.analysis import reference_of
from procedures.bench import DEFAULT_PROBE_LAG_S, DEFAULT_RAMP_C_PER_MIN, Bench, Kinematics
from procedures.errors import ProceduresInputError
from procedures.estimate import estimate_s, per_attitude_s, soaks_s
from procedures.ordering import move_matrix
from procedures.procedure import (
    MAX_READINGS,
    MAX_TARGET_U_DEG,
    Acquisition,
    Procedure,
    SoakRule,
    load_procedure,
    parse_procedure,
)

MODELS = ("room", "thermal")
#: The procedure a design takes its settle rule, acquisition rate, held-out attitudes
#: (and plateaus and soaks) from.
TEMPLATES = {"room": "standard-36", "thermal": "thermal-4"}
#: Base attitudes of the candidate reversal sets: alpha and alpha + 180 are one set, and
#: so are theta and 180 - theta, so half the turns of each suffice.
DEFAULT_CANDIDATES = "alpha=0:180:45 theta=15:91:15 phi=0:360:30"
#: Readings per attitude tried when none is given; the fastest design to the target wins.
#: Fewer than 20 save a fraction of a second per attitude, but a noisy probe then needs
#: 100+ attitudes (more bench time, and minutes to choose).
DEFAULT_READINGS = (20, 50, 100, 200)
#: The temperature model a thermal design is predicted (and fitted) with: what the BIC
#: chooses for typical probes (docs/calibration.md).
DEFAULT_THERMAL_DEGREES = "2,1,1"
#: [stop] key of each design target (procedures.procedure's names).
STOP_KEYS = {"azimuth": "target_u_az_deg", "zenith": "target_u_zen_deg",
             "toolface": "target_u_tf_deg"}
#: Most angles one axis of --candidates may list.
MAX_AXIS_ANGLES = 360
_AXIS_RE = re.compile(r"^(alpha|theta|phi)=(.+)$")


@dataclass(frozen=True)
class DesignedProcedure:
    """A design and the procedure written for it."""

    design: Design
    procedure: Procedure
    text: str
    duration_s: float
    moves_s: float
    envelope: str


def _axis(name: str, text: str, lo: float, hi: float) -> list[float]:
    """`a:b:step` (b excluded) or `x,y,z` in degrees."""
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not (math.isfinite(start) and math.isfinite(stop) and step > 0
                    and stop > start):
                raise ValueError
            count = (stop - start) / step  # a float: a tiny step would overflow int()
            if count > MAX_AXIS_ANGLES + 1:  # refused from the count, not a huge list
                raise ProceduresInputError(_too_many(name, text, lo, hi))
            n = int(count + 1e-9)
            vals = [start + i * step for i in range(n + 1) if start + i * step < stop - 1e-9]
        else:
            vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ProceduresInputError(
            f"--candidates: {name}={text}: expected start:stop:step or a comma list of "
            "angles in degrees") from None
    bad = [v for v in vals if not (math.isfinite(v) and lo <= v <= hi)]
    if bad or not vals or len(vals) > MAX_AXIS_ANGLES:
        raise ProceduresInputError(_too_many(name, text, lo, hi))
    return vals


def _too_many(name: str, text: str, lo: float, hi: float) -> str:
    return (f"--candidates: {name}={text}: expected 1 to {MAX_AXIS_ANGLES} angles within "
            f"{lo:g}..{hi:g} deg")


def parse_candidates(spec: str) -> FloatArray:
    """Base attitudes (deg) from `alpha=A theta=T phi=P` (spaces or semicolons between),
    each axis `start:stop:step` (stop excluded) or a comma list."""
    axes: dict[str, list[float]] = {}
    for part in re.split(r"[;\s]+", spec.strip()):
        if not part:
            continue
        m = _AXIS_RE.match(part)
        if not m:
            raise ProceduresInputError(
                f"--candidates: {part!r}: expected alpha=..., theta=... and phi=... "
                f"(e.g. {DEFAULT_CANDIDATES!r})")
        lo, hi = (0.0, 180.0) if m.group(1) == "theta" else (0.0, 360.0)
        axes[m.group(1)] = _axis(m.group(1), m.group(2), lo, hi)
    missing = [a for a in ("alpha", "theta", "phi") if a not in axes]
    if missing:
        raise ProceduresInputError(f"--candidates: {', '.join(missing)} missing; expected "
                                   f"e.g. {DEFAULT_CANDIDATES!r}")
    rows = list(itertools.product(axes["alpha"], axes["theta"], axes["phi"]))
    if len(rows) > 5000:
        raise ProceduresInputError(f"--candidates: {len(rows)} base attitudes; at most 5000")
    return np.array(rows, dtype=float)


def _place(angles: tuple[float, float, float] | FloatArray) -> tuple[float, ...]:
    # Where the case points (the procedure loader's own test of "the same place").
    m = dcm(*np.radians(np.asarray(angles, dtype=float)))
    return tuple(float(x) + 0.0 for x in np.round(m, 6).ravel())


class _Tours:
    """Nearest-neighbour move seconds from (0, 0, 0) through a set of attitudes: a cheap
    stand-in for the optimised order while choosing (the written file's estimate uses the
    real one). Move times between the known attitudes are computed once."""

    def __init__(self, known: FloatArray, kin: Kinematics) -> None:
        self.kin = kin
        pts = [(0.0, 0.0, 0.0), *map(_triple, known)]
        self.index = {k: i for i, k in enumerate(_keys(np.array(pts)))}
        self.cost = move_matrix(pts, pts, kin)

    def seconds(self, attitudes: FloatArray) -> float:
        keys = _keys(attitudes)
        if all(k in self.index for k in keys):
            idx = [0, *(self.index[k] for k in keys)]
            rows = self.cost[np.ix_(idx, idx)].tolist()
        else:  # an attitude the caller did not announce
            pts = [(0.0, 0.0, 0.0), *map(_triple, attitudes)]
            rows = move_matrix(pts, pts, self.kin).tolist()
        left = set(range(1, len(rows)))
        here, total = 0, 0.0
        while left:  # plain lists: a few dozen points, faster than numpy per step
            row = rows[here]
            here = min(left, key=row.__getitem__)
            total += row[here]
            left.remove(here)
        return total


def _triple(a: FloatArray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _keys(attitudes: FloatArray) -> list[tuple[float, ...]]:
    a = np.round(np.asarray(attitudes, dtype=float) % [360.0, 1e9, 360.0], 6) % [360.0, 1e9, 360.0]
    return [tuple(r) for r in (a + 0.0).tolist()]


def _key(a: tuple[float, ...] | FloatArray) -> tuple[float, ...]:
    return _keys(np.array([a], dtype=float))[0]


def time_cost(template: Procedure, bench: Bench, known: FloatArray | None = None) -> TimeCost:
    """Bench seconds of a design run with the template's settle rule, acquisition rate,
    held-out attitudes and (thermal) plateaus and soaks, on the bench's turntable
    (`known`: the attitudes designs will be made of, for precomputed move times)."""
    verify = np.array([a.angles for a in template.verify_attitudes], dtype=float).reshape(-1, 3)
    tours = _Tours(np.vstack([verify, np.zeros((0, 3)) if known is None else known]),
                   bench.kinematics)
    n_fit = max(sum(p.role == "fit" for p in template.plateaus), 1)
    n_held = sum(p.role == "verify" for p in template.plateaus)
    soaks = 0.0
    if template.plateaus:
        c = bench.chamber or {}
        soaks = soaks_s(template.plateaus, c.get("ramp_c_per_min", DEFAULT_RAMP_C_PER_MIN),
                        c.get("probe_lag_s", DEFAULT_PROBE_LAG_S))

    def cost(design: FloatArray, readings: int) -> float:
        acq = Acquisition(template.acquisition.rate_hz, readings, None)
        per = per_attitude_s(template.settle, acq)
        at_fit = (len(design) + len(verify)) * per + tours.seconds(np.vstack([design, verify]))
        total = soaks + n_fit * at_fit
        if n_held:
            # A held-out plateau runs the first reversal set and the held-out attitudes.
            first = np.vstack([design[:4], verify])
            total += n_held * (len(first) * per + tours.seconds(first))
        return total

    return cost


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def mmss(s: float) -> str:
    """m:ss, or h:mm:ss from an hour on."""
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def _soak_fields(rule: SoakRule) -> str:
    return (f"band_c = {_fmt(rule.band_c)}\nmax_slope_c_per_min = "
            f"{_fmt(rule.max_slope_c_per_min)}\nwindow_s = {_fmt(rule.window_s)}\n"
            f"timeout_s = {_fmt(rule.timeout_s)}\n")


def procedure_body(name: str, title: str, template: Procedure, design: Design,
                   degrees: str | None, stop: dict[str, float] | None = None) -> str:
    """The procedure TOML (without its header comments) for a design; `stop`: the [stop]
    targets (U k=2 deg by quantity) the run stops acquiring at."""
    s, acq = template.settle, template.acquisition
    out = [
        "[procedure]", f'name = "{name}"', f'title = "{title}"', "format = 1", "",
        "[settle]", f"dwell_s = {_fmt(s.dwell_s)}", f"window = {s.window}",
        f"mag_spread_nt = {_fmt(s.mag_spread_nt)}", f"acc_spread_ms2 = {_fmt(s.acc_spread_ms2)}",
        f"timeout_s = {_fmt(s.timeout_s)}", "",
        "[acquisition]", f"rate_hz = {_fmt(acq.rate_hz)}", f"readings = {design.readings}", "",
        "[ordering]", 'mode = "optimised"', "",
    ]
    if stop:
        out += ["# Stop acquiring once the U the design was made for is met at the held-out",
                "# attitudes (the fitted covariance, worst held-out attitude, k=2) and they pass.",
                "[stop]", *(f"{STOP_KEYS[q]} = {_fmt(v)}" for q, v in stop.items()), ""]
    out += [
        "# Each designed attitude with its azimuth and zenith reversal partners.",
    ]
    keys = []
    for k, (a, t, p) in enumerate(design.bases_deg):
        key = f"D{k + 1:02d}"
        keys.append(key)
        out += ["", "[[attitudes]]", f'key = "{key}"', f"alpha = {_fmt(a)}",
                f"theta = {_fmt(t)}", f"phi = {_fmt(p)}", 'reversal = ["azimuth", "zenith"]']
    out += ["", "# Held out of the fit, used only to verify it (from the template)."]
    for v in template.verify_attitudes:
        out += ["", "[[attitudes]]", f'key = "{v.key}"', f"alpha = {_fmt(v.alpha_deg)}",
                f"theta = {_fmt(v.theta_deg)}", f"phi = {_fmt(v.phi_deg)}", 'role = "verify"']
    if template.plateaus:
        check = [keys[0], *(v.key for v in template.verify_attitudes)]
        default = template.plateaus[0].soak
        out += ["", "[subsets]", "check = [" + ", ".join(f'"{k}"' for k in check) + "]", "",
                "[soak]", _soak_fields(default).rstrip()]
        for p in template.plateaus:
            out += ["", "[[plateau]]", f'key = "{p.key}"', f"setpoint_c = {_fmt(p.setpoint_c)}"]
            if p.role == "verify":
                out += ['role = "verify"', 'attitudes = "check"']
            if p.soak != default:
                out += ["[plateau.soak]", _soak_fields(p.soak).rstrip()]
        out += ["", "[model]", f'degrees = "{degrees}"',
                f"t_ref_c = {_fmt(template.model.t_ref_c)}"]
    return "\n".join(out) + "\n"


def design_procedure(
    model: str,
    targets: dict[str, float],
    bench: Bench,
    *,
    readings: int | None = None,
    candidates: str = DEFAULT_CANDIDATES,
    statistic: str = "max",
    mag_noise_nt: float = 10.0,
    acc_noise_ms2: float = 0.002,
    degrees: str = DEFAULT_THERMAL_DEGREES,
    name: str | None = None,
    readings_options: Sequence[int] = DEFAULT_READINGS,
    stop: bool = False,
) -> DesignedProcedure:
    """Choose a design for `targets` (U k=2 deg per quantity) on `bench` and build its
    procedure (`model` "room" or "thermal"; the template's settle, rate, held-out
    attitudes and plateaus; without `readings` the fastest of `readings_options`).
    `stop`: the file carries [stop] with the targets, and the design is predicted where
    the stop rule predicts: worst over the file's held-out attitudes (not heldout_36)."""
    if model not in MODELS:
        raise ProceduresInputError(f"--model: expected room or thermal, got {model!r}")
    if stop:
        check_stop(model, targets, statistic)
    if readings is not None and not 1 <= readings <= MAX_READINGS:
        raise ProceduresInputError(f"--readings: expected 1 to {MAX_READINGS}, got {readings}")
    template = load_procedure(TEMPLATES[model])
    deg_text: str | None = None
    plateaus: tuple[float, ...] = ()
    env_temps: tuple[float, ...] | None = None
    try:
        if model == "thermal":
            parsed = parse_degrees(degrees)
            if parsed is None:
                raise ProceduresInputError("--degrees: a design needs the degrees it is "
                                           "predicted for (e.g. 2,1,1), not auto")
            deg_text = degrees
            plateaus = tuple(p.setpoint_c for p in template.plateaus if p.role == "fit")
            env_temps = tuple(sorted(p.setpoint_c for p in template.plateaus))
            dm = DesignModel(reference_of(bench), mag_noise_nt, acc_noise_ms2, degrees=parsed,
                             plateaus_c=plateaus, t_ref_c=template.model.t_ref_c)
        else:
            dm = DesignModel(reference_of(bench), mag_noise_nt, acc_noise_ms2)
    except CalibrationInputError as exc:
        raise ProceduresInputError(f"design: {exc}") from None
    # The stop rule predicts U at the procedure's own held-out attitudes: a design for a
    # stopping run is predicted there too, so its U and the rule's are one quantity.
    envelope = (np.array([v.angles for v in template.verify_attitudes], dtype=float)
                if stop else heldout_36())
    predictor = Predictor(dm, envelope, env_temps)
    bases = parse_candidates(candidates)
    taken = {_place(v.angles) for v in template.verify_attitudes}
    # A candidate set touching a held-out attitude's place would not hold it out.
    keep = [s[0] for s in reversal_sets(bases) if not any(_place(a) in taken for a in s)]
    if not keep:
        raise ProceduresInputError("--candidates: every candidate is at a held-out attitude")
    sets = reversal_sets(np.array(keep))
    cost = time_cost(template, bench, np.vstack(sets))
    if readings is None:
        design = select_readings(predictor, np.array(keep), readings_options, cost, targets,
                                 statistic)
    else:
        design = select(predictor, np.array(keep), readings, cost, targets, statistic)
    name = name or f"designed-{model}"
    u = design.u.summary(statistic)
    title = (f"Designed ({model}): {len(design.attitudes_deg)} attitudes x "
             f"{design.readings} readings, U(azimuth) {u['azimuth']:.3g} deg")
    body = procedure_body(name, title, template, design, deg_text, targets if stop else None)
    proc = parse_procedure(body, f"<designed {name}>")
    total, moves = estimate_s(proc, bench.kinematics, bench.chamber)
    where = ((f"the file's {envelope.shape[0]} held-out attitudes (where [stop] predicts U)"
              if stop else
              f"{envelope.shape[0]} held-out attitudes (calibration.designs.heldout_36)")
             + (f" at {', '.join(f'{t:g}' for t in env_temps)} deg C" if env_temps else ""))
    header = [
        f"# Designed by `magbench design --model {model}{' --stop' if stop else ''}` "
        "(calibration.design): "
        f"{len(design.bases_deg)} reversal sets",
        f"# chosen from {len(keep)} candidate sets ({candidates}) for the least bench time to",
        "# the target: " + ", ".join(f"U({q}) <= {v:g} deg" for q, v in targets.items())
        + f" ({statistic} over the envelope, k=2).",
        f"# Envelope: {where}.",
        f"# Noise assumed per reading: magnetometer {mag_noise_nt:g} nT, accelerometer "
        f"{acc_noise_ms2:g} m/s^2 (1 sigma); dip and alpha0 free"
        + (f"; degrees {deg_text}" if deg_text else "") + ".",
        "# Predicted U (k=2, deg; max / rms over the envelope): "
        + ", ".join(f"{q} {design.u.of(q, 'max'):.4f} / {design.u.of(q, 'rms'):.4f}"
                    for q in QUANTITIES),
        f"# Estimated duration on bench {bench.id}: {mmss(total)} (moves {mmss(moves)}); "
        f"condition number {design.condition:.3g}.",
        f"# Settle, acquisition rate, held-out attitudes from the built-in "
        f"{TEMPLATES[model]}.",
    ]
    if stop:
        header += [
            "# [stop]: the run stops acquiring once the same U (calibration part only, worst",
            "# held-out attitude, k=2), predicted from the fitted residual sigma after each",
            "# attitude, meets the targets and the held-out attitudes pass; the duration",
            "# above is that of the whole plan, an upper bound."]
    text = "\n".join(header) + "\n" + body
    proc = parse_procedure(text, f"<designed {name}>")
    return DesignedProcedure(design, proc, text, total, moves, where)


def check_stop(model: str, targets: dict[str, float], statistic: str) -> None:
    """Refuse, in one line, a [stop] a designed file could not carry."""
    if model != "room":
        raise ProceduresInputError("--stop: the stop rule works at room temperature only "
                                   "(--model room)")
    if statistic != "max":
        raise ProceduresInputError("--stop: the stop rule judges the worst held-out "
                                   "attitude; use --statistic max")
    flags = {"azimuth": "--target-u-az", "zenith": "--target-u-zen", "toolface": "--target-u-tf"}
    for q, v in targets.items():
        if q in flags and math.isfinite(v) and v > MAX_TARGET_U_DEG:
            raise ProceduresInputError(f"{flags[q]}: the stop rule takes a target up to "
                                       f"{MAX_TARGET_U_DEG:g} deg, got {v:g}")


def write_designed(out: str | Path, text: str, inputs: list[tuple[str, str | Path]],
                   force: bool) -> Path:
    """Write the procedure atomically; never over an input; not over any file unless
    `force`."""
    from procedures.outputs import write_atomic

    return write_atomic(out, text, inputs, exclusive=not force)
