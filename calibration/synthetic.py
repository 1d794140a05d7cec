"""A synthetic probe: a known truth (K, o per triad), noise and an optional temperature drift.

``raw = K v3 + o + noise`` for each triad, with ``v3`` the field or gravity in the case frame
at the commanded attitude. The bench's azimuth zero sits at magnetic azimuth ``alpha0_deg``:
the magnetic azimuth of the probe is the commanded alpha plus alpha0. No file I/O here:
``ProbeTruth.to_json``/``from_json`` work on text.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.error_model import TriadParams
from calibration.errors import CalibrationInputError, parse_json
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.reference import FieldReference

FloatArray = NDArray[np.float64]
TRUTH_SCHEMA = "magbench.probe-truth"
TRUTH_VERSION = 1
REFERENCE_TEMP_C = 25.0  # the truth holds at this temperature


@dataclass(frozen=True)
class TriadTruth:
    """True forward model of one triad: ``raw = matrix @ v3 + offset``."""

    matrix: FloatArray
    offset: FloatArray

    def __post_init__(self) -> None:
        K = np.array(self.matrix, dtype=float)
        o = np.array(self.offset, dtype=float).reshape(-1)
        if K.shape != (3, 3) or o.shape != (3,):
            raise CalibrationInputError("truth: matrix must be 3x3 and offset 3 numbers")
        object.__setattr__(self, "matrix", K)
        object.__setattr__(self, "offset", o)

    @property
    def params(self) -> TriadParams:
        """Physical parameters of this truth."""
        return TriadParams.from_matrix(self.matrix, self.offset)

    @classmethod
    def from_params(cls, p: TriadParams) -> TriadTruth:
        """From physical parameters."""
        return cls(p.K, p.offset)


@dataclass(frozen=True)
class ProbeTruth:
    """True error model of a probe's magnetometer (nT) and accelerometer (m/s^2)."""

    mag: TriadTruth
    acc: TriadTruth

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "schema": TRUTH_SCHEMA,
            "version": TRUTH_VERSION,
            **{
                name: {"matrix": t.matrix.tolist(), "offset": t.offset.tolist()}
                for name, t in (("magnetometer", self.mag), ("accelerometer", self.acc))
            },
        }

    def to_json(self, indent: int | None = 2) -> str:
        """JSON text."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "truth") -> ProbeTruth:
        """Inverse of `to_dict`."""
        if not isinstance(d, dict) or d.get("schema") != TRUTH_SCHEMA:
            raise CalibrationInputError(f"{where}: not a {TRUTH_SCHEMA} document")
        try:
            mag = TriadTruth(d["magnetometer"]["matrix"], d["magnetometer"]["offset"])
            acc = TriadTruth(d["accelerometer"]["matrix"], d["accelerometer"]["offset"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{where}: missing or bad field {exc}") from None
        return cls(mag, acc)

    @classmethod
    def from_json(cls, text: str, where: str = "truth") -> ProbeTruth:
        """Parse JSON text."""
        return cls.from_dict(parse_json(text, where), where)

    @classmethod
    def ideal(cls) -> ProbeTruth:
        """A perfect probe (K = I, o = 0)."""
        return cls(TriadTruth(np.eye(3), np.zeros(3)), TriadTruth(np.eye(3), np.zeros(3)))


def random_triad(
    rng: np.random.Generator, misalignment_deg: float, sensitivity_spread: float, offset: float
) -> TriadParams:
    """Random physical parameters; each argument is a 1-sigma spread."""
    return TriadParams(
        misalignment=np.radians(misalignment_deg) * rng.standard_normal(6),
        sensitivity=1.0 + sensitivity_spread * rng.standard_normal(3),
        offset=offset * rng.standard_normal(3),
    )


def random_truth(
    rng: np.random.Generator,
    misalignment_deg: float = 0.5,
    sensitivity_spread: float = 0.02,
    mag_offset_nt: float = 300.0,
    acc_misalignment_deg: float = 0.5,
    acc_sensitivity_spread: float = 0.02,
    acc_offset: float = 0.05,
) -> ProbeTruth:
    """A random probe; every spread is 1 sigma (normal), sensitivities around 1."""
    mag = random_triad(rng, misalignment_deg, sensitivity_spread, mag_offset_nt)
    acc = random_triad(rng, acc_misalignment_deg, acc_sensitivity_spread, acc_offset)
    return ProbeTruth(TriadTruth.from_params(mag), TriadTruth.from_params(acc))


@dataclass(frozen=True)
class Noise:
    """White noise, 1 sigma per component: magnetometer nT, accelerometer m/s^2, temp deg C."""

    mag_nt: float = 10.0
    acc_ms2: float = 0.002
    temp_c: float = 0.0


@dataclass(frozen=True)
class Drift:
    """Temperature ramp and linear temperature coefficients (per deg C from 25 deg C)."""

    temp0_c: float = REFERENCE_TEMP_C
    ramp_c_per_s: float = 0.0
    mag_offset_per_c: FloatArray = field(default_factory=lambda: np.zeros(3))  # nT/degC
    mag_scale_per_c: FloatArray = field(default_factory=lambda: np.zeros(3))  # 1/degC
    acc_offset_per_c: FloatArray = field(default_factory=lambda: np.zeros(3))  # m/s^2/degC
    acc_scale_per_c: FloatArray = field(default_factory=lambda: np.zeros(3))  # 1/degC

    def __post_init__(self) -> None:
        for name in ("mag_offset_per_c", "mag_scale_per_c", "acc_offset_per_c", "acc_scale_per_c"):
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=float).reshape(3))

    def temperature(self, t: ArrayLike) -> FloatArray:
        """Probe temperature at time ``t`` (s)."""
        return self.temp0_c + self.ramp_c_per_s * np.asarray(t, dtype=float)


class SyntheticProbe:
    """Readings of a probe with a known truth at commanded attitudes (degrees)."""

    def __init__(
        self,
        truth: ProbeTruth,
        noise: Noise | None = None,
        drift: Drift | None = None,
        rng: np.random.Generator | None = None,
        reference: FieldReference | None = None,
        alpha0_deg: float = 0.0,
    ) -> None:
        self.truth = truth
        self.noise = noise if noise is not None else Noise()
        self.drift = drift
        self.rng = rng if rng is not None else np.random.default_rng()
        self.reference = reference if reference is not None else FieldReference(50_000.0, 65.0)
        self.alpha0_deg = float(alpha0_deg)
        # Cached for the cheap single-sample path.
        self._t0 = self.reference.field_vector()
        self._g0 = self.reference.gravity_vector()
        self._Km, self._om = truth.mag.matrix, truth.mag.offset
        self._Ka, self._oa = truth.acc.matrix, truth.acc.offset
        self._sig = np.array([self.noise.mag_nt] * 3 + [self.noise.acc_ms2] * 3)

    def sample(
        self, alpha_deg: float, theta_deg: float, phi_deg: float, t: float = 0.0
    ) -> tuple[FloatArray, FloatArray, float]:
        """One reading (mag (3,) raw nT, acc (3,) raw m/s^2, temp_c) at time ``t`` (s)."""
        a = math.radians(alpha_deg + self.alpha0_deg)
        th = math.radians(theta_deg)
        p = math.radians(phi_deg)
        ca, sa, ct, st, cp, sp = (
            math.cos(a),
            math.sin(a),
            math.cos(th),
            math.sin(th),
            math.cos(p),
            math.sin(p),
        )
        # Field in R3: rows of dcm(a, th, p) dotted with T0 = (Tn, 0, Tv).
        tn, tv = self._t0[0], self._t0[2]
        g = self._g0[2]
        b = np.array(
            [
                (cp * ct * ca - sp * sa) * tn - cp * st * tv,
                (-sp * ct * ca - cp * sa) * tn + sp * st * tv,
                st * ca * tn + ct * tv,
            ]
        )
        gv = np.array([-cp * st * g, sp * st * g, ct * g])
        n = self.rng.standard_normal(6) * self._sig
        mag = self._Km @ b + self._om
        acc = self._Ka @ gv + self._oa
        temp = REFERENCE_TEMP_C
        if self.drift is not None:
            temp = float(self.drift.temperature(t))
            dt = temp - REFERENCE_TEMP_C
            d = self.drift
            mag = mag + (mag - self._om) * d.mag_scale_per_c * dt + d.mag_offset_per_c * dt
            acc = acc + (acc - self._oa) * d.acc_scale_per_c * dt + d.acc_offset_per_c * dt
        mag += n[:3]
        acc += n[3:]
        if self.noise.temp_c:
            temp += self.noise.temp_c * float(self.rng.standard_normal())
        return mag, acc, temp

    def sample_many(
        self, alpha_deg: ArrayLike, theta_deg: ArrayLike, phi_deg: ArrayLike, t: ArrayLike = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised `sample`: (mag (n,3), acc (n,3), temp_c (n,))."""
        a, th, p, tt = np.broadcast_arrays(
            np.asarray(alpha_deg, float),
            np.asarray(theta_deg, float),
            np.asarray(phi_deg, float),
            np.asarray(t, float),
        )
        a, th, p, tt = (x.reshape(-1) for x in (a, th, p, tt))
        C = dcm(np.radians(a + self.alpha0_deg), np.radians(th), np.radians(p))
        b = C @ self._t0
        gv = C @ self._g0
        mag = b @ self._Km.T + self._om
        acc = gv @ self._Ka.T + self._oa
        temp = np.full(a.shape, REFERENCE_TEMP_C)
        if self.drift is not None:
            d = self.drift
            temp = d.temperature(tt)
            dt = (temp - REFERENCE_TEMP_C)[:, None]
            mag = mag + (mag - self._om) * d.mag_scale_per_c * dt + d.mag_offset_per_c * dt
            acc = acc + (acc - self._oa) * d.acc_scale_per_c * dt + d.acc_offset_per_c * dt
        n = self.rng.standard_normal((a.size, 6)) * self._sig
        mag = mag + n[:, :3]
        acc = acc + n[:, 3:]
        if self.noise.temp_c:
            temp = temp + self.noise.temp_c * self.rng.standard_normal(a.size)
        return mag, acc, np.asarray(temp, dtype=float)

    def readings(
        self, design_deg: ArrayLike, per_attitude: int, rate_hz: float = 10.0, settle_s: float = 5.0
    ) -> Readings:
        """Readings at each attitude of ``design_deg`` ((m,3) alpha, theta, phi in degrees)."""
        design = np.asarray(design_deg, dtype=float).reshape(-1, 3)
        m = design.shape[0]
        rep = np.repeat(design, per_attitude, axis=0)
        k = np.tile(np.arange(per_attitude), m)
        att = np.repeat(np.arange(m), per_attitude)
        t = att * (per_attitude / rate_hz + settle_s) + k / rate_hz
        mag, acc, temp = self.sample_many(rep[:, 0], rep[:, 1], rep[:, 2], t)
        return Readings.from_degrees(
            rep[:, 0], rep[:, 1], rep[:, 2], mag, acc, temp, attitude_id=att
        )
