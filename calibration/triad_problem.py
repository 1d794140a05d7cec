"""One triad's least-squares problem: ``raw = K(dT) v3 + o(dT)`` at known attitudes.

The unknowns are the coefficients of the model's terms (`calibration.thermal.Term`) and
the free bench quantities (dip, alpha0). The model is linear in the coefficients, so at
given bench quantities it is closed-form least squares; the bench quantities make it
nonlinear. Readings that share an attitude and a temperature share their regressors, so
the problem over readings equals the one over their means weighted by the count: a
room-temperature fit works on per-attitude means, a thermal one (each reading with its
own temperature) on the readings themselves. With every degree 0 this is exactly the
12-parameter room-temperature problem: ``x = [K.ravel(), o, bench...]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.thermal import Term, model_at

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# d/da Cz(a) = Cz(a) @ _S
_S = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
DT_SCALE_C = 100.0  # internal scale of temperature differences (conditioning only)
EIG_RTOL = 1e-12  # directions of G below this (relative) carry no information


def _scaled_lstsq(A: FloatArray, y: FloatArray) -> FloatArray:
    """Least squares with unit-norm columns (dT^k columns span many decades)."""
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1.0
    x, *_ = np.linalg.lstsq(A / norms, y, rcond=None)
    return np.asarray(x / norms, dtype=np.float64)


@dataclass
class TriadProblem:
    """One triad's least-squares problem, compressed per attitude.

    At attitude ``a`` every reading shares ``v3``, so the readings' sum of squares is a
    quadratic form in ``beta_ai[k]``, the coefficient of ``dT^k`` in output ``i``'s
    prediction there: with ``G_a = sum phi phi^T`` over its readings (``phi = [dT^k]``)
    and ``h_a = sum phi raw``, ``SS_a = |t_a - L_a beta_a|^2 + const`` where
    ``L_a^T L_a = G_a`` (eigen-decomposition) and ``t_a`` solves ``L_a^T t_a = h_a``. The
    residual ``t - L beta`` is exact for least squares and has ``degree + 1`` rows per
    attitude instead of one per reading; at degree 0 it is ``sqrt(count) (mean - pred)``.
    """

    name: str
    raw: FloatArray  # (N, 3)
    idx: IntArray  # (N,) attitude index 0..m-1
    angles: FloatArray  # (m, 3) alpha, theta, phi rad
    L: FloatArray  # (m, q, D + 1)
    t: FloatArray  # (m, q, 3)
    within: float  # SS of the readings minus |t|^2: the part no model changes
    dt_read: FloatArray  # (N,) T - T_ref per reading
    terms: tuple[Term, ...]
    ref: FieldReference
    bench: tuple[str, ...]  # free bench quantities, in parameter order
    dip0: float
    alpha00: float

    def __post_init__(self) -> None:
        D = self.L.shape[2]
        # Per output row i: which coefficients, their column of [v3, 1], their power.
        self._rows = []
        for i in range(3):
            sel = np.array([m for m, t in enumerate(self.terms) if t.row == i], dtype=np.int64)
            cols = np.array([self.terms[m].col for m in sel], dtype=np.int64)
            pw = np.array([self.terms[m].power for m in sel], dtype=np.int64)
            onehot = np.zeros((sel.size, D))
            onehot[np.arange(sel.size), pw] = 1.0
            self._rows.append((sel, cols, pw, onehot))
        self._kmask = np.array([t.col < 3 for t in self.terms])
        self._P = self.dt_read[:, None] ** np.arange(D)[None, :]  # (N, D) powers per reading

    @property
    def n_att(self) -> int:
        return int(self.angles.shape[0])

    @property
    def n_terms(self) -> int:
        return len(self.terms)

    @property
    def p(self) -> int:
        return self.n_terms + len(self.bench)

    def bench_values(self, x: FloatArray) -> tuple[float, float]:
        dip, a0 = self.dip0, self.alpha00
        for k, name in enumerate(self.bench):
            if name == "dip":
                dip = float(x[self.n_terms + k])
            else:
                a0 = float(x[self.n_terms + k])
        return dip, a0

    def vectors(self, dip: float, alpha0: float) -> tuple[FloatArray, list[FloatArray]]:
        """v3 per attitude (m, 3) and its derivative per free bench quantity."""
        a, t, p = self.angles.T
        C = dcm(a + alpha0, t, p)
        if self.name == "accelerometer":
            return C @ self.ref.gravity_vector(), []
        T = self.ref.total_nt
        t0 = T * np.array([math.cos(dip), 0.0, math.sin(dip)])
        V = C @ t0
        d: list[FloatArray] = []
        for name in self.bench:
            if name == "dip":
                d.append(C @ (T * np.array([-math.sin(dip), 0.0, math.cos(dip)])))
            else:
                d.append(C @ (_S @ t0))
        return V, d

    @staticmethod
    def _aug(V: FloatArray, offsets: bool = True) -> FloatArray:
        return np.hstack([V, np.full((V.shape[0], 1), 1.0 if offsets else 0.0)])

    def _beta(self, x: FloatArray, aug: FloatArray) -> FloatArray:
        """beta (m, 3, D+1): coefficient of dT^k in each output's prediction per attitude."""
        beta = np.zeros((aug.shape[0], 3, self.L.shape[2]))
        for i, (sel, cols, _, onehot) in enumerate(self._rows):
            beta[:, i, :] = (aug[:, cols] * x[sel]) @ onehot
        return beta

    def _columns(self, aug: FloatArray, i: int) -> FloatArray:
        """d(prediction in compressed form)/d(coefficients of row i): (m, q, n_i)."""
        _, cols, pw, _ = self._rows[i]
        return self.L[:, :, pw] * aug[:, None, cols]

    def linear(self, dip: float, alpha0: float) -> tuple[FloatArray, float]:
        """Closed-form coefficients at given bench quantities and the compressed SS."""
        V, _ = self.vectors(dip, alpha0)
        aug = self._aug(V)
        c = np.zeros(self.n_terms)
        ss = 0.0
        for i, (sel, _, _, _) in enumerate(self._rows):
            A = self._columns(aug, i).reshape(-1, sel.size)
            y = self.t[:, :, i].ravel()
            c[sel] = _scaled_lstsq(A, y)
            ss += float(np.sum((y - A @ c[sel]) ** 2))
        return c, ss

    def linear_scan(self, dip: float, alpha0s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """`linear` at many alpha0 at once: constant K (g, 3, 3) and SS (g,)."""
        a, t, p = self.angles.T
        B = dcm(a, t, p)  # v3 = B Cz(alpha0) T0
        T = self.ref.total_nt
        h, z = T * math.cos(dip), T * math.sin(dip)
        U = np.stack([h * np.cos(alpha0s), -h * np.sin(alpha0s), np.full(alpha0s.shape, z)], 1)
        V = np.einsum("aij,gj->gai", B, U)  # (g, m, 3)
        g, m = V.shape[:2]
        aug = np.concatenate([V, np.ones((g, m, 1))], axis=2)
        K = np.zeros((g, 3, 3))
        ss = np.zeros(g)
        for i, (sel, cols, pw, _) in enumerate(self._rows):
            A = (self.L[None, :, :, pw] * aug[:, :, None, cols]).reshape(g, -1, sel.size)
            y = np.broadcast_to(self.t[None, :, :, i].reshape(1, -1, 1), (g, A.shape[1], 1))
            norms = np.linalg.norm(A, axis=1, keepdims=True)
            norms[norms == 0] = 1.0
            As = A / norms
            X = np.linalg.solve(np.swapaxes(As, 1, 2) @ As, np.swapaxes(As, 1, 2) @ y)
            ss += np.sum((y - As @ X) ** 2, axis=(1, 2))
            X = X[:, :, 0] / norms[:, 0, :]
            for q, mm in enumerate(sel):
                tt = self.terms[mm]
                if tt.power == 0 and tt.col < 3:
                    K[:, i, tt.col] = X[:, q]
        return K, ss

    def x_of(self, coefficients: FloatArray, dip: float, alpha0: float) -> FloatArray:
        b = [dip if n == "dip" else alpha0 for n in self.bench]
        return np.concatenate([np.asarray(coefficients, float), np.array(b, dtype=float)])

    def x_nominal(self) -> FloatArray:
        """An ideal triad (K = I, o = 0, no temperature dependence) at the given bench."""
        c = np.zeros(self.n_terms)
        for m, t in enumerate(self.terms):
            if t.power == 0 and t.row == t.col:
                c[m] = 1.0
        return self.x_of(c, self.dip0, self.alpha00)

    def k0(self, x: FloatArray) -> FloatArray:
        """K at the reference temperature."""
        K, _ = model_at(x[: self.n_terms], self.terms, [0.0])
        return K[0]

    def o0(self, x: FloatArray) -> FloatArray:
        """o at the reference temperature."""
        _, o = model_at(x[: self.n_terms], self.terms, [0.0])
        return o[0]

    def flip(self, x: FloatArray) -> FloatArray:
        """The equivalent solution (-K, alpha0 + 180, -dip): same readings, other branch."""
        c = x[: self.n_terms].copy()
        c[self._kmask] *= -1.0
        d, a = self.bench_values(x)
        return self.x_of(c, -d, a + math.pi)

    # Compressed form (exact for Gaussian least squares).
    def res_means(self, x: FloatArray) -> FloatArray:
        V, _ = self.vectors(*self.bench_values(x))
        beta = self._beta(x, self._aug(V))
        return (self.t - np.einsum("aqk,aik->aqi", self.L, beta)).ravel()

    def jac_means(self, x: FloatArray) -> FloatArray:
        V, dV = self.vectors(*self.bench_values(x))
        aug = self._aug(V)
        m, q = self.L.shape[:2]
        J = np.zeros((m, q, 3, self.p))
        for i, (sel, _, _, _) in enumerate(self._rows):
            J[:, :, i, sel] = -self._columns(aug, i)
        for k, d in enumerate(dV):
            dbeta = self._beta(x, self._aug(d, offsets=False))
            J[:, :, :, self.n_terms + k] = -np.einsum("aqk,aik->aqi", self.L, dbeta)
        return J.reshape(m * q * 3, self.p)

    def ss_total(self, x: FloatArray) -> float:
        """Sum of squares over every reading's residual component."""
        return float(np.sum(self.res_means(x) ** 2)) + self.within

    # Per-reading form, for robust losses and statistics.
    def _design(self, V: FloatArray, i: int, offsets: bool = True) -> FloatArray:
        """Regressors of output row i per reading (V per reading), (N, n_i)."""
        _, cols, pw, _ = self._rows[i]
        return np.asarray(self._aug(V, offsets)[:, cols] * self._P[:, pw])

    def res_readings(self, x: FloatArray) -> FloatArray:
        V, _ = self.vectors(*self.bench_values(x))
        beta = self._beta(x, self._aug(V))[self.idx]  # (N, 3, D)
        return (self.raw - np.einsum("nik,nk->ni", beta, self._P)).ravel()

    def jac_readings(self, x: FloatArray) -> FloatArray:
        V, dV = self.vectors(*self.bench_values(x))
        Vr = V[self.idx]
        n = Vr.shape[0]
        J = np.zeros((n, 3, self.p))
        for i, (sel, _, _, _) in enumerate(self._rows):
            J[:, i, sel] = -self._design(Vr, i)
            for k, d in enumerate(dV):
                J[:, i, self.n_terms + k] = -(self._design(d[self.idx], i, False) @ x[sel])
        return J.reshape(3 * n, self.p)

    def param_names(self) -> list[str]:
        return [t.label(self.name) for t in self.terms] + list(self.bench)

    def with_terms(
        self, terms: tuple[Term, ...], bench: tuple[str, ...], dip0: float, alpha00: float
    ) -> TriadProblem:
        """The same readings with other terms (up to the same highest power) and bench."""
        if max(t.power for t in terms) >= self.L.shape[2]:
            raise ValueError("with_terms: a power above the compressed problem's")
        return replace(self, terms=terms, bench=bench, dip0=dip0, alpha00=alpha00)


def make_problem(
    name: str,
    raw: FloatArray,
    readings: Readings,
    ref: FieldReference,
    bench: tuple[str, ...],
    alpha0: float,
    terms: tuple[Term, ...],
    dt_read: FloatArray | None,
) -> TriadProblem:
    """The problem over ``readings``; ``dt_read`` is T - T_ref per reading (None: the
    terms must all be constant)."""
    _, angles, att = readings.attitudes()
    m = angles.shape[0]
    D = max(t.power for t in terms) + 1
    dt = np.zeros(raw.shape[0]) if dt_read is None else np.asarray(dt_read, dtype=float)
    # Powers of dT / DT_SCALE_C keep G well conditioned; L is scaled back to per deg C^k.
    phi = (dt / DT_SCALE_C)[:, None] ** np.arange(D)[None, :]
    G = np.empty((m, D, D))
    for k in range(D):
        for j in range(k, D):
            G[:, k, j] = G[:, j, k] = np.bincount(att, phi[:, k] * phi[:, j], minlength=m)
    h = np.stack(
        [
            np.stack([np.bincount(att, phi[:, k] * raw[:, i], minlength=m) for i in range(3)], 1)
            for k in range(D)
        ],
        axis=1,
    )  # (m, D, 3)
    w, U = np.linalg.eigh(G)
    keep = w > EIG_RTOL * w.max(axis=1, keepdims=True)
    root = np.sqrt(np.where(keep, w, 0.0))
    inv_root = np.where(keep, 1.0 / np.where(keep, root, 1.0), 0.0)
    Ut = np.swapaxes(U, 1, 2)  # (m, q, k)
    # phi_s^T beta_s = phi^T beta with beta_s[k] = DT_SCALE_C^k beta[k].
    L = np.asarray(root[:, :, None] * Ut, np.float64) * DT_SCALE_C ** np.arange(D)[None, None, :]
    t = np.asarray(inv_root[:, :, None] * (Ut @ h), dtype=np.float64)
    within = float(np.sum(raw**2) - np.sum(t**2))
    return TriadProblem(
        name, raw, att, angles, L, t, within, dt, terms, ref, bench, ref.dip, alpha0
    )
