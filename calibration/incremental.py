"""An incremental fit: one attitude's readings at a time, cheap enough to run after each.

The room-temperature problem of `calibration.fit` compresses exactly to per-attitude means
(`calibration.triad_problem`): attitude ``a`` contributes three residual rows
``r_a = sqrt(n_a) (mean_a - K v3_a - o)`` and their Jacobian ``J_a`` (3 x p). This keeps the
information ``H = sum J_a^T J_a`` and ``g = sum J_a^T r_a`` at a linearisation point, so
an attitude costs one 3 x p Jacobian and a p x p solve (p = 14 for the magnetometer with
dip and alpha0 free, 12 for the accelerometer). The model is linear in K and o; only the
bench quantities (dip, alpha0) make it nonlinear, so the information is rebuilt at the
new solution (every attitude's rows, one vectorised pass) only when the solution has
moved from the linearisation point enough for the dropped second-order terms to matter
(`RELINEARISE_NOISE`); the accelerometer's problem is linear and never is.

After each attitude: both triads' parameters and covariances, and the predicted expanded
uncertainty (k=2) of azimuth, zenith angle and toolface over an envelope of attitudes
(the procedure's held-out ones): the part of a corrected attitude's error that comes from
the calibration's own parameter uncertainty, propagated to the worst attitude of the
envelope. Before the attitudes can separate every parameter the answer is "not yet
identifiable" with the reason, never a number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.design import angle_error_gradients, scaled_inverse
from calibration.errors import CalibrationInputError
from calibration.fit import parse_free, start_solution, unidentified
from calibration.kinematics import dcm, field_vector
from calibration.reference import FieldReference
from calibration.result import COVERAGE_K
from calibration.thermal import Degrees
from calibration.triad_problem import _S as DCZ  # d/da Cz(a) = Cz(a) @ DCZ
from calibration.triad_problem import TriadProblem
from calibration.verify import VERTICAL_DEG

FloatArray = NDArray[np.float64]

#: rebuild the information when the second-order terms the linearisation drops (about
#: T |d bench| (|d bench| + |d K|) on a residual row weighted by sqrt(n)) would reach this
#: fraction of the noise sigma of a row: the solution is then biased by less than about
#: that fraction of its standard uncertainty (tests/test_incremental.py checks it)
RELINEARISE_NOISE = 0.01
#: Gauss-Newton passes at most when rebuilding (the model is nearly linear: 2-3 suffice)
MAX_PASSES = 8
SHOWN_NAMES = 4  # parameters a "not yet identifiable" reason names (then "and N more")


@dataclass(frozen=True)
class TriadEstimate:
    """One triad's current solution: x = [K row-major, o, free bench quantities], its
    covariance, residual sigma (raw units) and names."""

    name: str
    x: FloatArray
    cov: FloatArray
    sigma: float
    names: tuple[str, ...]

    @property
    def K(self) -> FloatArray:
        return np.asarray(self.x[:9].reshape(3, 3))

    @property
    def offset(self) -> FloatArray:
        return np.asarray(self.x[9:12])

    @property
    def std(self) -> FloatArray:
        return np.asarray(np.sqrt(np.clip(np.diag(self.cov), 0.0, None)))

    def value(self, name: str) -> float:
        """A free bench quantity (rad) by name ("dip", "alpha0")."""
        return float(self.x[self.names.index(name)])


@dataclass(frozen=True)
class Prediction:
    """The fit after `after_attitudes` attitudes: not yet identifiable (why, in `reason`),
    or the estimates and the predicted U (k=2, degrees, worst over the envelope; None
    where undefined, e.g. toolface without an accelerometer)."""

    after_attitudes: int
    identifiable: bool
    reason: str
    magnetometer: TriadEstimate | None = None
    accelerometer: TriadEstimate | None = None
    u_az_deg: float | None = None
    u_zen_deg: float | None = None
    u_tf_deg: float | None = None
    relinearised: bool = False


class _Triad:
    """One triad's information at a linearisation point, attitude by attitude."""

    def __init__(self, name: str, ref: FieldReference, bench: tuple[str, ...],
                 alpha0: float) -> None:
        self.name, self.ref, self.bench, self.alpha0 = name, ref, bench, alpha0
        self.terms = Degrees().terms()
        self.p = len(self.terms) + len(bench)
        self.names = tuple(t.label(name) for t in self.terms) + bench
        self.angles: list[tuple[float, float, float]] = []
        self.counts: list[int] = []
        self.means: list[FloatArray] = []
        self.within = 0.0  # readings' SS about their attitude means: no model changes it
        self.n_readings = 0
        self.x_lin: FloatArray | None = None  # None until the first solution
        self.H = np.zeros((self.p, self.p))
        self.g = np.zeros(self.p)
        self.rr = 0.0
        self.x: FloatArray | None = None
        self.cov: FloatArray | None = None
        self.sigma = math.nan

    def problem(self, last: bool = False) -> TriadProblem:
        """The compressed problem over the attitudes so far (or the last one only)."""
        k = len(self.angles) - 1 if last else 0
        ang = np.asarray(self.angles[k:], dtype=float)
        n = np.asarray(self.counts[k:], dtype=float)
        mean = np.asarray(self.means[k:], dtype=float)
        m = ang.shape[0]
        root = np.sqrt(n)
        return TriadProblem(
            self.name, mean, np.arange(m, dtype=np.int64), ang, root.reshape(m, 1, 1),
            (root[:, None] * mean).reshape(m, 1, 3), 0.0, np.zeros(m), self.terms, self.ref,
            self.bench, self.ref.dip, self.alpha0,
        )

    def add(self, angles: tuple[float, float, float], raw: FloatArray) -> None:
        mean = raw.mean(axis=0)
        self.angles.append(angles)
        self.counts.append(int(raw.shape[0]))
        self.means.append(mean)
        self.within += float(np.sum((raw - mean) ** 2))
        self.n_readings += int(raw.shape[0])
        if self.x_lin is not None:
            J, r = self._rows(angles, mean, raw.shape[0], self.x_lin)
            self.H += J.T @ J
            self.g += J.T @ r
            self.rr += float(r @ r)

    def _rows(self, angles: tuple[float, float, float], mean: FloatArray, n: int,
              x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One attitude's compressed residual rows sqrt(n) (mean - K v3 - o) and their
        Jacobian at `x`: TriadProblem's res_means and jac_means for a single attitude,
        written out (building a problem per attitude costs more than the update)."""
        dip, a0 = self.ref.dip, self.alpha0
        for k, name in enumerate(self.bench):
            if name == "dip":
                dip = float(x[12 + k])
            else:
                a0 = float(x[12 + k])
        C = dcm(angles[0] + a0, angles[1], angles[2])
        if self.name == "accelerometer":
            t0 = self.ref.gravity_vector()
        else:
            t0 = field_vector(self.ref.total_nt, dip)
        v = C @ t0
        K = x[:9].reshape(3, 3)
        w = math.sqrt(n)
        J = np.zeros((3, self.p))
        for i in range(3):
            J[i, 3 * i: 3 * i + 3] = -w * v
        J[:, 9:12] = -w * np.eye(3)
        for k, name in enumerate(self.bench):
            if name == "dip":
                dv = C @ (self.ref.total_nt * np.array([-math.sin(dip), 0.0, math.cos(dip)]))
            else:
                dv = C @ (DCZ @ t0)
            J[:, 12 + k] = -w * (K @ dv)
        return J, w * (mean - K @ v - x[9:12])

    def rebuild(self, x: FloatArray) -> None:
        """The information of every attitude at `x` (one vectorised pass)."""
        tri = self.problem()
        self.x_lin = np.asarray(x, dtype=float).copy()
        J, r = tri.jac_means(self.x_lin), tri.res_means(self.x_lin)
        self.H, self.g, self.rr = J.T @ J, J.T @ r, float(r @ r)

    def rank_problem(self) -> list[str]:
        """Names of the parameters the attitudes so far cannot tell apart, judged as
        calibration.fit judges them (singular values of the column-scaled Jacobian at a
        nominal triad); checked only until the first solution (more attitudes only add)."""
        tri = self.problem()
        return unidentified(tri.jac_means(tri.x_nominal()), self.names)[0]

    def start(self) -> FloatArray:
        """The first solution, found as calibration.fit finds it (`fit.start_solution`)."""
        return start_solution(self.problem())[0]

    def solve(self) -> tuple[FloatArray, FloatArray]:
        """The Gauss-Newton step from the linearisation point and the inverse information
        (column-scaled first: the offsets' and K's columns differ by decades)."""
        Hinv = scaled_inverse(self.H)
        return -Hinv @ self.g, Hinv

    def update(self) -> bool:
        """Re-solve after an attitude; True when the information was rebuilt."""
        rebuilt = False
        if self.x_lin is None:
            self.rebuild(self.start())
            rebuilt = True
        step, Hinv = self.solve()
        for _ in range(MAX_PASSES):
            if not self._far(step):
                break
            assert self.x_lin is not None
            self.rebuild(self.x_lin + step)
            rebuilt = True
            step, Hinv = self.solve()
        assert self.x_lin is not None
        self.x = self.x_lin + step
        self.sigma = self._sigma(step)
        self.cov = self.sigma**2 * Hinv
        return rebuilt

    def _far(self, step: FloatArray) -> bool:
        """Whether the solution is far enough from the linearisation point to rebuild."""
        if not self.bench or self.x_lin is None:
            return False
        x = self.x_lin + step
        db = float(np.abs(x[-len(self.bench):] - self.x_lin[-len(self.bench):]).max())
        dk = float(np.abs(x[:9] - self.x_lin[:9]).max())
        dropped = self.ref.total_nt * db * (db + dk) * math.sqrt(max(self.counts))
        return dropped > RELINEARISE_NOISE * self._sigma(step)

    def _sigma(self, step: FloatArray) -> float:
        """Residual sigma at the linearised solution: |r + J step|^2 plus the within-
        attitude scatter over the degrees of freedom of every reading's component."""
        ss = self.rr + 2.0 * float(step @ self.g) + float(step @ self.H @ step) + self.within
        dof = 3 * self.n_readings - self.p
        return math.sqrt(max(ss, 0.0) / max(dof, 1))

    def estimate(self) -> TriadEstimate:
        assert self.x is not None and self.cov is not None
        return TriadEstimate(self.name, self.x.copy(), self.cov.copy(), self.sigma, self.names)


def _as_readings(x: ArrayLike | None, n: int | None, what: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] == 0 or (n is not None and a.shape[0] != n):
        raise CalibrationInputError(
            f"{what}: expected ({n if n is not None else 'n'}, 3) readings, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationInputError(f"{what}: readings must be finite numbers")
    return a


class IncrementalFit:
    """Fits K, o of the magnetometer (dip and alpha0 free by default) and the
    accelerometer from attitudes added one at a time; `add` returns the `Prediction`.

    `envelope_deg`: rows of (alpha, theta, phi) in degrees where U is predicted (the
    held-out attitudes); `alpha0_deg` the bench's azimuth zero (start or given value).
    """

    def __init__(self, reference: FieldReference, envelope_deg: ArrayLike,
                 free: Sequence[str] = ("dip", "alpha0"), *, alpha0_deg: float = 0.0,
                 fit_accelerometer: bool = True) -> None:
        bench = parse_free(tuple(free))
        env = np.asarray(envelope_deg, dtype=float).reshape(-1, 3)
        if env.shape[0] == 0 or not np.all(np.isfinite(env)):
            raise CalibrationInputError("envelope: expected one or more (alpha, theta, phi) "
                                        "rows in degrees")
        self.envelope = np.radians(env)
        self.reference = reference
        self.mag = _Triad("magnetometer", reference, bench, math.radians(alpha0_deg))
        self.acc = _Triad("accelerometer", reference, (), 0.0) if fit_accelerometer else None
        self.need = (12 + len(bench)) // 3 + 1  # as calibration.fit counts the fewest

    @property
    def n_attitudes(self) -> int:
        return len(self.mag.angles)

    def add(self, alpha_deg: float, theta_deg: float, phi_deg: float, mag: ArrayLike,
            acc: ArrayLike | None = None) -> Prediction:
        """One attitude's readings (raw nT and m/s^2, (n, 3) each); the fit after it."""
        angles = (math.radians(alpha_deg), math.radians(theta_deg), math.radians(phi_deg))
        if not all(math.isfinite(a) for a in angles):
            raise CalibrationInputError("attitude: angles must be finite degrees")
        m_raw = _as_readings(mag, None, "magnetometer")
        a_raw = None
        if self.acc is not None:
            if acc is None:
                raise CalibrationInputError("accelerometer: readings needed (ax, ay, az)")
            a_raw = _as_readings(acc, m_raw.shape[0], "accelerometer")
        self.mag.add(angles, m_raw)
        if self.acc is not None and a_raw is not None:
            self.acc.add(angles, a_raw)
        m = self.n_attitudes
        if m < self.need:
            return Prediction(m, False, f"not yet identifiable: {m} attitudes, at least "
                              f"{self.need} needed")
        # once identifiable, more attitudes only add information: checked until then
        missing = [] if self.mag.x is not None else self.mag.rank_problem() + (
            [] if self.acc is None else self.acc.rank_problem())
        if missing:
            shown = ", ".join(missing[:SHOWN_NAMES]) + (
                f" and {len(missing) - SHOWN_NAMES} more" if len(missing) > SHOWN_NAMES else "")
            return Prediction(m, False, "not yet identifiable: the attitudes so far cannot "
                              f"tell apart {shown}")
        rebuilt = self.mag.update()
        if self.acc is not None:
            rebuilt = self.acc.update() or rebuilt
        mag_e = self.mag.estimate()
        acc_e = None if self.acc is None else self.acc.estimate()
        u = predicted_u(mag_e, acc_e, self.reference, self.envelope)
        return Prediction(m, True, "", mag_e, acc_e, *u, relinearised=rebuilt)


def predicted_u(mag: TriadEstimate, acc: TriadEstimate | None, reference: FieldReference,
                envelope: FloatArray) -> tuple[float | None, float | None, float | None]:
    """U (k=2, degrees) of azimuth, zenith, toolface errors from the parameters' covariance,
    worst over `envelope` (rows alpha, theta, phi in rad), at readings the model predicts
    there. Azimuth and toolface skip attitudes within VERTICAL_DEG of vertical."""
    a, t, p = envelope.T
    dip = mag.value("dip") if "dip" in mag.names else reference.dip
    a0 = mag.value("alpha0") if "alpha0" in mag.names else 0.0
    b3 = dcm(a + a0, t, p) @ field_vector(reference.total_nt, dip)  # corrected = true
    a3 = dcm(a, t, p) @ reference.gravity_vector()
    k = envelope.shape[0]

    de_db, de_dg = angle_error_gradients(a, t, p, a0, b3, None if acc is None else a3,
                                         reference)

    def through(K: FloatArray, v: FloatArray, p_: int) -> FloatArray:
        """d(corrected vector)/dx of a triad at corrected value v: -M (dK v + do)."""
        M = np.linalg.inv(K)
        D = np.zeros((k, 3, p_))
        for i in range(3):
            D[:, i, 3 * i: 3 * i + 3] = v  # d(K v)_i / dK_ij = v_j
        D[:, :, 9:12] = np.eye(3)
        return np.asarray(-np.einsum("ij,kjp->kip", M, D))

    G_m = np.einsum("kqi,kip->kqp", de_db, through(mag.K, b3, mag.x.size))
    if "alpha0" in mag.names:
        G_m[:, 0, mag.names.index("alpha0")] -= 1.0  # the reference azimuth alpha + alpha0
    var = np.einsum("kqp,pr,kqr->kq", G_m, mag.cov, G_m)
    if acc is not None:
        assert de_dg is not None
        G_a = np.einsum("kqi,kip->kqp", de_dg, through(acc.K, a3, acc.x.size))
        var = var + np.einsum("kqp,pr,kqr->kq", G_a, acc.cov, G_a)
    vertical = (t < math.radians(VERTICAL_DEG)) | (t > math.radians(180.0 - VERTICAL_DEG))

    def worst(q: int, skip: NDArray[np.bool_]) -> float | None:
        v = var[~skip, q]
        return None if v.size == 0 else float(COVERAGE_K * math.degrees(math.sqrt(v.max())))

    none = np.zeros(k, dtype=bool)
    u_az = worst(0, vertical)
    if acc is None:
        return u_az, None, None
    return u_az, worst(1, none), worst(2, vertical)
