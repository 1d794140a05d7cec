"""Applying a calibration to raw readings: corrected vectors, azimuth, zenith, toolface.

The calibration side of `magbench correct` (no I/O). A thermal result is evaluated at
each reading's own temperature; a room-temperature one applies its M and o as stored.
Rows whose temperature lies outside the result's validity range are flagged, never
silently extrapolated without a flag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calibration.azimuth import azimuth, zenith_toolface
from calibration.readings import Readings
from calibration.result import CalibrationResult
from calibration.thermal import temperatures

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Corrected:
    """Per reading: corrected field (nT) and gravity (m/s^2) in the case frame, attitude
    (radians: magnetic azimuth by seed eq. 5, zenith angle, toolface) and whether its
    temperature lies outside the calibration's validity range."""

    mag: FloatArray  # (n, 3)
    acc: FloatArray | None  # (n, 3); None for a magnetometer-only result
    azimuth: FloatArray  # (n,) rad, 0..2pi
    zenith: FloatArray  # (n,) rad; from the accelerometer, else the commanded theta
    toolface: FloatArray  # (n,) rad; from the accelerometer, else the commanded phi
    temp_c: FloatArray | None
    out_of_range: BoolArray  # (n,) temperature outside valid_c (or unknown where one is)
    valid_c: tuple[float, float] | None  # None: the result records no temperature range

    @property
    def azimuth_deg(self) -> FloatArray:
        return np.degrees(self.azimuth)

    @property
    def zenith_deg(self) -> FloatArray:
        return np.degrees(self.zenith)

    @property
    def toolface_deg(self) -> FloatArray:
        return np.degrees(self.toolface)

    @property
    def n_out_of_range(self) -> int:
        return int(np.count_nonzero(self.out_of_range))


def _apply(
    result: CalibrationResult, name: str, raw: FloatArray, temp: FloatArray | None
) -> FloatArray:
    tm = result.temperature
    if tm is not None and name in tm.triads and not tm.triads[name].degrees.constant:
        assert temp is not None
        K, o = tm.triads[name].at(temp)
        return np.asarray(np.linalg.solve(K, (raw - o)[:, :, None])[:, :, 0], np.float64)
    t = result.triads()[name]
    return np.asarray((raw - t.offset) @ t.matrix.T, np.float64)


def correct(result: CalibrationResult, readings: Readings, source: str = "readings") -> Corrected:
    """Corrected readings; a thermal result needs every reading's temperature (one-line
    CalibrationInputError otherwise)."""
    tm = result.temperature
    temp = readings.temp_c
    if tm is not None and not tm.constant:
        temp = temperatures(temp, readings.row, source)
    mag = _apply(result, "magnetometer", readings.mag, temp)
    acc = None
    if result.accelerometer is not None:
        if readings.acc is None:
            from calibration.errors import CalibrationInputError

            raise CalibrationInputError(
                f"{source}: the calibration has an accelerometer; the readings have no "
                "ax, ay, az"
            )
        acc = _apply(result, "accelerometer", readings.acc, temp)
        zen, tf = zenith_toolface(acc)
    else:
        zen, tf = readings.theta, np.mod(readings.phi, 2 * np.pi)
    az = azimuth(mag, zen, tf)
    n = len(readings)
    if tm is None:
        flags = np.zeros(n, dtype=bool)
        valid = None
    else:
        valid = tm.valid_c
        flags = np.ones(n, dtype=bool) if temp is None else ~tm.in_range(temp)
    return Corrected(mag, acc, az, zen, tf, temp, flags, valid)
