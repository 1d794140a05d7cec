"""`magbench correct`: apply a stored calibration to raw readings, write CORRECTED.csv."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.fitting import correct_file, range_warning


def register(subparsers: Any) -> None:
    """Add the `correct` subcommand."""
    p = subparsers.add_parser(
        "correct",
        help="apply RESULT.json to raw readings: corrected vectors, azimuth, zenith, toolface",
        description="Apply a calibration (room-temperature or thermal RESULT.json) to raw "
        "readings (docs/readings-csv.md); write corrected vectors and attitude per reading "
        "(docs/corrected-csv.md). Readings outside the calibration's temperature range are "
        "flagged per row and counted in one warning line on stderr; the exit code stays 0.",
    )
    p.add_argument("result", metavar="RESULT.json", help="calibration (magbench fit)")
    p.add_argument("readings", metavar="READINGS.csv", help="raw readings (docs/readings-csv.md)")
    p.add_argument("--out", required=True, metavar="CORRECTED.csv", help="file to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of `magbench correct`."""
    corrected = correct_file(args.result, args.readings, out=args.out)
    warning = range_warning(corrected, args.readings)
    if warning is not None:
        print(f"magbench: warning: {warning}", file=sys.stderr)
    n = corrected.out_of_range.size
    valid = (
        f"; calibrated for {corrected.valid_c[0]:.1f} to {corrected.valid_c[1]:.1f} deg C"
        if corrected.valid_c is not None
        else "; the calibration records no temperature range"
    )
    print(f"corrected {n} readings ({corrected.n_out_of_range} out of range){valid}")
    print(f"wrote {args.out}")
    return 0
