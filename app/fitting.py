"""Fitting from files, for scripts and notebooks as well as `magbench fit`.

from app.fitting import fit_file
result = fit_file("readings.csv", total_nt=50_000, dip_deg=65, out="result.json")
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from calibration.errors import CalibrationInputError
from calibration.fit import ROBUST_CHOICES, fit, parse_free
from calibration.limits import ALPHA0_DEG, DIP_DEG, GRAVITY_MS2, TOTAL_FIELD_NT
from calibration.readings import Readings
from calibration.readings_csv import parse_readings_csv
from calibration.reference import STANDARD_GRAVITY, FieldReference
from calibration.result import CalibrationResult
from procedures.outputs import check_output, write_atomic


def load_readings(path: str | Path) -> Readings:
    """Readings from a CSV file (docs/readings-csv.md)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise CalibrationInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise CalibrationInputError(f"{p}: not a text file ({exc.reason})") from None
    return parse_readings_csv(text, source=str(p))


def _inputs(readings: Iterable[str | Path]) -> list[tuple[str, str | Path]]:
    return [("the readings file being fitted", r) for r in readings]


def save_result(
    result: CalibrationResult, path: str | Path, inputs: Iterable[str | Path] = ()
) -> None:
    """Write RESULT.json (docs/result-json.md) atomically; never over one of `inputs`
    (the readings it was fitted from), a session store or a register."""
    write_atomic(path, result.to_json() + "\n", _inputs(inputs))


def load_result(path: str | Path) -> CalibrationResult:
    """Read RESULT.json."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    return CalibrationResult.from_json(text, where=str(p))


def fit_file(
    readings_csv: str | Path,
    total_nt: float,
    dip_deg: float,
    free: Iterable[str] | str | None = ("dip", "alpha0"),
    robust: str | None = None,
    gravity: float = STANDARD_GRAVITY,
    alpha0_deg: float = 0.0,
    out: str | Path | None = None,
) -> CalibrationResult:
    """Fit the readings in a CSV file; write the result to ``out`` when given."""
    reference = FieldReference(
        TOTAL_FIELD_NT.check(total_nt, "total_nt"),
        DIP_DEG.check(dip_deg, "dip_deg"),
        GRAVITY_MS2.check(gravity, "gravity"),
    )
    ALPHA0_DEG.check(alpha0_deg, "alpha0_deg")
    free = parse_free(free)  # option mistakes before the file's
    if robust is not None and robust not in ROBUST_CHOICES:
        raise CalibrationInputError(f"robust: unknown loss {robust!r}")
    if out is not None:  # refused before the fit, not after it
        check_output(out, _inputs([readings_csv]))
    readings = load_readings(readings_csv)
    result = fit(
        readings,
        reference,
        free=free,
        robust=robust,
        alpha0_deg=alpha0_deg,
        source=str(readings_csv),
    )
    if out is not None:
        save_result(result, out, inputs=[readings_csv])
    return result
