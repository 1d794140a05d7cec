"""What a stored reference-magnetometer frame and line-status row may hold: the limits the
schema's CHECKs (migration 5, both backends) and the stores' own refusal share, and a
status row's columns in the table's order.

The limits are wider than any reference profile's (`[range]` of drivers/profiles/refmag.toml,
which a lab may widen): the store refuses what no instrument sends (a non-finite number, a
negative counter, a field of a tesla), never a frame the driver accepted. They are part of
schema 5: a later schema that changes them takes a migration of its own.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from typing import Any

from procedures.errors import StoreError
from procedures.store.rows import ReferenceRow, ReferenceStatusRow

#: host times (s since 1970, time.time()) a frame or status row may carry: 0 .. year 5138
MAX_HOST_TIME_S = 1e11
#: |component| of a stored reference field (nT); 1e7 nT = 10 mT, far above any fluxgate's range
MAX_FIELD_NT = 1e7
#: sensor temperature (deg C): not below absolute zero, not above what any sensor survives
MIN_TEMP_C = -273.15
MAX_TEMP_C = 1000.0
#: |host clock - reference clock| (s) and the median latency above it (s): within a century
MAX_CLOCK_S = 1e10

#: the largest integer a column holds (SQLite INTEGER, PostgreSQL BIGINT: 64-bit signed)
MAX_INT = 2**63 - 1

#: ReferenceStatusRow's counters, in the table's column order (each >= 0)
STATUS_COUNTERS = ("frames", "checksum_errors", "garbage_bytes", "malformed", "out_of_range",
                   "lost_frames", "reconnects")


def _within(v: Any, lo: float, hi: float) -> bool:
    """`v` is a real number (not a bool), finite, in lo .. hi."""
    if isinstance(v, bool):
        return False
    try:
        x = float(v)
    except (TypeError, ValueError):
        return False
    return math.isfinite(x) and lo <= x <= hi


def _count(v: Any) -> bool:
    """`v` is an integer (Python's or numpy's, not a bool) in 0 .. MAX_INT."""
    if isinstance(v, bool):
        return False
    try:
        return 0 <= operator.index(v) <= MAX_INT
    except TypeError:
        return False


def check_samples(where: str, rows: Sequence[ReferenceRow]) -> None:
    """Refuse (StoreError, one line naming the frame and the field) a batch holding a
    number that is not finite or outside its range; nothing of the batch is written."""
    for i, r in enumerate(rows):
        what = f"{where}: reference frame {i} of the batch (seq {r.seq!r})"
        if not _count(r.seq):
            raise StoreError(f"{what}: seq {r.seq!r} is not an integer in 0 .. 2**63 - 1")
        if not _count(r.utc_ms):
            raise StoreError(f"{what}: utc_ms {r.utc_ms!r} is not an integer in 0 .. 2**63 - 1")
        if len(r.field_nt) != 3:
            raise StoreError(f"{what}: field_nt has {len(r.field_nt)} components, not 3")
        checks = [("host_time", r.host_time, 0.0, MAX_HOST_TIME_S, "s"),
                  *((f"f{axis}", v, -MAX_FIELD_NT, MAX_FIELD_NT, "nT")
                    for axis, v in zip("xyz", r.field_nt, strict=True)),
                  ("temp_c", r.temp_c, MIN_TEMP_C, MAX_TEMP_C, "deg C")]
        for name, v, lo, hi, unit in checks:
            if not _within(v, lo, hi):
                raise StoreError(f"{what}: {name} = {v!r} is not a finite number in "
                                 f"{lo:g} .. {hi:g} {unit}")


def check_status(where: str, row: ReferenceStatusRow) -> None:
    """Refuse (StoreError, one line naming the field) a status row with a time that is
    not finite, a clock figure out of range, or a counter that is not an integer >= 0."""
    what = f"{where}: reference status at {row.at!r}"
    if not _within(row.at, 0.0, MAX_HOST_TIME_S):
        raise StoreError(f"{what}: at = {row.at!r} is not a finite host time in "
                         f"0 .. {MAX_HOST_TIME_S:g} s")
    for name, v, lo in (("offset_s", row.offset_s, -MAX_CLOCK_S),
                        ("median_latency_s", row.median_latency_s, 0.0)):
        if v is not None and not _within(v, lo, MAX_CLOCK_S):
            raise StoreError(f"{what}: {name} = {v!r} is not a finite number in "
                             f"{lo:g} .. {MAX_CLOCK_S:g} s (or None)")
    for name in STATUS_COUNTERS:
        v = getattr(row, name)
        if not _count(v):
            raise StoreError(f"{what}: {name} = {v!r} is not an integer in 0 .. 2**63 - 1")


def status_columns(row: ReferenceStatusRow) -> tuple[Any, ...]:
    """A status row's values in the table's column order (after session_id): at,
    offset_s, median_latency_s, then STATUS_COUNTERS."""
    return (float(row.at), None if row.offset_s is None else float(row.offset_s),
            None if row.median_latency_s is None else float(row.median_latency_s),
            *(int(getattr(row, c)) for c in STATUS_COUNTERS))


#: the stored columns of a frame, in ReferenceRow's order (both backends read these)
FRAME_COLUMNS = "host_time, seq, utc_ms, fx, fy, fz, temp_c"
#: a status row's stored columns, in the order of `status_columns` (both backends)
STATUS_FIELDS = ("at", "offset_s", "median_latency_s", *STATUS_COUNTERS)
STATUS_COLUMNS = ", ".join(STATUS_FIELDS)


def frame_from_columns(r: Sequence[Any]) -> ReferenceRow:
    """A ReferenceRow from its stored columns (the order of FRAME_COLUMNS)."""
    return ReferenceRow(float(r[0]), int(r[1]), int(r[2]),
                        (float(r[3]), float(r[4]), float(r[5])), float(r[6]))


def status_from_columns(r: Sequence[Any]) -> ReferenceStatusRow:
    """A ReferenceStatusRow from its stored columns (the order of `status_columns`)."""
    return ReferenceStatusRow(
        float(r[0]), None if r[1] is None else float(r[1]),
        None if r[2] is None else float(r[2]), *(int(v) for v in r[3:]))
