"""Temperature dependence of the triad model: polynomial degrees, terms and plateaus.

Each of the 12 numbers of a triad's linear model ``raw = K v3 + o`` (the nine elements of
K and the three offsets) is a polynomial in ``dT = T - T_ref`` of the probe's own
temperature reading. The degree is set per parameter group: the diagonal of K
(sensitivities), its off-diagonal elements (misalignments: ``K_ij = s_i sin gamma_ij``) and
the offsets. Degree 0 everywhere is the room-temperature model: the same terms, the same
code, nothing else.

A *term* is one coefficient: ``(i, j, k)`` is the coefficient of ``dT^k`` in ``K_ij``, with
``j == 3`` standing for the offset ``o_i`` (the augmented vector ``[v3, 1]``). Terms are
ordered power by power: the 12 constant terms first (K row-major, then o: the
room-temperature parameter vector), then the ``dT`` terms of every element whose degree
reaches 1, and so on.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.error_model import AXES
from calibration.errors import CalibrationInputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

T_REF_C = 25.0  # reference temperature of the polynomials (the bench's room temperature)
MAX_DEGREE = 4  # highest degree a user may ask for
AUTO_MAX_DEGREE = 2  # highest degree the automatic choice tries ("low-order")
PLATEAU_GAP_C = 5.0  # sorted temperatures further apart than this start a new plateau
GROUPS = ("offset", "sensitivity", "misalignment")


@dataclass(frozen=True)
class Term:
    """Coefficient of ``dT^power`` in ``K[row, col]`` (``col == 3``: the offset ``o[row]``)."""

    row: int
    col: int
    power: int

    @property
    def group(self) -> str:
        """Parameter group: offset, sensitivity (diagonal of K) or misalignment."""
        if self.col == 3:
            return "offset"
        return "sensitivity" if self.row == self.col else "misalignment"

    @property
    def element(self) -> str:
        """``"offset_x"``, ``"K_xx"``, ``"K_xy"``: the model number this term belongs to."""
        if self.col == 3:
            return f"offset_{AXES[self.row]}"
        return f"K_{AXES[self.row]}{AXES[self.col]}"

    def label(self, triad: str) -> str:
        """Name in messages: ``"magnetometer offset x dT^2"``."""
        axes = AXES[self.row] if self.col in (3, self.row) else AXES[self.row] + AXES[self.col]
        name = f"{triad} {self.group} {axes}"
        return name if self.power == 0 else f"{name} dT^{self.power}"


@dataclass(frozen=True)
class Degrees:
    """Polynomial degree in ``dT`` of each parameter group (0: constant)."""

    offset: int = 0
    sensitivity: int = 0
    misalignment: int = 0

    def __post_init__(self) -> None:
        for g in GROUPS:
            d = getattr(self, g)
            if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_DEGREE:
                raise CalibrationInputError(
                    f"degrees: {g} must be an integer 0..{MAX_DEGREE}, got {d!r}"
                )

    @property
    def highest(self) -> int:
        """The highest degree of any group."""
        return max(self.offset, self.sensitivity, self.misalignment)

    @property
    def constant(self) -> bool:
        """True for the room-temperature model."""
        return self.highest == 0

    def of(self, row: int, col: int) -> int:
        """Degree of ``K[row, col]`` (``col == 3``: offset)."""
        if col == 3:
            return self.offset
        return self.sensitivity if row == col else self.misalignment

    def terms(self) -> tuple[Term, ...]:
        """Every coefficient, power by power (constant terms first, as K.ravel() then o)."""
        out = [Term(i, j, 0) for i in range(3) for j in range(3)]
        out += [Term(i, 3, 0) for i in range(3)]
        for k in range(1, self.highest + 1):
            out += [Term(i, j, k) for i in range(3) for j in range(3) if self.of(i, j) >= k]
            out += [Term(i, 3, k) for i in range(3) if self.offset >= k]
        return tuple(out)

    def to_dict(self) -> dict[str, int]:
        """JSON form."""
        return {g: int(getattr(self, g)) for g in GROUPS}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> Degrees:
        """Inverse of `to_dict`."""
        if not isinstance(d, dict) or set(d) != set(GROUPS):
            raise CalibrationInputError(f"{where}: degrees: expected {', '.join(GROUPS)}")
        try:
            return cls(**{g: d[g] for g in GROUPS})
        except CalibrationInputError as exc:
            raise CalibrationInputError(f"{where}: {exc}") from None

    def __str__(self) -> str:
        return ", ".join(f"{g} {getattr(self, g)}" for g in GROUPS)


def parse_degrees(text: str) -> Degrees | None:
    """``"auto"`` (None), ``"2,1,1"`` (offset, sensitivity, misalignment) or
    ``"offset=2,sensitivity=1,misalignment=1"`` (groups not named stay 0)."""
    s = text.strip()
    if s == "auto":
        return None
    want = (
        f"expected 'auto', three integers 0..{MAX_DEGREE} (offset,sensitivity,misalignment) "
        f"or e.g. 'offset=2,sensitivity=1'"
    )
    parts = [p.strip() for p in s.split(",")]
    try:
        if all(re.fullmatch(r"\d+", p) for p in parts) and len(parts) == 3:
            return Degrees(*(int(p) for p in parts))
        values: dict[str, int] = {}
        for p in parts:
            key, eq, val = p.partition("=")
            key = key.strip()
            bad_value = not re.fullmatch(r"\d+", val.strip())
            if not eq or key not in GROUPS or key in values or bad_value:
                raise ValueError
            values[key] = int(val)
        return Degrees(**values)
    except ValueError:
        raise CalibrationInputError(f"degrees: {text!r}: {want}") from None


def powers(dt: ArrayLike, terms: tuple[Term, ...]) -> FloatArray:
    """``dT^k`` of each term at each temperature difference, shape (n, len(terms))."""
    d = np.asarray(dt, dtype=float).reshape(-1)
    k = np.array([t.power for t in terms], dtype=float)
    return np.asarray(d[:, None] ** k[None, :], dtype=np.float64)


def temperature_scale(dt: ArrayLike) -> float:
    """The largest ``|T - T_ref|`` of the readings (1 deg C when every one is at T_ref)."""
    d = np.abs(np.asarray(dt, dtype=float))
    top = float(d.max()) if d.size else 0.0
    return top if top > 0.0 else 1.0


def term_scales(terms: tuple[Term, ...], dt: ArrayLike) -> FloatArray:
    """``T_scale^k`` of each term (`temperature_scale`): how much larger a ``dT^k``
    coefficient's regressor is than a constant's only because of its unit (per deg C^k).
    Dividing a fit's columns by it judges every power on ``(dT / T_scale)^k``, within
    [-1, 1]; the coefficients keep their unit."""
    k = np.array([t.power for t in terms], dtype=float)
    return np.asarray(temperature_scale(dt) ** k, dtype=np.float64)


def model_at(
    coefficients: ArrayLike, terms: tuple[Term, ...], dt: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """K (n, 3, 3) and o (n, 3) at each ``dT`` from the coefficients of ``terms``."""
    c = np.asarray(coefficients, dtype=float)
    P = powers(dt, terms) * c[None, :]
    aug = np.zeros((P.shape[0], 3, 4))
    for m, t in enumerate(terms):
        aug[:, t.row, t.col] += P[:, m]
    return aug[:, :, :3], aug[:, :, 3]


def model_jacobian(terms: tuple[Term, ...], dt: float) -> FloatArray:
    """d(K row-major, o) / d(coefficients) at one ``dT``, shape (12, len(terms))."""
    J = np.zeros((12, len(terms)))
    for m, t in enumerate(terms):
        J[3 * t.row + t.col if t.col < 3 else 9 + t.row, m] = dt**t.power
    return J


def derivative_jacobian(terms: tuple[Term, ...], dt: float) -> FloatArray:
    """d(dK/dT row-major, do/dT) / d(coefficients) at one ``dT``, shape (12, len(terms))."""
    J = np.zeros((12, len(terms)))
    for m, t in enumerate(terms):
        if t.power > 0:
            J[3 * t.row + t.col if t.col < 3 else 9 + t.row, m] = t.power * dt ** (t.power - 1)
    return J


@dataclass(frozen=True)
class Plateaus:
    """Readings grouped by temperature: ``label`` per reading (0.. in rising temperature)."""

    label: IntArray
    mean_c: FloatArray
    min_c: FloatArray
    max_c: FloatArray

    def __len__(self) -> int:
        return int(self.mean_c.size)

    def describe(self) -> str:
        """``"25.0, 150.0 deg C"``."""
        return ", ".join(f"{t:.1f}" for t in self.mean_c) + " deg C"


def find_plateaus(temp_c: ArrayLike, gap_c: float = PLATEAU_GAP_C) -> Plateaus:
    """Split readings into plateaus where sorted temperatures jump by more than ``gap_c``."""
    t = np.asarray(temp_c, dtype=float).reshape(-1)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(ts) > gap_c) + 1])
    lab_sorted = np.zeros(t.size, dtype=np.int64)
    lab_sorted[starts[1:]] = 1
    lab_sorted = np.cumsum(lab_sorted)
    label = np.empty(t.size, dtype=np.int64)
    label[order] = lab_sorted
    n = int(lab_sorted[-1]) + 1 if t.size else 0
    mean = np.array([t[label == k].mean() for k in range(n)])
    lo = np.array([t[label == k].min() for k in range(n)])
    hi = np.array([t[label == k].max() for k in range(n)])
    return Plateaus(label, mean, lo, hi)


def temperatures(temp_c: FloatArray | None, rows: IntArray | None, source: str) -> FloatArray:
    """The readings' temperatures, or one line naming the first reading without one."""
    if temp_c is None:
        raise CalibrationInputError(
            f"{source}: a temperature model needs the probe's temperature of every reading "
            "(column temp_c)"
        )
    bad = np.flatnonzero(~np.isfinite(temp_c))
    if bad.size:
        where = f"row {int(rows[bad[0]])}" if rows is not None else f"reading {int(bad[0])}"
        raise CalibrationInputError(
            f"{source}: {where}: temp_c is {temp_c[bad[0]]}; a temperature model needs a "
            "finite temperature for every reading"
        )
    if np.any(np.abs(temp_c) > 1000.0):
        k = int(np.flatnonzero(np.abs(temp_c) > 1000.0)[0])
        where = f"row {int(rows[k])}" if rows is not None else f"reading {k}"
        raise CalibrationInputError(
            f"{source}: {where}: temp_c {temp_c[k]} is not a probe temperature in deg C"
        )
    return np.asarray(temp_c, dtype=float)


def unsupported_terms(degrees: Degrees, n_plateaus: int) -> tuple[str, ...]:
    """Groups whose degree needs more plateaus than there are (degree d needs d + 1)."""
    return tuple(g for g in GROUPS if getattr(degrees, g) > max(n_plateaus - 1, 0))


def refuse_unsupported(
    degrees: Degrees, plateaus: Plateaus, triads: tuple[str, ...], source: str
) -> None:
    """NotIdentifiableError when the plateaus cannot support ``degrees``, naming the terms."""
    from calibration.errors import NotIdentifiableError

    groups = unsupported_terms(degrees, len(plateaus))
    if not groups:
        return
    n = len(plateaus)
    terms = [
        t
        for t in degrees.terms()
        if t.group in groups and t.power > max(n - 1, 0)
    ]
    names = tuple(t.label(tri) for tri in triads for t in terms)
    need = max(getattr(degrees, g) for g in groups) + 1
    lower = f"the {' and '.join(groups)} degree{'s' if len(groups) > 1 else ''} to {max(n - 1, 0)}"
    shown = ", ".join(
        f"{g} (degree {getattr(degrees, g)})" for g in groups
    )
    raise NotIdentifiableError(
        f"{source}: {n} temperature plateau{'s' if n != 1 else ''} ({plateaus.describe()}) "
        f"cannot tell apart the {shown} terms of {' and '.join(triads)} from the lower-degree "
        f"ones; add plateaus at {need} or more distinct temperatures, or lower {lower}",
        names,
    )


def finite_range(lo: float, hi: float) -> tuple[float, float]:
    """A validity range, checked."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise CalibrationInputError(f"temperature range: expected lo <= hi, got {lo}, {hi}")
    return float(lo), float(hi)
