"""Readings at known attitudes: what the fitter and verification take."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.errors import CalibrationInputError
from calibration.limits import RAW_READING, TURN_ANGLE_DEG, ZENITH_DEG

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
FIELD_VARIATION_MAX_NT = 5000.0  # beyond the worst storm: a whole field passed by mistake


def _group_attitudes(alpha: FloatArray, theta: FloatArray, phi: FloatArray) -> IntArray:
    # Commanded attitudes repeat exactly per position; round to 1e-9 rad to group them.
    key = np.round(np.stack([alpha, theta, phi], axis=1), 9)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    # Number attitudes in order of first appearance.
    order = np.argsort(np.argsort(first))
    return order[inverse.reshape(-1)].astype(np.int64)


@dataclass(frozen=True)
class Readings:
    """Raw readings at commanded attitudes (radians); ``mag`` (n,3), optional ``acc``, ``temp_c``.

    ``attitude_id`` groups readings taken at one attitude; ``row`` is where each reading came
    from (e.g. the line in a CSV file), used to name readings in messages.
    ``field_variation_nt`` (n,3), optional: the geomagnetic variation (nT, R0 north-east-
    down) a reference magnetometer saw at each reading, time-aligned; the fit then expects
    the site field plus it (`calibration.field_variation`).
    """

    alpha: FloatArray
    theta: FloatArray
    phi: FloatArray
    mag: FloatArray
    acc: FloatArray | None = None
    temp_c: FloatArray | None = None
    attitude_id: IntArray | None = None
    row: IntArray | None = None
    field_variation_nt: FloatArray | None = None

    def __post_init__(self) -> None:
        alpha = np.asarray(self.alpha, dtype=float).reshape(-1)
        n = alpha.size
        theta = np.asarray(self.theta, dtype=float).reshape(-1)
        phi = np.asarray(self.phi, dtype=float).reshape(-1)
        mag = np.asarray(self.mag, dtype=float)
        for name, arr, shape in (
            ("theta", theta, (n,)),
            ("phi", phi, (n,)),
            ("mag", mag, (n, 3)),
        ):
            if arr.shape != shape:
                raise CalibrationInputError(
                    f"readings: {name} has shape {arr.shape}, expected {shape}"
                )
        acc = None if self.acc is None else np.asarray(self.acc, dtype=float)
        if acc is not None and acc.shape != (n, 3):
            raise CalibrationInputError(f"readings: acc has shape {acc.shape}, expected {(n, 3)}")
        temp = None if self.temp_c is None else np.asarray(self.temp_c, dtype=float).reshape(-1)
        if temp is not None and temp.shape != (n,):
            raise CalibrationInputError(f"readings: temp_c has {temp.size} values, expected {n}")
        var = (
            None
            if self.field_variation_nt is None
            else np.asarray(self.field_variation_nt, dtype=float)
        )
        if var is not None and var.shape != (n, 3):
            raise CalibrationInputError(
                f"readings: field_variation_nt has shape {var.shape}, expected {(n, 3)}"
            )
        if var is not None and var.size and np.abs(var).max() > FIELD_VARIATION_MAX_NT:
            raise CalibrationInputError(
                f"readings: field_variation_nt has values beyond +-{FIELD_VARIATION_MAX_NT:g} nT "
                "(a geomagnetic variation, not a field)"
            )
        checked: tuple[tuple[str, FloatArray | None], ...] = (
            ("alpha", alpha),
            ("theta", theta),
            ("phi", phi),
            ("mag", mag),
            ("acc", acc),
            ("field_variation_nt", var),
        )
        for name, val in checked:
            if val is not None and not np.all(np.isfinite(val)):
                raise CalibrationInputError(f"readings: {name} has non-finite values")
        # The same physical ranges as every entry point (calibration.limits); 1e-9 rad of
        # slack for the degrees-to-radians rounding of a commanded 0 or 180.
        for name, val, rng, scale in (
            ("alpha", alpha, TURN_ANGLE_DEG, math.pi / 180),
            ("theta", theta, ZENITH_DEG, math.pi / 180),
            ("phi", phi, TURN_ANGLE_DEG, math.pi / 180),
            ("mag", mag, RAW_READING, 1.0),
            ("acc", acc, RAW_READING, 1.0),
        ):
            slack = 1e-9 if scale != 1.0 else 0.0
            if val is not None and val.size and not (
                rng.lo * scale - slack <= val.min() and val.max() <= rng.hi * scale + slack
            ):
                raise CalibrationInputError(
                    f"readings: {name} has values outside {rng.span()} ({rng.what})"
                )
        att = (
            _group_attitudes(alpha, theta, phi)
            if self.attitude_id is None
            else np.asarray(self.attitude_id, dtype=np.int64).reshape(-1)
        )
        if att.shape != (n,):
            raise CalibrationInputError(
                f"readings: attitude_id has {att.size} values, expected {n}"
            )
        row = np.arange(n, dtype=np.int64) if self.row is None else np.asarray(self.row, np.int64)
        if row.shape != (n,):
            raise CalibrationInputError(f"readings: row has {row.size} values, expected {n}")
        for name, value in (
            ("alpha", alpha),
            ("theta", theta),
            ("phi", phi),
            ("mag", mag),
            ("acc", acc),
            ("temp_c", temp),
            ("attitude_id", att),
            ("row", row),
            ("field_variation_nt", var),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def from_degrees(
        cls,
        alpha_deg: ArrayLike,
        theta_deg: ArrayLike,
        phi_deg: ArrayLike,
        mag: ArrayLike,
        acc: ArrayLike | None = None,
        temp_c: ArrayLike | None = None,
        attitude_id: ArrayLike | None = None,
        row: ArrayLike | None = None,
        field_variation_nt: ArrayLike | None = None,
    ) -> Readings:
        """Readings with commanded angles in degrees."""
        return cls(
            alpha=np.radians(np.asarray(alpha_deg, dtype=float)),
            theta=np.radians(np.asarray(theta_deg, dtype=float)),
            phi=np.radians(np.asarray(phi_deg, dtype=float)),
            mag=np.asarray(mag, dtype=float),
            acc=None if acc is None else np.asarray(acc, dtype=float),
            temp_c=None if temp_c is None else np.asarray(temp_c, dtype=float),
            attitude_id=None if attitude_id is None else np.asarray(attitude_id),
            row=None if row is None else np.asarray(row),
            field_variation_nt=(
                None if field_variation_nt is None else np.asarray(field_variation_nt, float)
            ),
        )

    def __len__(self) -> int:
        return int(self.alpha.size)

    @property
    def n_attitudes(self) -> int:
        """Number of distinct attitudes."""
        assert self.attitude_id is not None
        return int(np.unique(self.attitude_id).size)

    def attitudes(self) -> tuple[IntArray, FloatArray, IntArray]:
        """(first index of each attitude, (m,3) angles rad, per-reading index 0..m-1)."""
        assert self.attitude_id is not None
        ids, first, inverse = np.unique(self.attitude_id, return_index=True, return_inverse=True)
        angles = np.stack([self.alpha[first], self.theta[first], self.phi[first]], axis=1)
        return first.astype(np.int64), angles, inverse.reshape(-1).astype(np.int64)

    def subset(self, mask: ArrayLike) -> Readings:
        """The readings where ``mask`` is true (or at the given indices)."""
        idx = np.asarray(mask)
        return Readings(
            alpha=self.alpha[idx],
            theta=self.theta[idx],
            phi=self.phi[idx],
            mag=self.mag[idx],
            acc=None if self.acc is None else self.acc[idx],
            temp_c=None if self.temp_c is None else self.temp_c[idx],
            attitude_id=None if self.attitude_id is None else self.attitude_id[idx],
            row=None if self.row is None else self.row[idx],
            field_variation_nt=(
                None if self.field_variation_nt is None else self.field_variation_nt[idx]
            ),
        )


def concatenate(parts: list[Readings]) -> Readings:
    """One set of readings from several (e.g. the plateaus of a thermal run); attitude ids
    are kept, so the same attitude at two temperatures is one attitude."""
    if not parts:
        raise CalibrationInputError("readings: nothing to concatenate")

    def cat(name: str) -> Any:
        arrays = [getattr(p, name) for p in parts]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)

    rows = cat("row")
    if rows is not None and np.unique(rows).size != rows.size:
        rows = None  # parts numbered alike (e.g. synthetic): number the readings afresh
    return Readings(
        alpha=np.concatenate([p.alpha for p in parts]),
        theta=np.concatenate([p.theta for p in parts]),
        phi=np.concatenate([p.phi for p in parts]),
        mag=np.concatenate([p.mag for p in parts]),
        acc=cat("acc"),
        temp_c=cat("temp_c"),
        attitude_id=cat("attitude_id"),
        row=rows,
        field_variation_nt=cat("field_variation_nt"),
    )
