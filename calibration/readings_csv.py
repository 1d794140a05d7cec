"""The readings CSV format (docs/readings-csv.md), parsed from and written to text.

Required columns ``alpha_deg,theta_deg,phi_deg,mx,my,mz``; optional ``ax,ay,az`` (all three
or none) and ``temp_c``; other columns are ignored. One row per reading; rows with the same
commanded angles belong to one attitude. Lines that are blank or start with ``#`` are
skipped. Every error names the source, the line (1-based, as an editor shows it) and the
column.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator

import numpy as np

from calibration.correct import Corrected
from calibration.errors import CalibrationInputError
from calibration.limits import RAW_READING, TEMPERATURE_C, TURN_ANGLE_DEG, ZENITH_DEG, Range
from calibration.readings import Readings

REQUIRED = ("alpha_deg", "theta_deg", "phi_deg", "mx", "my", "mz")
ACC = ("ax", "ay", "az")
OPTIONAL = (*ACC, "temp_c")
#: The physical range of each column (a 1e308 in one row would be fitted, or crash the fitter).
RANGES: dict[str, Range] = {
    "alpha_deg": TURN_ANGLE_DEG,
    "theta_deg": ZENITH_DEG,
    "phi_deg": TURN_ANGLE_DEG,
    **{c: RAW_READING for c in ("mx", "my", "mz", *ACC)},
    "temp_c": TEMPERATURE_C,
}


def _number(text: str, source: str, line: int, column: str) -> float:
    s = text.strip()
    try:
        v = float(s)
    except ValueError:
        shown = repr(s) if s else "an empty field"
        raise CalibrationInputError(
            f"{source}: line {line}, column {column}: expected a number, got {shown}"
        ) from None
    if not math.isfinite(v):
        raise CalibrationInputError(
            f"{source}: line {line}, column {column}: expected a finite number, got {s!r}"
        )
    if not RANGES[column].contains(v):
        raise CalibrationInputError(
            f"{source}: line {line}, column {column}: {s} is outside {RANGES[column].span()} "
            f"({RANGES[column].what})"
        )
    return v


def _rows(reader: Iterator[list[str]], source: str) -> Iterator[list[str]]:
    """The reader's rows; a malformed line (e.g. a quote left open) is one line of error."""
    line = 0
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise CalibrationInputError(f"{source}: after line {line}: not CSV ({exc})") from None
        line = getattr(reader, "line_num", line)
        yield fields


def parse_readings_csv(text: str, source: str = "readings.csv") -> Readings:
    """Readings from CSV text; ``source`` names the file in error messages."""
    # newline="": the csv module reads line ends itself (a bare CR inside a field is then
    # a line end rather than a csv.Error).
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    header_line = 0
    rows: list[list[float]] = []
    lines: list[int] = []
    cols: dict[str, int] = {}
    wanted: list[str] = []
    for fields in _rows(reader, source):
        line = reader.line_num
        if not fields or all(not f.strip() for f in fields) or fields[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [f.strip() for f in fields]
            header_line = line
            for k, name in enumerate(header):
                if name in cols:
                    raise CalibrationInputError(
                        f"{source}: line {line}: column {name!r} appears twice"
                    )
                cols[name] = k
            missing = [c for c in REQUIRED if c not in cols]
            if missing:
                raise CalibrationInputError(
                    f"{source}: line {line}: missing column {', '.join(map(repr, missing))} "
                    f"(required: {','.join(REQUIRED)})"
                )
            have_acc = [c for c in ACC if c in cols]
            if have_acc and len(have_acc) < 3:
                lack = [c for c in ACC if c not in cols]
                raise CalibrationInputError(
                    f"{source}: line {line}: missing column {', '.join(map(repr, lack))} "
                    "(ax, ay, az go together)"
                )
            wanted = list(REQUIRED) + (list(ACC) if have_acc else [])
            wanted += ["temp_c"] if "temp_c" in cols else []
            continue
        if len(fields) != len(header):
            raise CalibrationInputError(
                f"{source}: line {line}: {len(fields)} fields, expected {len(header)} "
                f"as in the header (line {header_line})"
            )
        rows.append([_number(fields[cols[c]], source, line, c) for c in wanted])
        lines.append(line)
    if header is None:
        raise CalibrationInputError(
            f"{source}: no header row; expected columns {','.join(REQUIRED)}"
        )
    if not rows:
        raise CalibrationInputError(f"{source}: no readings after the header (line {header_line})")
    a = np.array(rows)
    k = 6
    acc = None
    if "ax" in wanted:
        acc, k = a[:, 6:9], 9
    temp = a[:, k] if "temp_c" in wanted else None
    return Readings.from_degrees(
        a[:, 0], a[:, 1], a[:, 2], a[:, 3:6], acc=acc, temp_c=temp, row=np.array(lines)
    )


def format_readings_csv(readings: Readings) -> str:
    """CSV text of ``readings`` (angles in degrees), full float precision."""
    cols = list(REQUIRED)
    # Commanded angles were degrees to begin with: undo the float noise of rad -> deg.
    parts: list[np.ndarray] = [
        np.round(np.degrees(readings.alpha), 9)[:, None],
        np.round(np.degrees(readings.theta), 9)[:, None],
        np.round(np.degrees(readings.phi), 9)[:, None],
        readings.mag,
    ]
    if readings.acc is not None:
        cols += list(ACC)
        parts.append(readings.acc)
    if readings.temp_c is not None:
        cols.append("temp_c")
        parts.append(readings.temp_c[:, None])
    data = np.hstack(parts)
    out = io.StringIO()
    out.write(",".join(cols) + "\n")
    for row in data:
        out.write(",".join(repr(float(v)) for v in row) + "\n")
    return out.getvalue()


#: Columns of CORRECTED.csv (docs/corrected-csv.md), in order; the acc columns only when the
#: calibration has an accelerometer.
CORRECTED_ID = ("line", "attitude", "alpha_deg", "theta_deg", "phi_deg")
CORRECTED_MAG = ("mx_nt", "my_nt", "mz_nt")
CORRECTED_ACC = ("ax_ms2", "ay_ms2", "az_ms2")
CORRECTED_TAIL = ("azimuth_deg", "zenith_deg", "toolface_deg", "temp_c", "out_of_range")


def _field(v: float) -> str:
    # An unknown temperature is an empty field, as a reader of the input would expect.
    return repr(float(v)) if math.isfinite(v) else ""


def format_corrected_csv(readings: Readings, corrected: Corrected) -> str:
    """CSV text of ``corrected`` (calibration.correct) row by row with the identity of the
    reading it came from: its input line (or its index when it has none), its attitude and
    commanded angles; angles in degrees, full float precision; ``out_of_range`` 1 or 0."""
    n = len(readings)
    cols = [*CORRECTED_ID, *CORRECTED_MAG]
    if corrected.acc is not None:
        cols += CORRECTED_ACC
    cols += CORRECTED_TAIL
    line = readings.row if readings.row is not None else np.arange(n)
    attitude = readings.attitude_id if readings.attitude_id is not None else np.zeros(n, int)
    # Commanded angles were degrees to begin with: undo the float noise of rad -> deg.
    commanded = np.round(
        np.degrees(np.column_stack([readings.alpha, readings.theta, readings.phi])), 9
    )
    vectors = corrected.mag if corrected.acc is None else np.hstack([corrected.mag, corrected.acc])
    angles = np.column_stack([corrected.azimuth_deg, corrected.zenith_deg, corrected.toolface_deg])
    temp = corrected.temp_c if corrected.temp_c is not None else readings.temp_c
    out = io.StringIO()
    out.write(",".join(cols) + "\n")
    for k in range(n):
        fields = [str(int(line[k])), str(int(attitude[k]))]
        fields += [_field(v) for v in (*commanded[k], *vectors[k], *angles[k])]
        fields.append("" if temp is None else _field(temp[k]))
        fields.append("1" if corrected.out_of_range[k] else "0")
        out.write(",".join(fields) + "\n")
    return out.getvalue()
