"""The temperature model in a calibration result: coefficients with covariance, T_ref,
validity range, degrees, how they were chosen, and the per-plateau diagnostics.

Evaluating the model at a temperature gives the triad's K and o there and, by the delta
method, the covariance of its physical parameters (sensitivities, misalignments, offsets)
and of M; `ThermalTriad.result_at` returns them as a `TriadResult`, the same type a
room-temperature fit has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.error_model import PARAM_NAMES, TriadParams, physical_jacobian
from calibration.errors import CalibrationInputError
from calibration.result import COVERAGE_K, RAW_UNITS, ResidualStats, TriadResult
from calibration.thermal import (
    Degrees,
    Term,
    derivative_jacobian,
    finite_range,
    model_at,
    model_jacobian,
)
from calibration.thermal_lag import ChannelLag

FloatArray = NDArray[np.float64]

CHOICES = ("bic", "given")  # how the degrees were chosen


def physical_covariance(K: FloatArray, cov_k_o: FloatArray) -> FloatArray:
    """Covariance of the 12 physical parameters (PARAM_NAMES order) from that of
    (K row-major, o), delta method."""
    G = np.zeros((12, 12))
    G[:9, :9] = physical_jacobian(K)
    G[9:, 9:] = np.eye(3)
    return np.asarray(G @ cov_k_o @ G.T, dtype=np.float64)


@dataclass(frozen=True)
class ThermalTriad:
    """One triad's polynomial model: coefficients of ``degrees.terms()`` and covariance."""

    name: str
    degrees: Degrees
    coefficients: FloatArray
    covariance: FloatArray
    t_ref_c: float

    def __post_init__(self) -> None:
        n = len(self.terms)
        c = np.asarray(self.coefficients, dtype=float).reshape(-1)
        cov = np.asarray(self.covariance, dtype=float)
        if c.shape != (n,) or cov.shape != (n, n):
            raise CalibrationInputError(
                f"{self.name}: temperature model with degrees {self.degrees} has {n} "
                f"coefficients; got {c.size} and a covariance of shape {cov.shape}"
            )
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "covariance", cov)

    @property
    def terms(self) -> tuple[Term, ...]:
        return self.degrees.terms()

    @property
    def unit(self) -> str:
        return RAW_UNITS.get(self.name, "raw")

    @property
    def sigma(self) -> FloatArray:
        """1-sigma of each coefficient."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def at(self, temp_c: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """K (n, 3, 3) and o (n, 3) at each temperature (deg C)."""
        dt = np.asarray(temp_c, dtype=float).reshape(-1) - self.t_ref_c
        return model_at(self.coefficients, self.terms, dt)

    def params_at(self, temp_c: float) -> tuple[TriadParams, FloatArray]:
        """Physical parameters at ``temp_c`` and their 12x12 covariance (PARAM_NAMES order)."""
        K, o = self.at([temp_c])
        J = model_jacobian(self.terms, float(temp_c) - self.t_ref_c)
        cov = physical_covariance(K[0], J @ self.covariance @ J.T)
        return TriadParams.from_matrix(K[0], o[0]), cov

    def result_at(self, temp_c: float, residuals: ResidualStats) -> TriadResult:
        """The triad at ``temp_c`` as a room-temperature-style result."""
        params, cov = self.params_at(temp_c)
        return TriadResult(self.name, params, cov, residuals)

    def tempco_at(self, temp_c: float) -> tuple[FloatArray, FloatArray]:
        """d(physical parameters)/dT at ``temp_c`` (PARAM_NAMES order, per deg C, rad for
        angles) and its 1-sigma (delta method, the parameters' Jacobian held at T)."""
        dt = float(temp_c) - self.t_ref_c
        K, _ = self.at([temp_c])
        G = np.zeros((12, 12))
        G[:9, :9] = physical_jacobian(K[0])
        G[9:, 9:] = np.eye(3)
        D = G @ derivative_jacobian(self.terms, dt)
        value = D @ self.coefficients
        cov = D @ self.covariance @ D.T
        return value, np.sqrt(np.clip(np.diag(cov), 0.0, None))

    def _coef_unit(self, t: Term) -> str:
        base = self.unit if t.col == 3 else "1"
        if t.power == 0:
            return base
        per = "degC" if t.power == 1 else f"degC^{t.power}"
        return f"{base}/{per}"

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        s = self.sigma
        return {
            "degrees": self.degrees.to_dict(),
            "coefficients": [
                {
                    "term": t.element,
                    "power": t.power,
                    "value": float(c),
                    "unit": self._coef_unit(t),
                    "u1": float(u),
                    "U_k2": COVERAGE_K * float(u),
                }
                for t, c, u in zip(self.terms, self.coefficients, s, strict=True)
            ],
            "covariance": self.covariance.tolist(),
        }

    @classmethod
    def from_dict(cls, name: str, d: Any, t_ref_c: float, where: str) -> ThermalTriad:
        """Inverse of `to_dict`; the listed terms must be those of the degrees, in order."""
        w = f"{where}: temperature.{name}"
        if not isinstance(d, dict):
            raise CalibrationInputError(f"{w}: expected an object")
        degrees = Degrees.from_dict(d.get("degrees"), w)
        try:
            rows = list(d["coefficients"])
            listed = [(str(r["term"]), int(r["power"])) for r in rows]
            values = np.array([float(r["value"]) for r in rows])
            cov = np.array(d["covariance"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{w}: missing or bad field {exc}") from None
        expected = [(t.element, t.power) for t in degrees.terms()]
        if listed != expected:
            raise CalibrationInputError(
                f"{w}: coefficients do not match degrees {degrees} (expected {len(expected)} "
                "terms in the documented order)"
            )
        if not np.all(np.isfinite(values)) or not np.all(np.isfinite(cov)):
            raise CalibrationInputError(f"{w}: coefficients and covariance must be finite")
        try:
            return cls(name, degrees, values, cov, t_ref_c)
        except CalibrationInputError as exc:
            raise CalibrationInputError(f"{where}: temperature.{exc}") from None


@dataclass(frozen=True)
class PlateauFit:
    """One plateau: its temperatures, the joint model's residual RMS on its readings and
    (diagnostic) a room-temperature fit of its readings alone."""

    mean_c: float
    min_c: float
    max_c: float
    n_readings: int
    n_attitudes: int
    joint_rms: dict[str, float]  # triad -> RMS of the joint model's residual components
    params: dict[str, TriadParams] = field(default_factory=dict)  # plateau-alone fit
    sigma: dict[str, FloatArray] = field(default_factory=dict)  # its 1-sigma, PARAM_NAMES
    error: str | None = None  # why the plateau alone could not be fitted

    def to_dict(self) -> dict[str, Any]:
        """JSON form (angles in degrees)."""
        per: dict[str, Any] = {}
        for name, p in self.params.items():
            v = p.vector()
            s = self.sigma[name]
            per[name] = {
                n: {
                    "value": math.degrees(v[i]) if n.startswith("mis") else float(v[i]),
                    "u1": math.degrees(s[i]) if n.startswith("mis") else float(s[i]),
                }
                for i, n in enumerate(PARAM_NAMES)
            }
        return {
            "mean_c": self.mean_c,
            "min_c": self.min_c,
            "max_c": self.max_c,
            "n_readings": self.n_readings,
            "n_attitudes": self.n_attitudes,
            "joint_rms": dict(self.joint_rms),
            "alone": per,
            "error": self.error,
        }

    @classmethod
    def from_dict(cls, d: Any, where: str) -> PlateauFit:
        """Inverse of `to_dict`."""
        try:
            params: dict[str, TriadParams] = {}
            sigma: dict[str, FloatArray] = {}
            for name, ps in dict(d.get("alone", {})).items():
                to_rad = np.array([math.pi / 180 if n[:3] == "mis" else 1.0 for n in PARAM_NAMES])
                v = np.array([float(ps[n]["value"]) for n in PARAM_NAMES]) * to_rad
                s = np.array([float(ps[n]["u1"]) for n in PARAM_NAMES]) * to_rad
                params[str(name)] = TriadParams.from_vector(v)
                sigma[str(name)] = s
            return cls(
                float(d["mean_c"]),
                float(d["min_c"]),
                float(d["max_c"]),
                int(d["n_readings"]),
                int(d["n_attitudes"]),
                {str(k): float(v) for k, v in dict(d["joint_rms"]).items()},
                params,
                sigma,
                None if d.get("error") is None else str(d["error"]),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CalibrationInputError(f"{where}: temperature.plateaus: bad field {exc}") from None


@dataclass(frozen=True)
class TemperatureModel:
    """Temperature dependence of a result: per triad `ThermalTriad`, all sharing T_ref."""

    t_ref_c: float
    valid_c: tuple[float, float]  # lowest and highest probe temperature fitted
    choice: str  # "bic" (automatic) or "given"
    triads: dict[str, ThermalTriad]
    plateaus: tuple[PlateauFit, ...] = ()
    selection: dict[str, tuple[tuple[Degrees, float], ...]] = field(default_factory=dict)
    # The temperature channel's lag the fit corrected for (None: the readings taken as is).
    channel_lag: ChannelLag | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "valid_c", finite_range(*self.valid_c))
        if self.choice not in CHOICES:
            raise CalibrationInputError(f"temperature: choice must be one of {CHOICES}")

    @property
    def constant(self) -> bool:
        """True when no parameter depends on temperature (a room-temperature model)."""
        return all(t.degrees.constant for t in self.triads.values())

    def in_range(self, temp_c: ArrayLike) -> NDArray[np.bool_]:
        """True where a temperature lies within the validity range."""
        t = np.asarray(temp_c, dtype=float)
        lo, hi = self.valid_c
        return np.asarray((t >= lo) & (t <= hi))

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "t_ref_c": self.t_ref_c,
            "valid_c": list(self.valid_c),
            "choice": self.choice,
            **{name: t.to_dict() for name, t in self.triads.items()},
            "selection": {
                name: [{"degrees": d.to_dict(), "bic": b} for d, b in rows]
                for name, rows in self.selection.items()
            },
            "plateaus": [p.to_dict() for p in self.plateaus],
            **({"channel_lag": self.channel_lag.to_dict()} if self.channel_lag else {}),
        }

    @classmethod
    def from_dict(cls, d: Any, where: str) -> TemperatureModel:
        """Inverse of `to_dict`."""
        if not isinstance(d, dict):
            raise CalibrationInputError(f"{where}: temperature: expected an object")
        try:
            t_ref = float(d["t_ref_c"])
            lo, hi = (float(x) for x in d["valid_c"])
            choice = str(d["choice"])
            selection = {
                str(name): tuple(
                    (Degrees.from_dict(r["degrees"], where), float(r["bic"])) for r in rows
                )
                for name, rows in dict(d.get("selection", {})).items()
            }
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(
                f"{where}: temperature: missing or bad field {exc}"
            ) from None
        if not math.isfinite(t_ref):
            raise CalibrationInputError(f"{where}: temperature.t_ref_c must be finite")
        triads = {
            name: ThermalTriad.from_dict(name, d[name], t_ref, where)
            for name in RAW_UNITS
            if d.get(name) is not None
        }
        if "magnetometer" not in triads:
            raise CalibrationInputError(f"{where}: temperature: missing field 'magnetometer'")
        listed = d.get("plateaus", [])
        if not isinstance(listed, list):
            raise CalibrationInputError(f"{where}: temperature.plateaus: expected a list")
        plateaus = tuple(PlateauFit.from_dict(p, where) for p in listed)
        lag = d.get("channel_lag")
        channel_lag = None if lag is None else ChannelLag.from_dict(lag, f"{where}: temperature")
        try:
            return cls(t_ref, (lo, hi), choice, triads, plateaus, selection, channel_lag)
        except CalibrationInputError as exc:
            raise CalibrationInputError(f"{where}: {exc}") from None
