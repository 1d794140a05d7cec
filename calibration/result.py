"""The calibration result: a versioned dataclass with units that round-trips JSON.

Inside, angles are radians (unit ``"rad"``); in JSON every angle is written in degrees
(unit ``"deg"``). ``matrix`` (M) and ``offset`` (o) are written as given, so the numbers a
firmware loads survive the round trip bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from calibration.error_model import (
    PARAM_NAMES,
    TriadParams,
    correction_jacobian,
    physical_jacobian,
)
from calibration.errors import CalibrationInputError, parse_json
from calibration.reference import FieldReference

if TYPE_CHECKING:
    from calibration.field_model import FieldModel
    from calibration.thermal_result import TemperatureModel

FloatArray = NDArray[np.float64]

SCHEMA = "magbench.calibration-result"
VERSION = 2  # 2: the temperature model ("temperature"); version 1 files still load
COVERAGE_K = 2.0  # expanded uncertainty factor (about 95 %)
TRIADS = ("magnetometer", "accelerometer")
RAW_UNITS = {"magnetometer": "nT", "accelerometer": "m/s^2"}


def _to_file_unit(value: float, unit: str) -> tuple[float, str]:
    return (math.degrees(value), "deg") if unit == "rad" else (value, unit)


def _from_file_unit(value: float, unit: str) -> tuple[float, str]:
    return (math.radians(value), "rad") if unit == "deg" else (value, unit)


@dataclass(frozen=True)
class Estimate:
    """A value with its standard (1-sigma) uncertainty and unit."""

    value: float
    sigma: float
    unit: str

    @property
    def expanded(self) -> float:
        """Expanded uncertainty, k=2."""
        return COVERAGE_K * self.sigma

    def to_dict(self) -> dict[str, Any]:
        """JSON form: angles in degrees."""
        v, unit = _to_file_unit(self.value, self.unit)
        s, _ = _to_file_unit(self.sigma, self.unit)
        return {"value": v, "unit": unit, "u1": s, "U_k2": COVERAGE_K * s}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> Estimate:
        """Inverse of `to_dict`."""
        try:
            v, unit = _from_file_unit(float(d["value"]), str(d["unit"]))
            s, _ = _from_file_unit(float(d["u1"]), str(d["unit"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{where}: expected value, unit, u1 ({exc})") from None
        return cls(v, s, unit)


@dataclass(frozen=True)
class BenchQuantity(Estimate):
    """A bench (nuisance) quantity: estimated when ``free``, else held at its given value."""

    free: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON form, with ``free``."""
        return {**super().to_dict(), "free": self.free}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> BenchQuantity:
        """Inverse of `to_dict`."""
        e = Estimate.from_dict(d, where)
        return cls(e.value, e.sigma, e.unit, bool(d.get("free", False)))


@dataclass(frozen=True)
class ResidualStats:
    """Residuals ``raw - (K v3 + o)`` of the fitted readings, raw units."""

    n_readings: int
    n_attitudes: int
    dof: int
    sigma: float  # residual standard deviation per component (sqrt(SS / dof))
    rms: tuple[float, float, float]  # per component
    max_abs: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "n_readings": self.n_readings,
            "n_attitudes": self.n_attitudes,
            "dof": self.dof,
            "sigma": self.sigma,
            "rms": list(self.rms),
            "max_abs": self.max_abs,
            **({"extra": self.extra} if self.extra else {}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ResidualStats:
        """Inverse of `to_dict`."""
        rms = tuple(float(x) for x in d["rms"])
        return cls(
            n_readings=int(d["n_readings"]),
            n_attitudes=int(d["n_attitudes"]),
            dof=int(d["dof"]),
            sigma=float(d["sigma"]),
            rms=(rms[0], rms[1], rms[2]),
            max_abs=float(d["max_abs"]),
            extra=dict(d.get("extra", {})),
        )


def _param_unit(name: str, raw_unit: str) -> str:
    if name.startswith("misalignment"):
        return "rad"
    if name.startswith("offset"):
        return raw_unit
    return "1"  # raw units per physical unit (raw is nominally in physical units)


@dataclass(frozen=True)
class TriadResult:
    """Fitted parameters of one triad with their covariance (PARAM_NAMES order, rad)."""

    name: str
    params: TriadParams
    covariance: FloatArray
    residuals: ResidualStats
    correction: FloatArray | None = None  # M as written to / read from a file; else inv(K)

    def __post_init__(self) -> None:
        cov = np.asarray(self.covariance, dtype=float)
        if cov.shape != (12, 12):
            raise CalibrationInputError(f"{self.name}: covariance must be 12x12, got {cov.shape}")
        object.__setattr__(self, "covariance", cov)
        M = self.params.M if self.correction is None else np.asarray(self.correction, float)
        object.__setattr__(self, "correction", M)

    @property
    def unit(self) -> str:
        """Raw unit of this triad."""
        return RAW_UNITS.get(self.name, "raw")

    @property
    def matrix(self) -> FloatArray:
        """Correction matrix M, ``v3 = M (raw - o)``."""
        assert self.correction is not None
        return self.correction

    @property
    def offset(self) -> FloatArray:
        """Offset o, raw units."""
        return self.params.offset

    @property
    def sigma(self) -> FloatArray:
        """1-sigma of the 12 physical parameters (PARAM_NAMES order)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def parameter(self, name: str) -> Estimate:
        """One physical parameter by name, e.g. ``"misalignment_xy"``."""
        i = PARAM_NAMES.index(name)
        return Estimate(
            float(self.params.vector()[i]), float(self.sigma[i]), _param_unit(name, self.unit)
        )

    def parameters(self) -> dict[str, Estimate]:
        """All 12 physical parameters by name."""
        return {n: self.parameter(n) for n in PARAM_NAMES}

    def matrix_covariance(self) -> FloatArray:
        """Covariance of M (row-major, 9x9) by the delta method."""
        K = self.params.K
        dphys_dK = physical_jacobian(K)
        dK_dphys = np.linalg.inv(dphys_dK)
        dM_dK = correction_jacobian(K)
        G = dM_dK @ dK_dphys
        return G @ self.covariance[:9, :9] @ G.T

    @property
    def matrix_sigma(self) -> FloatArray:
        """1-sigma of each element of M, 3x3."""
        return np.sqrt(np.clip(np.diag(self.matrix_covariance()), 0.0, None)).reshape(3, 3)

    def to_dict(self) -> dict[str, Any]:
        """JSON form (angles in degrees)."""
        units = [_param_unit(n, self.unit) for n in PARAM_NAMES]
        scale = np.array([180.0 / math.pi if u == "rad" else 1.0 for u in units])
        ms = self.matrix_sigma
        return {
            "unit": self.unit,
            "matrix": self.matrix.tolist(),
            "offset": self.offset.tolist(),
            "matrix_u1": ms.tolist(),
            "matrix_U_k2": (COVERAGE_K * ms).tolist(),
            "parameters": {n: e.to_dict() for n, e in self.parameters().items()},
            "covariance": {
                "order": list(PARAM_NAMES),
                "units": ["deg" if u == "rad" else u for u in units],
                "matrix": (self.covariance * np.outer(scale, scale)).tolist(),
            },
            "residuals": self.residuals.to_dict(),
        }

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any], where: str) -> TriadResult:
        """Inverse of `to_dict`: M and o are authoritative, covariance back to radians."""
        try:
            M = np.array(d["matrix"], dtype=float)
            o = np.array(d["offset"], dtype=float)
            cov_d = d["covariance"]
            cov = np.array(cov_d["matrix"], dtype=float)
            units = list(cov_d["units"])
            residuals = ResidualStats.from_dict(d["residuals"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{where}: {name}: missing or bad field {exc}") from None
        if M.shape != (3, 3) or o.shape != (3,) or cov.shape != (12, 12) or len(units) != 12:
            raise CalibrationInputError(f"{where}: {name}: matrix 3x3, offset 3, covariance 12x12")
        scale = np.array([math.pi / 180.0 if u == "deg" else 1.0 for u in units])
        params = TriadParams.from_correction(M, o)
        return cls(name, params, cov * np.outer(scale, scale), residuals, correction=M)


@dataclass(frozen=True)
class DownWeighted:
    """A reading the robust fit down-weighted: triad, attitude id, row, weight (0..1)."""

    triad: str
    attitude_id: int
    row: int
    weight: float

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "triad": self.triad,
            "attitude_id": self.attitude_id,
            "row": self.row,
            "weight": self.weight,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DownWeighted:
        """Inverse of `to_dict`."""
        return cls(str(d["triad"]), int(d["attitude_id"]), int(d["row"]), float(d["weight"]))


@dataclass(frozen=True)
class CalibrationResult:
    """Fitted triads, bench quantities, reference and fit settings; versioned JSON.

    ``bench`` holds ``dip`` (rad), ``alpha0`` (rad: magnetic azimuth of the bench's azimuth
    zero, so magnetic azimuth = commanded alpha + alpha0) and ``total_field`` (nT, given).
    """

    magnetometer: TriadResult
    accelerometer: TriadResult | None
    bench: dict[str, BenchQuantity]
    reference: FieldReference
    free: tuple[str, ...] = ()
    robust: str | None = None
    downweighted: tuple[DownWeighted, ...] = ()
    created_utc: str = ""
    notes: dict[str, Any] = field(default_factory=dict)
    temperature: TemperatureModel | None = None
    version: int = VERSION
    field_model: FieldModel | None = None  # None: the constant site field (files before "field")

    def triads(self) -> dict[str, TriadResult]:
        """The fitted triads by name."""
        out = {"magnetometer": self.magnetometer}
        if self.accelerometer is not None:
            out["accelerometer"] = self.accelerometer
        return out

    def triad_at(self, name: str, temp_c: float) -> TriadResult:
        """Triad ``name`` at probe temperature ``temp_c`` (deg C): from the temperature model
        when there is one (covariance by the delta method), else the constant triad."""
        base = self.triads()[name]
        if self.temperature is None or name not in self.temperature.triads:
            return base
        return self.temperature.triads[name].result_at(temp_c, base.residuals)

    @property
    def alpha0(self) -> float:
        """Estimated (or given) azimuth zero of the bench, rad."""
        return self.bench["alpha0"].value if "alpha0" in self.bench else 0.0

    @property
    def dip(self) -> float:
        """Estimated (or given) dip, rad."""
        return self.bench["dip"].value if "dip" in self.bench else self.reference.dip

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "schema": SCHEMA,
            "version": self.version,
            "created_utc": self.created_utc,
            "reference": self.reference.to_dict(),
            "fit": {
                "free": list(self.free),
                "robust": self.robust,
                "downweighted": [d.to_dict() for d in self.downweighted],
            },
            "bench": {k: v.to_dict() for k, v in self.bench.items()},
            **{name: t.to_dict() for name, t in self.triads().items()},
            "temperature": None if self.temperature is None else self.temperature.to_dict(),
            **({"field": self.field_model.to_dict()} if self.field_model is not None else {}),
            **({"notes": self.notes} if self.notes else {}),
        }

    def to_json(self, indent: int | None = 2) -> str:
        """JSON text."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "result") -> CalibrationResult:
        """Inverse of `to_dict`; refuses another schema or a newer version."""
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise CalibrationInputError(f"{where}: not a {SCHEMA} document")
        version = d.get("version")
        if not isinstance(version, int) or version > VERSION or version < 1:
            raise CalibrationInputError(
                f"{where}: version {version!r} not supported (max {VERSION})"
            )
        if "magnetometer" not in d:
            raise CalibrationInputError(f"{where}: missing field 'magnetometer'")
        from calibration.field_model import FieldModel
        from calibration.thermal_result import TemperatureModel

        field_model = (
            FieldModel.from_dict(d["field"], where) if d.get("field") is not None else None
        )
        temperature = (
            TemperatureModel.from_dict(d["temperature"], where)
            if d.get("temperature") is not None
            else None
        )
        try:
            fit = d.get("fit", {})
            bench = {
                k: BenchQuantity.from_dict(v, f"{where}: bench.{k}") for k, v in d["bench"].items()
            }
            return cls(
                magnetometer=TriadResult.from_dict("magnetometer", d["magnetometer"], where),
                accelerometer=(
                    TriadResult.from_dict("accelerometer", d["accelerometer"], where)
                    if d.get("accelerometer") is not None
                    else None
                ),
                bench=bench,
                reference=FieldReference.from_dict(d["reference"]),
                free=tuple(fit.get("free", ())),
                robust=fit.get("robust"),
                downweighted=tuple(DownWeighted.from_dict(x) for x in fit.get("downweighted", ())),
                created_utc=str(d.get("created_utc", "")),
                notes=dict(d.get("notes", {})),
                temperature=temperature,
                version=version,
                field_model=field_model,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{where}: missing or bad field {exc}") from None

    @classmethod
    def from_json(cls, text: str, where: str = "result") -> CalibrationResult:
        """Parse JSON text (``where`` names the source in error messages)."""
        return cls.from_dict(parse_json(text, where), where)
