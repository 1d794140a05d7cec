"""Fitting from files, for scripts and notebooks as well as `magbench fit`.

from app.fitting import fit_file
result = fit_file("readings.csv", total_nt=50_000, dip_deg=65, out="result.json")

from app.fitting import correct_file, range_warning
corrected = correct_file("result.json", "held.csv", out="corrected.csv")
print(range_warning(corrected, "held.csv") or "all readings within the calibrated range")
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from calibration.correct import Corrected, correct
from calibration.errors import CalibrationInputError
from calibration.fit import ROBUST_CHOICES, fit, parse_free
from calibration.limits import ALPHA0_DEG, DIP_DEG, GRAVITY_MS2, TEMPERATURE_C, TOTAL_FIELD_NT
from calibration.readings import Readings
from calibration.readings_csv import format_corrected_csv, parse_readings_csv
from calibration.reference import STANDARD_GRAVITY, FieldReference
from calibration.result import CalibrationResult
from calibration.thermal import T_REF_C, Degrees, parse_degrees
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
    degrees: Degrees | str | None = "auto",
    t_ref_c: float = T_REF_C,
) -> CalibrationResult:
    """Fit the readings in a CSV file; write the result to ``out`` when given.

    ``degrees``: the temperature model (calibration.thermal.parse_degrees): ``"auto"`` (the
    information criterion chooses when the file spans two or more temperature plateaus,
    else the room-temperature model), ``"2,1,1"`` or ``"offset=2,sensitivity=1"``;
    ``t_ref_c`` is the polynomials' reference temperature, deg C."""
    reference = FieldReference(
        TOTAL_FIELD_NT.check(total_nt, "total_nt"),
        DIP_DEG.check(dip_deg, "dip_deg"),
        GRAVITY_MS2.check(gravity, "gravity"),
    )
    ALPHA0_DEG.check(alpha0_deg, "alpha0_deg")
    TEMPERATURE_C.check(t_ref_c, "t_ref_c")
    if isinstance(degrees, str):  # option mistakes before the file's
        degrees = parse_degrees(degrees)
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
        degrees=degrees,
        t_ref_c=t_ref_c,
    )
    if out is not None:
        save_result(result, out, inputs=[readings_csv])
    return result


def correct_file(
    result_json: str | Path, readings_csv: str | Path, out: str | Path | None = None
) -> Corrected:
    """Apply RESULT.json (room-temperature or thermal) to the readings in a CSV file; write
    CORRECTED.csv (docs/corrected-csv.md) atomically to ``out`` when given, never over
    either input. Rows outside the calibration's temperature range are flagged
    (`Corrected.out_of_range`; `range_warning` says it in one line), not refused."""
    inputs = [
        ("the calibration being applied", result_json),
        ("the readings being corrected", readings_csv),
    ]
    if out is not None:  # refused before reading anything
        check_output(out, inputs)
    result = load_result(result_json)
    readings = load_readings(readings_csv)
    corrected = correct(result, readings, source=str(readings_csv))
    if out is not None:
        write_atomic(out, format_corrected_csv(readings, corrected), inputs)
    return corrected


def range_warning(corrected: Corrected, source: str) -> str | None:
    """One line when some readings lie outside the calibration's temperature range (or have
    no temperature where it has one); None when all are inside."""
    n_out = corrected.n_out_of_range
    if n_out == 0:
        return None
    n = corrected.out_of_range.size
    assert corrected.valid_c is not None  # only a range flags readings
    lo, hi = corrected.valid_c
    span = f"the calibration's temperature range {lo:.1f} to {hi:.1f} deg C"
    if corrected.temp_c is None:
        what = f"have no temperature (column temp_c) to check against {span}"
    else:
        t = corrected.temp_c[corrected.out_of_range]
        what = f"lie outside {span} (theirs: {t.min():.1f} to {t.max():.1f} deg C)"
    return (
        f"{source}: {n_out} of {n} readings {what}; flagged out_of_range=1, "
        "corrected by extrapolation"
    )
