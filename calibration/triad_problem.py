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
from dataclasses import dataclass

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
N_CONSTANT = 12  # the constant terms: K row-major then o


def _scaled_lstsq(A: FloatArray, y: FloatArray) -> FloatArray:
    """Least squares with unit-norm columns (dT^k columns span many decades)."""
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1.0
    x, *_ = np.linalg.lstsq(A / norms, y, rcond=None)
    return np.asarray(x / norms, dtype=np.float64)


@dataclass
class TriadProblem:
    """One triad's least-squares problem (groups: readings sharing attitude and dT)."""

    name: str
    raw: FloatArray  # (N, 3)
    idx: IntArray  # (N,) group index 0..m-1
    counts: FloatArray  # (m,)
    means: FloatArray  # (m, 3)
    angles: FloatArray  # (m, 3) alpha, theta, phi rad
    dt: FloatArray  # (m,) T - T_ref of each group (0 for a room-temperature model)
    dt_read: FloatArray  # (N,) per reading
    terms: tuple[Term, ...]
    ref: FieldReference
    bench: tuple[str, ...]  # free bench quantities, in parameter order
    dip0: float
    alpha00: float
    n_att: int  # distinct attitudes

    def __post_init__(self) -> None:
        # Per output row i: which coefficients, their column of [v3, 1] and their power.
        self._rows = []
        for i in range(3):
            sel = np.array([m for m, t in enumerate(self.terms) if t.row == i], dtype=np.int64)
            cols = np.array([self.terms[m].col for m in sel], dtype=np.int64)
            pw = np.array([self.terms[m].power for m in sel], dtype=float)
            self._rows.append((sel, cols, pw))
        self._kmask = np.array([t.col < 3 for t in self.terms])
        self._k0 = [m for m, t in enumerate(self.terms) if t.power == 0 and t.col < 3]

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
        """v3 per group (m, 3) and its derivative per free bench quantity."""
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

    def design(self, V: FloatArray, dt: FloatArray, i: int, offsets: bool = True) -> FloatArray:
        """Regressors of output row ``i``: ``[v3, 1][col] * dT^power`` per term, (n, n_i).

        ``offsets=False`` zeroes the offset columns (for derivatives of v3)."""
        _, cols, pw = self._rows[i]
        aug = np.hstack([V, np.full((V.shape[0], 1), 1.0 if offsets else 0.0)])
        return np.asarray(aug[:, cols] * dt[:, None] ** pw[None, :], dtype=np.float64)

    def predict(self, x: FloatArray, V: FloatArray, dt: FloatArray) -> FloatArray:
        out = np.empty((V.shape[0], 3))
        for i, (sel, _, _) in enumerate(self._rows):
            out[:, i] = self.design(V, dt, i) @ x[sel]
        return out

    def linear(self, dip: float, alpha0: float) -> tuple[FloatArray, float]:
        """Closed-form coefficients at given bench quantities and the weighted SS."""
        V, _ = self.vectors(dip, alpha0)
        w = np.sqrt(self.counts)
        c = np.zeros(self.n_terms)
        ss = 0.0
        for i, (sel, _, _) in enumerate(self._rows):
            A = self.design(V, self.dt, i) * w[:, None]
            y = self.means[:, i] * w
            c[sel] = _scaled_lstsq(A, y)
            ss += float(np.sum((y - A @ c[sel]) ** 2))
        return c, ss

    def linear_scan(self, dip: float, alpha0s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """`linear` at many alpha0 at once: constant K (g, 3, 3) and weighted SS (g,)."""
        a, t, p = self.angles.T
        B = dcm(a, t, p)  # v3 = B Cz(alpha0) T0
        T = self.ref.total_nt
        h, z = T * math.cos(dip), T * math.sin(dip)
        U = np.stack([h * np.cos(alpha0s), -h * np.sin(alpha0s), np.full(alpha0s.shape, z)], 1)
        V = np.einsum("aij,gj->gai", B, U)  # (g, m, 3)
        g, m = V.shape[:2]
        w = np.sqrt(self.counts)[None, :, None]
        K = np.zeros((g, 3, 3))
        ss = np.zeros(g)
        for i, (sel, cols, pw) in enumerate(self._rows):
            aug = np.concatenate([V, np.ones((g, m, 1))], axis=2)
            A = aug[:, :, cols] * (self.dt[None, :, None] ** pw[None, None, :]) * w
            y = self.means[None, :, i : i + 1] * w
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

    def _jac(
        self, V: FloatArray, dV: list[FloatArray], dt: FloatArray, x: FloatArray, w: FloatArray
    ) -> FloatArray:
        n = V.shape[0]
        J = np.zeros((n, 3, self.p))
        for i, (sel, _, _) in enumerate(self._rows):
            J[:, i, sel] = -w[:, None] * self.design(V, dt, i)
            for k, d in enumerate(dV):
                J[:, i, self.n_terms + k] = -w * (self.design(d, dt, i, offsets=False) @ x[sel])
        return J.reshape(3 * n, self.p)

    # Means form (equivalent for Gaussian least squares), weights sqrt(count).
    def res_means(self, x: FloatArray) -> FloatArray:
        V, _ = self.vectors(*self.bench_values(x))
        w = np.sqrt(self.counts)[:, None]
        return ((self.means - self.predict(x, V, self.dt)) * w).ravel()

    def jac_means(self, x: FloatArray) -> FloatArray:
        V, dV = self.vectors(*self.bench_values(x))
        return self._jac(V, dV, self.dt, x, np.sqrt(self.counts))

    # Per-reading form, for robust losses and statistics.
    def res_readings(self, x: FloatArray) -> FloatArray:
        V, _ = self.vectors(*self.bench_values(x))
        return (self.raw - self.predict(x, V[self.idx], self.dt_read)).ravel()

    def jac_readings(self, x: FloatArray) -> FloatArray:
        V, dV = self.vectors(*self.bench_values(x))
        return self._jac(
            V[self.idx], [d[self.idx] for d in dV], self.dt_read, x, np.ones(self.idx.size)
        )

    def param_names(self) -> list[str]:
        return [t.label(self.name) for t in self.terms] + list(self.bench)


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
    """The problem over ``readings``; ``dt_read`` (T - T_ref per reading) when the terms
    depend on temperature, else None (groups are the attitudes)."""
    _, angles_att, att = readings.attitudes()
    n_att = angles_att.shape[0]
    if dt_read is None or all(t.power == 0 for t in terms):
        idx, angles = att, angles_att
        dt_r = np.zeros(raw.shape[0])
    else:
        dt_r = np.asarray(dt_read, dtype=float)
        key = np.stack([att.astype(float), dt_r], axis=1)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        idx = inv.reshape(-1).astype(np.int64)
        angles = angles_att[att[first]]
    m = angles.shape[0]
    counts = np.bincount(idx, minlength=m).astype(float)
    sums = [np.bincount(idx, raw[:, k], minlength=m).astype(float) for k in range(3)]
    means = np.stack(sums, axis=1) / counts[:, None]
    dt = np.zeros(m)
    dt[idx] = dt_r
    return TriadProblem(
        name, raw, idx, counts, means, angles, dt, dt_r, terms, ref, bench, ref.dip, alpha0, n_att
    )
