"""A synthetic probe: a known truth (K, o per triad), noise and an optional temperature drift.

``raw = K v3 + o + noise`` for each triad, with ``v3`` the field or gravity in the case frame
at the commanded attitude. A truth may depend on temperature: every physical parameter of a
triad (sensitivities, misalignments, offsets) a polynomial in ``T - t_ref_c`` of the
probe's true temperature, evaluated at each sample's temperature. The bench's azimuth zero
sits at magnetic azimuth ``alpha0_deg``: the magnetic azimuth of the probe is the commanded
alpha plus alpha0. No file I/O here: ``ProbeTruth.to_json``/``from_json`` work on text.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.error_model import PARAM_NAMES, TriadParams
from calibration.errors import CalibrationInputError, parse_json
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.thermal import MAX_DEGREE, T_REF_C
from calibration.thermal_lag import lag_step, lagged

FloatArray = NDArray[np.float64]
# Geomagnetic variation: times (n,) s -> (n, 3) nT in R0 (north-east-down), added to the site
# field before the sensor model.
Variation = Callable[[FloatArray], FloatArray]
TRUTH_SCHEMA = "magbench.probe-truth"
TRUTH_VERSION = 2  # 2: optional temperature polynomials; version 1 files still load
REFERENCE_TEMP_C = T_REF_C  # the truth's matrix and offset hold at this temperature
_DEG = math.pi / 180.0
TRUTH_SPAN_C = 200.0  # a truth's polynomials must stay physical this far from t_ref_c


def _is_mis(name: str) -> bool:
    return name.startswith("misalignment")


def _poly(value: Any, where: str) -> FloatArray:
    """Coefficients of dT, dT^2, ... from JSON, or one line saying what was expected."""
    ok = (
        isinstance(value, list)
        and 1 <= len(value) <= MAX_DEGREE
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        and all(math.isfinite(v) for v in value)
    )
    if not ok:
        raise CalibrationInputError(
            f"{where}: expected a list of 1 to {MAX_DEGREE} finite numbers (coefficients of "
            f"dT, dT^2, ...), got {value!r}"
        )
    return np.array(value, dtype=float)


def axes_matrices(misalignment: FloatArray) -> FloatArray:
    """Vectorised `error_model.axes_matrix`: N (n, 3, 3) from angles (n, 6), rad."""
    from calibration.error_model import MISALIGNMENT_PAIRS

    g = np.asarray(misalignment, dtype=float).reshape(-1, 6)
    N = np.zeros((g.shape[0], 3, 3))
    for m, (i, j) in enumerate(MISALIGNMENT_PAIRS):
        N[:, i, j] = np.sin(g[:, m])
    diag2 = 1.0 - np.sum(N**2, axis=2)
    if np.any(diag2 <= 0):
        raise CalibrationInputError("misalignment: angles too large for a unit sensitivity axis")
    N[:, np.arange(3), np.arange(3)] = np.sqrt(diag2)
    return N


@dataclass(frozen=True)
class TriadTruth:
    """True forward model of one triad: ``raw = matrix @ v3 + offset``."""

    matrix: FloatArray
    offset: FloatArray
    # Physical parameter (PARAM_NAMES; angles rad) -> coefficients of dT, dT^2, ... (per
    # deg C^k) with dT = T - t_ref_c; the matrix and offset are the truth at t_ref_c.
    temperature: dict[str, FloatArray] = field(default_factory=dict)
    t_ref_c: float = REFERENCE_TEMP_C

    def __post_init__(self) -> None:
        K = np.array(self.matrix, dtype=float)
        o = np.array(self.offset, dtype=float).reshape(-1)
        if K.shape != (3, 3) or o.shape != (3,):
            raise CalibrationInputError("truth: matrix must be 3x3 and offset 3 numbers")
        object.__setattr__(self, "matrix", K)
        object.__setattr__(self, "offset", o)
        poly = {}
        for name, c in self.temperature.items():
            if name not in PARAM_NAMES:
                raise CalibrationInputError(
                    f"truth: temperature.{name}: unknown parameter; expected one of "
                    + ", ".join(PARAM_NAMES)
                )
            poly[name] = np.array(c, dtype=float).reshape(-1)
        object.__setattr__(self, "temperature", poly)
        if poly:
            # Refuse a model that breaks down within the temperatures a probe meets.
            self.at(np.linspace(self.t_ref_c - TRUTH_SPAN_C, self.t_ref_c + TRUTH_SPAN_C, 81))

    @property
    def thermal(self) -> bool:
        """True when some parameter depends on temperature."""
        return any(np.any(c != 0) for c in self.temperature.values())

    def params_at(self, temp_c: ArrayLike) -> FloatArray:
        """Physical parameters (n, 12) in PARAM_NAMES order at each temperature."""
        t = np.asarray(temp_c, dtype=float).reshape(-1)
        base = self.params.vector()
        out = np.tile(base, (t.size, 1))
        dt = t - self.t_ref_c
        for name, c in self.temperature.items():
            k = PARAM_NAMES.index(name)
            out[:, k] += sum(ck * dt ** (p + 1) for p, ck in enumerate(c))
        return out

    def at(self, temp_c: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """True K (n, 3, 3) and o (n, 3) at each temperature."""
        p = self.params_at(temp_c)
        if np.any(p[:, 0:3] <= 0):
            raise CalibrationInputError("truth: a sensitivity reaches zero at some temperature")
        N = axes_matrices(p[:, 3:9])
        return p[:, 0:3, None] * N, p[:, 9:12]

    def to_dict(self) -> dict[str, Any]:
        """JSON form: matrix, offset and (when any) temperature coefficients, angles in deg."""
        d: dict[str, Any] = {"matrix": self.matrix.tolist(), "offset": self.offset.tolist()}
        if self.temperature:
            d["temperature"] = {
                n: (c / _DEG if _is_mis(n) else c).tolist() for n, c in self.temperature.items()
            }
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str, t_ref_c: float) -> TriadTruth:
        """Inverse of `to_dict`: misalignment coefficients in deg/degC^k."""
        temp = d.get("temperature", {})
        if not isinstance(temp, dict):
            raise CalibrationInputError(f"{where}.temperature: expected an object")
        poly: dict[str, FloatArray] = {}
        for name, value in temp.items():
            if name not in PARAM_NAMES:
                raise CalibrationInputError(
                    f"{where}.temperature.{name}: unknown parameter; expected one of "
                    + ", ".join(PARAM_NAMES)
                )
            c = _poly(value, f"{where}.temperature.{name}")
            poly[name] = c * _DEG if _is_mis(name) else c
        try:
            return cls(d["matrix"], d["offset"], poly, t_ref_c)
        except CalibrationInputError as exc:
            raise CalibrationInputError(f"{where}: {exc}") from None

    @property
    def params(self) -> TriadParams:
        """Physical parameters of this truth."""
        return TriadParams.from_matrix(self.matrix, self.offset)

    @classmethod
    def from_params(
        cls,
        p: TriadParams,
        temperature: dict[str, FloatArray] | None = None,
        t_ref_c: float = REFERENCE_TEMP_C,
    ) -> TriadTruth:
        """From physical parameters (and their temperature coefficients)."""
        return cls(p.K, p.offset, dict(temperature or {}), t_ref_c)


@dataclass(frozen=True)
class ProbeTruth:
    """True error model of a probe's magnetometer (nT) and accelerometer (m/s^2)."""

    mag: TriadTruth
    acc: TriadTruth

    @property
    def thermal(self) -> bool:
        """True when some parameter of either triad depends on temperature."""
        return self.mag.thermal or self.acc.thermal

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "schema": TRUTH_SCHEMA,
            "version": TRUTH_VERSION,
            **({"t_ref_c": self.mag.t_ref_c} if self.thermal else {}),
            "magnetometer": self.mag.to_dict(),
            "accelerometer": self.acc.to_dict(),
        }

    def to_json(self, indent: int | None = 2) -> str:
        """JSON text."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "truth") -> ProbeTruth:
        """Inverse of `to_dict`."""
        if not isinstance(d, dict) or d.get("schema") != TRUTH_SCHEMA:
            raise CalibrationInputError(f"{where}: not a {TRUTH_SCHEMA} document")
        t_ref = d.get("t_ref_c", REFERENCE_TEMP_C)
        if isinstance(t_ref, bool) or not isinstance(t_ref, int | float) or not (
            math.isfinite(t_ref) and abs(t_ref) <= 1000.0
        ):
            raise CalibrationInputError(f"{where}: t_ref_c: expected a temperature in deg C")
        try:
            mag = TriadTruth.from_dict(d["magnetometer"], f"{where}: magnetometer", float(t_ref))
            acc = TriadTruth.from_dict(d["accelerometer"], f"{where}: accelerometer", float(t_ref))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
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


def _signed(rng: np.random.Generator, lo: float, hi: float, n: int) -> FloatArray:
    """Magnitudes uniform in [lo, hi], random signs."""
    return np.asarray(rng.uniform(lo, hi, n) * rng.choice([-1.0, 1.0], n), dtype=np.float64)


def random_thermal_truth(
    rng: np.random.Generator,
    base: ProbeTruth | None = None,
    mag_offset_nt_per_c: tuple[float, float] = (1.0, 5.0),
    mag_offset_nt_per_c2: tuple[float, float] = (0.002, 0.01),
    acc_offset_per_c: tuple[float, float] = (1e-4, 5e-4),
    acc_offset_per_c2: tuple[float, float] = (2e-7, 1e-6),
    sensitivity_ppm_per_c: tuple[float, float] = (20.0, 100.0),
    misalignment_deg_per_c: float = 0.001,
    t_ref_c: float = REFERENCE_TEMP_C,
) -> ProbeTruth:
    """A random probe whose parameters move with temperature, with typical coefficients:
    offsets linear and quadratic (magnitudes uniform in the ranges, random signs; nT or
    m/s^2 per deg C and per deg C^2), sensitivities linear (ppm/deg C, uniform magnitude),
    misalignments linear (1 sigma deg/deg C). ``base``: the truth at ``t_ref_c``."""
    base = base if base is not None else random_truth(rng)
    triads = []
    for t, (o1, o2) in (
        (base.mag, (mag_offset_nt_per_c, mag_offset_nt_per_c2)),
        (base.acc, (acc_offset_per_c, acc_offset_per_c2)),
    ):
        lin_o, quad_o = _signed(rng, *o1, 3), _signed(rng, *o2, 3)
        sens = _signed(rng, *sensitivity_ppm_per_c, 3) * 1e-6
        mis = np.radians(misalignment_deg_per_c) * rng.standard_normal(6)
        coef: dict[str, FloatArray] = {}
        for k, ax in enumerate("xyz"):
            coef[f"offset_{ax}"] = np.array([lin_o[k], quad_o[k]])
            coef[f"sensitivity_{ax}"] = np.array([sens[k]])
        for k, name in enumerate(PARAM_NAMES[3:9]):
            coef[name] = np.array([mis[k]])
        triads.append(TriadTruth(t.matrix, t.offset, coef, t_ref_c))
    return ProbeTruth(triads[0], triads[1])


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
    """Readings of a probe with a known truth at commanded attitudes (degrees).

    The probe's true temperature is ``temp_c`` when a sample is asked for at one, else the
    drift's ramp at time ``t``, else the truth's reference temperature; a temperature-
    dependent truth is evaluated there. The temperature it reports adds ``Noise.temp_c``.
    With ``variation`` the field at time ``t`` is the site field plus ``variation(t)``.
    With ``channel_lag_s`` the reported temperature trails that true temperature with a
    first-order lag (`calibration.thermal_lag.lagged`; each `sample_many` call starts
    soaked, successive `sample` calls carry the channel's state); the sensors' errors
    follow the true temperature. Default 0: the channel is the true temperature.
    """

    def __init__(
        self,
        truth: ProbeTruth,
        noise: Noise | None = None,
        drift: Drift | None = None,
        rng: np.random.Generator | None = None,
        reference: FieldReference | None = None,
        alpha0_deg: float = 0.0,
        variation: Variation | None = None,
        channel_lag_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(channel_lag_s) and channel_lag_s >= 0):
            raise CalibrationInputError(
                f"channel_lag_s: expected a non-negative number of seconds, got {channel_lag_s}"
            )
        self.channel_lag_s = float(channel_lag_s)
        self._channel: tuple[float, float, float] | None = None  # (t, true, reported)
        self.truth = truth
        self.variation = variation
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
        self._at: tuple[float, tuple[FloatArray, ...]] | None = None

    def _true_temp(self, t: ArrayLike, temp_c: ArrayLike | None) -> FloatArray:
        if temp_c is not None:
            return np.asarray(temp_c, dtype=float)
        if self.drift is not None:
            return self.drift.temperature(t)
        return np.full(np.shape(t), REFERENCE_TEMP_C)

    def _channel_step(self, t: float, temp: float) -> float:
        """The lagged channel at time ``t`` after the previous `sample` (soaked at first)."""
        if self._channel is None or t <= self._channel[0]:
            reported = temp
        else:
            t0, u0, y0 = self._channel
            reported = lag_step(t - t0, u0, y0, temp, self.channel_lag_s)
        self._channel = (t, temp, reported)
        return reported

    def variation_at(self, t: ArrayLike) -> FloatArray:
        """The field's variation (n, 3) nT (R0) at times ``t`` (s); zeros without one."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        if self.variation is None:
            return np.zeros((tt.size, 3))
        v = np.asarray(self.variation(tt), dtype=float)
        if v.shape != (tt.size, 3) or not np.all(np.isfinite(v)):
            raise CalibrationInputError(
                f"variation: expected finite (n, 3) nT for n times, got shape {v.shape}"
            )
        return v

    def _models(self, temp: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """True K and o of both triads at each temperature ((n,3,3), (n,3) each)."""
        n = temp.size
        if not self.truth.thermal:
            return (
                np.broadcast_to(self._Km, (n, 3, 3)),
                np.broadcast_to(self._om, (n, 3)),
                np.broadcast_to(self._Ka, (n, 3, 3)),
                np.broadcast_to(self._oa, (n, 3)),
            )
        Km, om = self.truth.mag.at(temp)
        Ka, oa = self.truth.acc.at(temp)
        return Km, om, Ka, oa

    def sample(
        self,
        alpha_deg: float,
        theta_deg: float,
        phi_deg: float,
        t: float = 0.0,
        temp_c: float | None = None,
    ) -> tuple[FloatArray, FloatArray, float]:
        """One reading (mag (3,) raw nT, acc (3,) raw m/s^2, temp_c) at time ``t`` (s), at
        the probe temperature ``temp_c`` (deg C) when given."""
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
        if self.variation is not None:
            b = b + dcm(np.array([a]), np.array([th]), np.array([p]))[0] @ self.variation_at(t)[0]
        n = self.rng.standard_normal(6) * self._sig
        temp = float(self._true_temp(t, temp_c))
        Km, om, Ka, oa = self._Km, self._om, self._Ka, self._oa
        if self.truth.thermal:
            if self._at is None or self._at[0] != temp:
                Kms, oms, Kas, oas = self._models(np.array([temp]))
                self._at = (temp, (Kms[0], oms[0], Kas[0], oas[0]))
            Km, om, Ka, oa = self._at[1]
        mag = Km @ b + om
        acc = Ka @ gv + oa
        if self.drift is not None:
            dt = temp - REFERENCE_TEMP_C
            d = self.drift
            mag = mag + (mag - om) * d.mag_scale_per_c * dt + d.mag_offset_per_c * dt
            acc = acc + (acc - oa) * d.acc_scale_per_c * dt + d.acc_offset_per_c * dt
        mag += n[:3]
        acc += n[3:]
        if self.channel_lag_s:
            temp = self._channel_step(float(t), temp)
        if self.noise.temp_c:
            temp += self.noise.temp_c * float(self.rng.standard_normal())
        return mag, acc, temp

    def sample_many(
        self,
        alpha_deg: ArrayLike,
        theta_deg: ArrayLike,
        phi_deg: ArrayLike,
        t: ArrayLike = 0.0,
        temp_c: ArrayLike | None = None,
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
        if self.variation is not None:
            b = b + np.einsum("nij,nj->ni", C, self.variation_at(tt))
        gv = C @ self._g0
        temp = np.broadcast_to(self._true_temp(tt, temp_c), a.shape).astype(float)
        Km, om, Ka, oa = self._models(temp)
        mag = np.einsum("nij,nj->ni", Km, b) + om
        acc = np.einsum("nij,nj->ni", Ka, gv) + oa
        if self.drift is not None:
            d = self.drift
            dt = (temp - REFERENCE_TEMP_C)[:, None]
            mag = mag + (mag - om) * d.mag_scale_per_c * dt + d.mag_offset_per_c * dt
            acc = acc + (acc - oa) * d.acc_scale_per_c * dt + d.acc_offset_per_c * dt
        n = self.rng.standard_normal((a.size, 6)) * self._sig
        mag = mag + n[:, :3]
        acc = acc + n[:, 3:]
        if self.channel_lag_s:
            temp = lagged(tt, temp, self.channel_lag_s)
        if self.noise.temp_c:
            temp = temp + self.noise.temp_c * self.rng.standard_normal(a.size)
        return mag, acc, np.asarray(temp, dtype=float)

    def readings(
        self,
        design_deg: ArrayLike,
        per_attitude: int,
        rate_hz: float = 10.0,
        settle_s: float = 5.0,
        temp_c: ArrayLike | None = None,
        t0_s: float = 0.0,
        tell_variation: bool = False,
    ) -> Readings:
        """Readings at each attitude of ``design_deg`` ((m,3) alpha, theta, phi in degrees);
        ``temp_c``: the probe's true temperature (one value, or one per reading). The first
        is taken at time ``t0_s`` (`reading_times`); ``tell_variation`` records the true
        field variation with each reading (what a perfect reference would have seen)."""
        design = np.asarray(design_deg, dtype=float).reshape(-1, 3)
        m = design.shape[0]
        rep = np.repeat(design, per_attitude, axis=0)
        att = np.repeat(np.arange(m), per_attitude)
        t = reading_times(m, per_attitude, rate_hz, settle_s, t0_s)
        mag, acc, temp = self.sample_many(rep[:, 0], rep[:, 1], rep[:, 2], t, temp_c)
        return Readings.from_degrees(
            rep[:, 0], rep[:, 1], rep[:, 2], mag, acc, temp, attitude_id=att,
            field_variation_nt=self.variation_at(t) if tell_variation else None,
        )


def reading_times(
    n_attitudes: int, per_attitude: int, rate_hz: float = 10.0, settle_s: float = 5.0,
    t0_s: float = 0.0,
) -> FloatArray:
    """When `SyntheticProbe.readings` takes each reading (s): a settle at every attitude,
    then ``per_attitude`` samples at ``rate_hz``."""
    k = np.tile(np.arange(per_attitude), n_attitudes)
    att = np.repeat(np.arange(n_attitudes), per_attitude)
    return np.asarray(t0_s + att * (per_attitude / rate_hz + settle_s) + k / rate_hz, float)
