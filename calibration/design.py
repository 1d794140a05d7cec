"""Designed attitude sets: predicted uncertainty of a set before anything moves, and a
greedy (plus exchange) choice of the attitudes that reach a target uncertainty in the
least bench time.

The fitter's covariance is ``sigma^2 (J^T J)^-1`` with ``J`` the Jacobian of the
per-attitude problem (`calibration.triad_problem`); ``J^T J`` is a sum over attitudes, so
the Fisher information of a set is the sum of its attitudes' informations (each a
rank-3 term per temperature: ``n / sigma^2 J_a^T J_a`` for ``n`` readings) and is
predicted at the ideal probe (K = I, o = 0, the bench's nominal dip and alpha0) without
readings or refits. The same Jacobian code as the fitter's, so the two agree by
construction up to the fitter's estimated noise and its solution point.

From the covariance the predicted U (k=2) of azimuth, zenith angle and toolface follows at
each attitude of an operating envelope (held-out attitudes, and temperatures for a thermal
model) by the delta method: the error at a held-out attitude of the estimated correction
is linear in the parameter errors. Azimuth and toolface are left out within
`calibration.verify.VERTICAL_DEG` of vertical, as verification does. A design is judged
by the max (default) or the RMS over the envelope of the per-attitude U.

Candidates are whole reversal sets: an attitude with its azimuth reversal (alpha + 180)
and its zenith reversal (180 - theta, phi + 180), closed under both (four attitudes), so
every chosen attitude keeps the partners that separate offsets from alpha0 and
misalignment (DOMAIN.md). A design without them is refused.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.azimuth import wrap_pi
from calibration.errors import CalibrationInputError
from calibration.fit import parse_free
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.thermal import T_REF_C, Degrees
from calibration.triad_problem import TriadProblem, make_problem
from calibration.verify import VERTICAL_DEG, angle_errors

FloatArray = NDArray[np.float64]

QUANTITIES = ("azimuth", "zenith", "toolface")
STATISTICS = ("max", "rms")
REVERSALS = ("azimuth", "zenith")
COVERAGE_K = 2.0
#: Largest condition number (column-scaled Jacobian, as `fit` reports it) a design may
#: have: the standard 36 has 1.0, quick-12 about 3; beyond this a parameter is barely seen.
MAX_CONDITION = 30.0
#: Weak prior information (relative to one candidate's mean diagonal) that keeps the
#: covariance finite while the greedy choice is still below an identifiable set.
_PRIOR = 1e-9
#: Most drops or swaps the exchange pass makes after the greedy choice.
EXCHANGE_MOVES = 8
#: How a time cost is asked: seconds of bench time for a set of attitudes (m, 3) deg at
#: `readings` readings per attitude (the caller's kinematics, settle and acquisition).
TimeCost = Callable[[FloatArray, int], float]


class DesignInputError(CalibrationInputError):
    """A design request that cannot be met (one line)."""


class TargetUnreachableError(DesignInputError):
    """No subset of the candidates reaches the target; the message says the best U."""


@dataclass(frozen=True)
class DesignModel:
    """What a design is predicted for: the bench's field and nominal alpha0, the free bench
    quantities, the per-reading noise (1 sigma), and for a thermal model the fit plateaus'
    temperatures and the polynomial degrees (`plateaus_c` empty: room temperature)."""

    reference: FieldReference
    mag_noise_nt: float = 10.0
    acc_noise_ms2: float = 0.002
    free: tuple[str, ...] = ("dip", "alpha0")
    alpha0_deg: float = 0.0
    degrees: Degrees = field(default_factory=Degrees)
    plateaus_c: tuple[float, ...] = ()
    t_ref_c: float = T_REF_C

    def __post_init__(self) -> None:
        for name in ("mag_noise_nt", "acc_noise_ms2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DesignInputError(f"{name}: expected a positive noise, got {v}")
        object.__setattr__(self, "free", parse_free(self.free))
        temps = tuple(float(t) for t in self.plateaus_c)
        if not all(math.isfinite(t) for t in temps):
            raise DesignInputError(f"plateaus_c: expected temperatures in deg C, got {temps}")
        object.__setattr__(self, "plateaus_c", temps)
        if not temps and not self.degrees.constant:
            raise DesignInputError("degrees: a temperature model needs plateaus_c")

    @property
    def temperatures_c(self) -> tuple[float, ...]:
        """Where each attitude is read: every fit plateau, or the reference temperature."""
        return self.plateaus_c or (self.t_ref_c,)


@dataclass(frozen=True)
class Information:
    """Fisher information of both triads' parameters (magnetometer with its free bench
    quantities; accelerometer). Additive: the information of a set is the sum."""

    mag: FloatArray
    acc: FloatArray

    def __add__(self, other: Information) -> Information:
        return Information(self.mag + other.mag, self.acc + other.acc)

    def __sub__(self, other: Information) -> Information:
        return Information(self.mag - other.mag, self.acc - other.acc)

    def scaled(self, factor: float) -> Information:
        """The information of `factor` times the readings."""
        return Information(self.mag * factor, self.acc * factor)


def scaled_inverse(info: FloatArray) -> FloatArray:
    """inv(info), scaled to unit diagonal first (dT^k columns, and K's and the offsets',
    span many decades)."""
    d = np.diag(info)
    s = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
    return np.asarray(s[:, None] * np.linalg.inv(info * np.outer(s, s)) * s, np.float64)


def _condition(info: FloatArray) -> float:
    """Condition number of the column-scaled Jacobian: sqrt of the scaled information's."""
    d = np.diag(info)
    if np.any(d <= 0):
        return math.inf
    s = 1.0 / np.sqrt(d)
    w = np.linalg.eigvalsh(info * np.outer(s, s))
    return math.inf if w[0] <= 0 else float(math.sqrt(w[-1] / w[0]))


@dataclass(frozen=True)
class PredictedU:
    """Predicted U (k=2, deg) per envelope point and quantity (NaN: azimuth or toolface
    near vertical, not defined)."""

    azimuth: FloatArray
    zenith: FloatArray
    toolface: FloatArray

    def per_point(self, quantity: str) -> FloatArray:
        """The per-point U of one quantity."""
        if quantity not in QUANTITIES:
            raise DesignInputError(
                f"quantity: expected one of {', '.join(QUANTITIES)}, got {quantity!r}"
            )
        return np.asarray(getattr(self, quantity), dtype=np.float64)

    def of(self, quantity: str, statistic: str = "max") -> float:
        """Max or RMS over the envelope of one quantity's per-point U (deg)."""
        u = self.per_point(quantity)
        u = u[np.isfinite(u)]
        if u.size == 0:
            return math.nan
        return float(u.max()) if statistic == "max" else float(np.sqrt(np.mean(u**2)))

    def summary(self, statistic: str = "max") -> dict[str, float]:
        """{quantity: U} over the envelope."""
        return {q: self.of(q, statistic) for q in QUANTITIES}


def _angles(a: ArrayLike, what: str) -> FloatArray:
    x = np.asarray(a, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] == 0:
        raise DesignInputError(f"{what}: expected rows of (alpha, theta, phi) deg, got "
                               f"shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise DesignInputError(f"{what}: angles must be finite numbers")
    bad = np.flatnonzero((x[:, 1] < 0) | (x[:, 1] > 180))
    if bad.size:
        raise DesignInputError(f"{what}: row {bad[0] + 1}: theta {x[bad[0], 1]:g} deg is "
                               "outside 0..180")
    out = x.copy()
    out[:, 0] %= 360.0
    out[:, 2] %= 360.0
    return np.asarray(out, dtype=np.float64)


def _key(a: float, t: float, p: float) -> tuple[float, float, float]:
    return (round(a % 360.0, 6) % 360.0 + 0.0, round(t, 6) + 0.0, round(p % 360.0, 6) % 360.0 + 0.0)


def partners(att: Sequence[float], kinds: Sequence[str] = REVERSALS) -> list[tuple[float, ...]]:
    """An attitude (deg) and its reversal partners, closed under the given reversals."""
    out = [tuple(float(v) for v in att)]
    if "azimuth" in kinds:
        out += [((a + 180.0) % 360.0, t, p) for a, t, p in list(out)]
    if "zenith" in kinds:
        out += [(a, 180.0 - t, (p + 180.0) % 360.0) for a, t, p in list(out)]
    seen: dict[tuple[float, float, float], tuple[float, ...]] = {}
    for x in out:
        seen.setdefault(_key(*x), x)
    return list(seen.values())


def reversal_sets(bases_deg: ArrayLike, kinds: Sequence[str] = REVERSALS
                  ) -> list[FloatArray]:
    """Each base attitude's reversal set, without repeats (a base that is another's
    partner gives the same set)."""
    bases = _angles(bases_deg, "candidates")
    sets: list[FloatArray] = []
    seen: set[frozenset[tuple[float, float, float]]] = set()
    for b in bases:
        members = partners(b, kinds)
        k = frozenset(_key(*m) for m in members)
        if k not in seen:
            seen.add(k)
            sets.append(np.array(members, dtype=float))
    return sets


def check_reversals(attitudes_deg: ArrayLike, kinds: Sequence[str] = REVERSALS) -> None:
    """Refuse a design in which an attitude lacks one of its reversal partners."""
    atts = _angles(attitudes_deg, "design")
    keys = {_key(*a) for a in atts}
    names = {"azimuth": "azimuth reversal (alpha + 180)",
             "zenith": "zenith reversal (180 - theta, phi + 180)"}
    for a, t, p in atts:
        for kind in kinds:
            q = partners((a, t, p), (kind,))[-1]
            if _key(*q) not in keys:
                raise DesignInputError(
                    f"design: attitude (alpha {a:g}, theta {t:g}, phi {p:g}) lacks its "
                    f"{names[kind]} partner (alpha {q[0]:g}, theta {q[1]:g}, phi {q[2]:g}); "
                    "without reversal pairs the offsets cannot be told from alpha0 and the "
                    "misalignments"
                )


def angle_error_gradients(
    alpha: FloatArray, theta: FloatArray, phi: FloatArray, alpha0: float, b3: FloatArray,
    a3: FloatArray | None, reference: FieldReference,
) -> tuple[FloatArray, FloatArray | None]:
    """d(azimuth, zenith, toolface error)/d(b3) and /d(a3), each (n, 3 errors, 3
    components) in rad per nT and per m/s^2, at field ``b3`` and gravity ``a3`` (n, 3) of
    attitudes (alpha, theta, phi) rad: central differences of `verify.angle_errors` in one
    vectorised call (NaN where it leaves an error undefined, e.g. azimuth near vertical).
    Without ``a3`` the commanded theta and phi are used, as verification does, and the
    gravity gradient is None."""
    hb, hg = 1e-6 * reference.total_nt, 1e-6 * reference.gravity
    E = np.vstack([np.eye(3), -np.eye(3)])[:, None, :]  # (6, 1, 3): +h, then -h, per axis
    if a3 is None:
        B, G = b3 + hb * E, None
    else:
        zeros = np.zeros((6, 1, 3))
        B = b3 + np.concatenate([hb * E, zeros])  # rows 0-5 move b3, rows 6-11 move a3
        G = a3 + np.concatenate([zeros, hg * E])
    # the attitudes broadcast to the perturbed rows: without a3, angle_errors shapes its
    # undefined zenith and toolface errors as alpha
    alpha, theta, phi = np.broadcast_arrays(alpha, theta, phi, B[..., 0])[:3]
    e = angle_errors(alpha, theta, phi, B, G, alpha0, reference.total_nt, reference.dip)
    err = np.radians(np.stack([e.azimuth, e.zenith, e.toolface], axis=-1))

    def slope(rows: slice, h: float) -> FloatArray:
        up, dn = err[rows][:3], err[rows][3:6]
        return np.asarray(np.moveaxis(wrap_pi(up - dn) / (2.0 * h), 0, -1), np.float64)

    d_b = slope(slice(0, 6), hb)
    return d_b, None if a3 is None else slope(slice(6, 12), hg)


class Predictor:
    """Per-attitude information and envelope gradients for one model: built once, then
    any subset and number of readings is a sum and a small inverse."""

    def __init__(self, model: DesignModel, envelope_deg: ArrayLike,
                 envelope_temps_c: Sequence[float] | None = None) -> None:
        self.model = model
        self.envelope = _angles(envelope_deg, "envelope")
        temps = tuple(envelope_temps_c) if envelope_temps_c else model.temperatures_c
        self.envelope_temps_c = tuple(float(t) for t in temps)
        self.terms = model.degrees.terms()
        # The gradients need the term layout and bench columns of the problems.
        probe = self._problems(self.envelope[:1])
        self.mag_names = probe[0].param_names()
        self.acc_names = probe[1].param_names()
        self._grad = self._gradients()

    # -- information --------------------------------------------------------------
    def _problems(self, atts: FloatArray) -> tuple[TriadProblem, TriadProblem]:
        """Both triads' problems with one reading per attitude and fit temperature."""
        temps = np.array(self.model.temperatures_c)
        m, q = atts.shape[0], temps.size
        rep = np.repeat(atts, q, axis=0)
        temp = np.tile(temps, m)
        ids = np.repeat(np.arange(m), q)
        zeros = np.zeros((m * q, 3))
        r = Readings.from_degrees(rep[:, 0], rep[:, 1], rep[:, 2], zeros, zeros, temp,
                                  attitude_id=ids)
        dt = None if self.model.degrees.constant else temp - self.model.t_ref_c
        a0 = math.radians(self.model.alpha0_deg)
        ref = self.model.reference
        mag = make_problem("magnetometer", zeros, r, ref, self.model.free, a0, self.terms, dt)
        acc = make_problem("accelerometer", zeros, r, ref, (), 0.0, self.terms, dt)
        return mag, acc

    def per_attitude(self, attitudes_deg: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Information of one reading at each attitude (and each fit temperature):
        magnetometer (m, p, p) and accelerometer (m, pa, pa)."""
        atts = _angles(attitudes_deg, "attitudes")
        out = []
        for tri, sigma in zip(self._problems(atts),
                              (self.model.mag_noise_nt, self.model.acc_noise_ms2), strict=True):
            J = tri.jac_means(tri.x_nominal())
            J = J.reshape(tri.n_att, -1, tri.p) / sigma
            # make_problem orders attitudes by id; ids are 0..m-1 in the given order.
            out.append(np.einsum("arp,arq->apq", J, J))
        return out[0], out[1]

    def information(self, attitudes_deg: ArrayLike, readings: int) -> Information:
        """Information of `readings` readings at each attitude (and fit temperature)."""
        mag, acc = self.per_attitude(attitudes_deg)
        return Information(mag.sum(axis=0), acc.sum(axis=0)).scaled(float(readings))

    # -- uncertainty ----------------------------------------------------------------
    def _gradients(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """d(error)/d(parameters) per envelope point: {quantity: (mag (n, p), acc (n, pa))}.

        At the ideal probe the corrected vectors are ``b = v3 - dK v3 - do`` (M = I), so
        the error's gradient in a coefficient of ``dT^k`` in ``K_ij`` (``o_i``: j = 3) is
        ``-d(error)/d b_i [v3, 1]_j dT^k``; the azimuth is referenced to ``alpha +
        alpha0_est`` (gradient -1 in alpha0), the dip enters nothing."""
        env = self.envelope
        temps = np.array(self.envelope_temps_c)
        pts = np.repeat(env, temps.size, axis=0)
        dts = np.tile(temps - self.model.t_ref_c, env.shape[0])
        a, t, p = np.radians(pts).T
        ref = self.model.reference
        C = dcm(a + math.radians(self.model.alpha0_deg), t, p)
        b = C @ ref.field_vector()
        g = C @ ref.gravity_vector()

        d_b, d_g = angle_error_gradients(a, t, p, math.radians(self.model.alpha0_deg), b, g, ref)
        assert d_g is not None
        vertical = (np.degrees(t) < VERTICAL_DEG) | (np.degrees(t) > 180.0 - VERTICAL_DEG)
        result: dict[str, tuple[FloatArray, FloatArray]] = {}
        for qi, quantity in enumerate(QUANTITIES):
            grads = []
            for vec, dd, names in ((b, d_b, self.mag_names), (g, d_g, self.acc_names)):
                aug = np.hstack([vec, np.ones((vec.shape[0], 1))])
                G = np.zeros((pts.shape[0], len(names)))
                for m, term in enumerate(self.terms):
                    G[:, m] = -dd[:, qi, term.row] * aug[:, term.col] * dts**term.power
                if quantity == "azimuth" and names is self.mag_names:
                    for k, bench_name in enumerate(self.model.free):
                        if bench_name == "alpha0":
                            G[:, len(self.terms) + k] = -1.0
                if quantity != "zenith":
                    G[vertical] = np.nan
                grads.append(G)
            result[quantity] = (grads[0], grads[1])
        return result

    def u(self, info: Information) -> PredictedU:
        """Predicted U (k=2, deg) at every envelope point from the information of a set."""
        cm, ca = self.covariance(info)
        out = {}
        for q in QUANTITIES:
            gm, ga = self._grad[q]
            var = np.sum((gm @ cm) * gm, axis=1) + np.sum((ga @ ca) * ga, axis=1)
            out[q] = COVERAGE_K * np.degrees(np.sqrt(np.clip(var, 0.0, None)))
        return PredictedU(out["azimuth"], out["zenith"], out["toolface"])

    def covariance(self, info: Information) -> tuple[FloatArray, FloatArray]:
        """Predicted covariance of both triads' parameters (`mag_names`, `acc_names`)."""
        return scaled_inverse(info.mag), scaled_inverse(info.acc)

    def condition(self, info: Information) -> float:
        """The worse of both triads' condition numbers (column-scaled, as `fit` reports)."""
        return max(_condition(info.mag), _condition(info.acc))

    def weakest(self, info: Information, max_condition: float = MAX_CONDITION) -> list[str]:
        """The parameters with weight in the least-determined direction of each triad whose
        condition number is above `max_condition`."""
        names: list[str] = []
        for F, labels in ((info.mag, self.mag_names), (info.acc, self.acc_names)):
            if _condition(F) > max_condition:
                d = np.diag(F)
                s = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
                vec = np.abs(np.linalg.eigh(F * np.outer(s, s))[1][:, 0])
                names += [labels[j] for j in np.flatnonzero(vec > 0.3 * vec.max())]
        return names


@dataclass(frozen=True)
class Evaluation:
    """A design's predicted figures: U per point, the condition number, the information."""

    u: PredictedU
    condition: float
    info: Information


def evaluate(predictor: Predictor, attitudes_deg: ArrayLike, readings: int,
             kinds: Sequence[str] = REVERSALS, max_condition: float = MAX_CONDITION
             ) -> Evaluation:
    """Predicted U of a given design; refused without its reversal pairs or when a
    parameter is not identifiable (condition above `max_condition`), naming them."""
    atts = _angles(attitudes_deg, "design")
    check_reversals(atts, kinds)
    _check_readings(readings)
    info = predictor.information(atts, readings)
    cond = predictor.condition(info)
    if not cond <= max_condition:
        weak = ", ".join(predictor.weakest(info, max_condition)) or "the parameters"
        raise DesignInputError(
            f"design: the {atts.shape[0]} attitudes cannot separate {weak} (condition "
            f"number {cond:.3g}, at most {max_condition:g}); add reversal sets at more "
            "zenith angles and toolfaces"
        )
    return Evaluation(predictor.u(info), cond, info)


def _check_readings(readings: int) -> None:
    if isinstance(readings, bool) or not isinstance(readings, int | np.integer) or readings < 1:
        raise DesignInputError(f"readings: expected a positive whole number, got {readings!r}")


@dataclass(frozen=True)
class Design:
    """A chosen design: its reversal sets' attitudes (deg), readings per attitude, the
    predicted U over the envelope, the time the caller's cost gives, the condition."""

    attitudes_deg: FloatArray
    bases_deg: FloatArray  # the first attitude of each reversal set, in choice order
    readings: int
    u: PredictedU
    statistic: str
    time_s: float
    condition: float
    steps: tuple[tuple[int, float, float], ...]  # (sets, U of the first target, seconds)


def _targets(target_deg: Mapping[str, float]) -> dict[str, float]:
    out = {}
    for q, v in target_deg.items():
        if q not in QUANTITIES:
            raise DesignInputError(f"target: unknown quantity {q!r}; expected "
                                   f"{', '.join(QUANTITIES)}")
        if not (math.isfinite(v) and v > 0):
            raise DesignInputError(f"target: U({q}) must be a positive number of degrees, "
                                   f"got {v}")
        out[q] = float(v)
    if not out:
        raise DesignInputError("target: give at least one target U (azimuth, zenith or "
                               "toolface)")
    return out


def select(
    predictor: Predictor,
    candidates_deg: ArrayLike,
    readings: int,
    time_cost: TimeCost,
    target_deg: Mapping[str, float],
    statistic: str = "max",
    kinds: Sequence[str] = REVERSALS,
    max_condition: float = MAX_CONDITION,
) -> Design:
    """The reversal sets of the candidates that reach every target U (k=2, deg; max or
    RMS over the envelope) in the least bench time by `time_cost`.

    Greedy: add the set with the largest fall of the worst target ratio (U / target) per
    second of added time (the log-determinant gain per second until the set is
    identifiable); then an exchange pass swaps or drops sets while the targets still hold
    and the time falls. Refused with the best U reachable when even every candidate
    together misses a target."""
    targets = _targets(target_deg)
    if statistic not in STATISTICS:
        raise DesignInputError(f"statistic: expected max or rms, got {statistic!r}")
    _check_readings(readings)
    sets = reversal_sets(candidates_deg, kinds)
    mag1, acc1 = predictor.per_attitude(np.vstack(sets))
    infos: list[Information] = []
    k = 0
    for s in sets:
        n = s.shape[0]
        infos.append(Information(mag1[k:k + n].sum(0), acc1[k:k + n].sum(0)).scaled(readings))
        k += n
    total = infos[0]
    for extra in infos[1:]:
        total = total + extra
    best_u = predictor.u(total)
    if predictor.condition(total) > max_condition:
        weak = ", ".join(predictor.weakest(total, max_condition)) or "the parameters"
        raise DesignInputError(f"candidates: even all {len(sets)} reversal sets together "
                               f"cannot separate {weak}; add zenith angles and toolfaces")
    missed = {q: best_u.of(q, statistic) for q, v in targets.items()
              if best_u.of(q, statistic) > v}
    if missed:
        shown = ", ".join(f"U({q}) {u:.4g} deg (target {targets[q]:g})"
                          for q, u in missed.items())
        raise TargetUnreachableError(
            f"target unreachable with these candidates at {readings} readings per attitude: "
            f"all {len(sets)} reversal sets together give at best {shown} ({statistic} over "
            "the envelope); add readings or candidates"
        )
    prior = Information(np.diag(np.diag(total.mag)) * _PRIOR / len(sets),
                        np.diag(np.diag(total.acc)) * _PRIOR / len(sets))

    def info_of(chosen: Sequence[int]) -> Information:
        acc = prior
        for i in chosen:
            acc = acc + infos[i]
        return acc

    def ratio(info: Information) -> float:
        u = predictor.u(info)
        return max(u.of(q, statistic) / v for q, v in targets.items())

    def ok(info: Information) -> bool:
        return predictor.condition(info) <= max_condition and ratio(info) <= 1.0

    def cost(chosen: Sequence[int]) -> float:
        if not chosen:
            return 0.0
        return float(time_cost(np.vstack([sets[i] for i in chosen]), readings))

    def logdet(info: Information) -> float:
        out = 0.0
        for F in (info.mag, info.acc):
            d = np.diag(F)
            s = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
            out += float(np.linalg.slogdet(F * np.outer(s, s))[1] + 2.0 * np.log(1 / s).sum())
        return out

    chosen: list[int] = []
    info = prior
    t_now = 0.0
    steps: list[tuple[int, float, float]] = []
    first = next(iter(targets))
    while not ok(info):
        identifiable = predictor.condition(info) <= max_condition
        here = ratio(info) if identifiable else logdet(info)
        best: tuple[float, int, Information, float] | None = None
        for i in range(len(sets)):
            if i in chosen:
                continue
            trial = info + infos[i]
            dt = max(cost([*chosen, i]) - t_now, 1e-3)
            gain = (here - ratio(trial)) if identifiable else (logdet(trial) - here)
            score = gain / dt
            if best is None or score > best[0]:
                best = (score, i, trial, dt)
        assert best is not None  # the union of all sets meets the targets (checked above)
        chosen.append(best[1])
        info = best[2]
        t_now = cost(chosen)
        steps.append((len(chosen), predictor.u(info).of(first, statistic), t_now))
    # Exchange: drop, then swap, while the targets hold and the time falls (a bounded
    # number of moves: each costs a pass over the candidates).
    improved = True
    moves = 0
    while improved and moves < EXCHANGE_MOVES:
        improved = False
        moves += 1
        for j in range(len(chosen)):
            rest = chosen[:j] + chosen[j + 1:]
            if rest and ok(info_of(rest)):
                chosen, t_now, improved = rest, cost(rest), True
                break
            for i in range(len(sets)):
                if i in chosen:
                    continue
                swap = rest + [i]
                t_swap = cost(swap)
                # A gain under 0.1 % is noise in the tour estimate, not worth a round.
                if t_swap < t_now * (1.0 - 1e-3) and ok(info_of(swap)):
                    chosen, t_now, improved = swap, t_swap, True
                    break
            if improved:
                break
    final = info_of(chosen) - prior
    atts = np.vstack([sets[i] for i in chosen])
    return Design(
        attitudes_deg=atts,
        bases_deg=np.array([sets[i][0] for i in chosen]),
        readings=int(readings),
        u=predictor.u(final),
        statistic=statistic,
        time_s=t_now,
        condition=predictor.condition(final),
        steps=tuple(steps),
    )


def select_readings(
    predictor: Predictor,
    candidates_deg: ArrayLike,
    readings_options: Sequence[int],
    time_cost: TimeCost,
    target_deg: Mapping[str, float],
    statistic: str = "max",
    kinds: Sequence[str] = REVERSALS,
    max_condition: float = MAX_CONDITION,
) -> Design:
    """`select` at each number of readings per attitude; the design with the least time.
    Refused (the best U reachable at the most readings) when none reaches the target."""
    best: Design | None = None
    last: TargetUnreachableError | None = None
    for n in sorted(set(readings_options)):
        try:
            d = select(predictor, candidates_deg, n, time_cost, target_deg, statistic, kinds,
                       max_condition)
        except TargetUnreachableError as exc:
            last = exc
            continue
        if best is None or d.time_s < best.time_s:
            best = d
    if best is None:
        assert last is not None
        raise last
    return best
