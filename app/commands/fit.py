"""`magbench fit`: fit a probe's triads from a readings CSV, write RESULT.json."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from app.fitting import fit_file, load_readings
from calibration.error_model import PARAM_NAMES
from calibration.errors import CalibrationInputError
from calibration.fit import FREE_CHOICES, ROBUST_CHOICES
from calibration.limits import ALPHA0_DEG, DIP_DEG, GRAVITY_MS2, TEMPERATURE_C, TOTAL_FIELD_NT
from calibration.reference import STANDARD_GRAVITY
from calibration.result import CalibrationResult
from calibration.thermal import T_REF_C, parse_degrees
from calibration.verify import verify


def register(subparsers: Any) -> None:
    """Add the `fit` subcommand."""
    p = subparsers.add_parser(
        "fit",
        help="fit magnetometer/accelerometer calibration from a readings CSV",
        description="Fit K and o of each triad (raw = K v3 + o) from readings at known "
        "attitudes; write RESULT.json and print a summary.",
    )
    p.add_argument("readings", metavar="READINGS.csv", help="readings file (docs/readings-csv.md)")
    p.add_argument("--field-nt", type=float, required=True, metavar="T", help="total field, nT")
    p.add_argument("--dip-deg", type=float, required=True, metavar="D", help="dip, deg (down +)")
    p.add_argument(
        "--free",
        default="dip,alpha0",
        help=f"bench quantities to estimate, comma-separated from {','.join(FREE_CHOICES)}, "
        "or 'none' (default: dip,alpha0)",
    )
    p.add_argument(
        "--robust",
        nargs="?",
        const="soft_l1",
        default=None,
        choices=ROBUST_CHOICES,
        help="robust loss (default soft_l1 when given without a value)",
    )
    p.add_argument("--gravity", type=float, default=STANDARD_GRAVITY, metavar="G", help="g, m/s^2")
    p.add_argument(
        "--alpha0-deg",
        type=float,
        default=0.0,
        metavar="A",
        help="bench azimuth zero vs magnetic north, deg (start value if free)",
    )
    p.add_argument(
        "--degrees",
        default="auto",
        metavar="auto|O,S,M|offset=O,sensitivity=S,misalignment=M",
        help="temperature model: polynomial degree in T - T_ref of each parameter group "
        "(default auto: chosen by an information criterion when the readings span two or more "
        "temperature plateaus, else the room-temperature model)",
    )
    p.add_argument(
        "--t-ref-c",
        type=float,
        default=T_REF_C,
        metavar="T",
        help=f"reference temperature of the polynomials, deg C (default {T_REF_C:g})",
    )
    p.add_argument("--out", required=True, metavar="RESULT.json", help="result file to write")
    p.set_defaults(func=run)


def _deg(x: float) -> float:
    return math.degrees(x)


def summary(result: CalibrationResult, source: str, verification: dict[str, Any] | None) -> str:
    """Readable summary of a result."""
    ref = result.reference
    lines = []
    mag = result.magnetometer.residuals
    triads = ", ".join(result.triads())
    lines.append(f"{source}: {mag.n_readings} readings at {mag.n_attitudes} attitudes ({triads})")
    lines.append(
        f"reference: T {ref.total_nt:.1f} nT (given), dip {ref.dip_deg:.4f} deg, "
        f"g {ref.gravity:.5f} m/s^2; free: {', '.join(result.free) or 'none'}"
        + (f"; robust: {result.robust}" if result.robust else "")
    )
    for name in ("dip", "alpha0"):
        b = result.bench[name]
        state = "estimated" if b.free else "given"
        lines.append(
            f"  {name:7s} {_deg(b.value):10.4f} deg   U(k=2) {_deg(b.expanded):.4f} deg  ({state})"
        )
    for tname, t in result.triads().items():
        r = t.residuals
        unit = t.unit
        lines.append(
            f"{tname}: residual sigma {r.sigma:.4g} {unit} (rms x/y/z "
            f"{r.rms[0]:.4g} {r.rms[1]:.4g} {r.rms[2]:.4g}, max {r.max_abs:.4g}), "
            f"condition {r.extra.get('condition', float('nan')):.3g}"
        )
        for pname in PARAM_NAMES:
            e = t.parameter(pname)
            label = pname.replace("_", " ")
            if e.unit == "rad":
                lines.append(
                    f"  {label:18s} {_deg(e.value):12.4f} deg   U(k=2) {_deg(e.expanded):.4f} deg"
                )
            else:
                u = "" if e.unit == "1" else e.unit
                lines.append(
                    f"  {label:18s} {e.value:12.6g} {u:5s} U(k=2) {e.expanded:.3g} {u}".rstrip()
                )
        M = t.matrix
        lines.append("  correction M: " + "; ".join(" ".join(f"{v:.6f}" for v in row) for row in M))
    lines.append(temperature_line(result))
    if verification is not None:
        b, a = verification["before"], verification["after"]
        parts = []
        for q, unit in (
            ("azimuth", "deg"),
            ("zenith", "deg"),
            ("toolface", "deg"),
            ("total_field", "nT"),
            ("dip", "deg"),
        ):
            if np.isfinite(a[q]["rms"]):
                parts.append(f"{q} {b[q]['rms']:.4g} -> {a[q]['rms']:.4g} {unit}")
        thermal = result.temperature is not None and not result.temperature.constant
        where = (
            "at the fitted readings (per attitude and plateau), each corrected at its own "
            "temperature"
            if thermal
            else "at the fitted attitudes"
        )
        lines.append(f"{where}, RMS before -> after: " + ", ".join(parts))
    if result.robust:
        n = len(result.downweighted)
        shown = ", ".join(
            f"line {d.row} ({d.triad}, attitude {d.attitude_id}, weight {d.weight:.2f})"
            for d in result.downweighted[:10]
        )
        more = f", and {n - 10} more" if n > 10 else ""
        lines.append(f"down-weighted readings: {n}" + (f": {shown}{more}" if n else ""))
    return "\n".join(lines)


def temperature_line(result: CalibrationResult) -> str:
    """Which temperature model was fitted: degrees per triad, T_ref, validity range."""
    tm = result.temperature
    if tm is None:
        return "temperature model: none (readings without temp_c; valid at the bench's temperature)"
    how = "chosen by BIC" if tm.choice == "bic" else "given"
    degrees = "; ".join(f"{name} {t.degrees}" for name, t in tm.triads.items())
    kind = "room-temperature (degree 0)" if tm.constant else "thermal"
    return (
        f"temperature model: {kind}, degrees {degrees} ({how}); T_ref {tm.t_ref_c:g} deg C; "
        f"valid {tm.valid_c[0]:.1f} to {tm.valid_c[1]:.1f} deg C"
    )


def run(args: argparse.Namespace) -> int:
    """Handler of `magbench fit`."""
    # Each option against its physical range, named as typed (inf, nan, 1e308 are floats).
    for option, value, rng in (
        ("--field-nt", args.field_nt, TOTAL_FIELD_NT),
        ("--dip-deg", args.dip_deg, DIP_DEG),
        ("--gravity", args.gravity, GRAVITY_MS2),
        ("--alpha0-deg", args.alpha0_deg, ALPHA0_DEG),
        ("--t-ref-c", args.t_ref_c, TEMPERATURE_C),
    ):
        rng.check(value, option)
    try:
        degrees = parse_degrees(args.degrees)
    except CalibrationInputError as exc:
        raise CalibrationInputError(f"--{exc}") from None
    free = () if args.free.strip().lower() in ("none", "") else args.free
    result = fit_file(
        args.readings,
        total_nt=args.field_nt,
        dip_deg=args.dip_deg,
        free=free,
        robust=args.robust,
        gravity=args.gravity,
        alpha0_deg=args.alpha0_deg,
        out=args.out,
        degrees=degrees,
        t_ref_c=args.t_ref_c,
    )
    readings = load_readings(args.readings)
    v = verify(readings, result).summary()  # per plateau, each reading at its temperature
    print(summary(result, args.readings, v))
    print(f"wrote {args.out}")
    return 0
