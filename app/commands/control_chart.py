"""`magbench control-chart SERIAL`: a unit's parameters and verification errors over time
on Shewhart individuals charts, with the Western Electric run rules."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
from pathlib import Path
from typing import Any

from app.commands._store_args import add_db, open_to_read
from app.commands.history import figure, png_bytes, protected_outputs
from procedures.control_chart import MIN_POINTS, RULES
from procedures.history import QuantityChart

#: the CSV's columns, one row per point of every chart
CSV_COLUMNS = ("quantity", "unit", "session", "uid", "date", "value", "mean", "sigma",
               "lcl_3s", "lcl_2s", "lcl_1s", "ucl_1s", "ucl_2s", "ucl_3s", "flags")


def register(subparsers: Any) -> None:
    """Add the `control-chart` subcommand."""
    rules = "; ".join(f"{k}: {v}" for k, v in RULES.items())
    p = subparsers.add_parser(
        "control-chart", help="control charts of a unit (a bench's check standard)",
        description="Individuals charts of every calibrated parameter and of the azimuth "
                    "errors after correction, mean and 1/2/3 sigma limits (sigma from the "
                    f"average moving range / 1.128), at least {MIN_POINTS} calibrations. "
                    f"Run rules: {rules}. Exit 0 in control, 1 when a point is flagged.")
    p.add_argument("serial", metavar="SERIAL", help="the unit's serial")
    p.add_argument("--png", metavar="FILE", type=Path, help="draw the charts to FILE")
    p.add_argument("--csv", metavar="FILE", type=Path, help="every point, its limits and flags")
    add_db(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench control-chart`."""
    from app.errors import UserError
    from procedures.history import read_charts
    from procedures.outputs import check_output, same_file, write_atomic

    protected = protected_outputs(args.db)
    outs = [p for p in (args.png, args.csv) if p is not None]
    for p in outs:  # refused before anything is read
        check_output(p, protected)
    if len(outs) == 2 and same_file(args.png, args.csv):
        raise UserError(f"--png and --csv name the same file {args.csv}; give two files")
    with contextlib.closing(open_to_read(args.db)) as store:
        view = read_charts(args.serial, store)
    h, charts = view.history, view.charts
    if view.check_standard_of:
        print(f"{args.serial} is the check standard of bench {', '.join(view.check_standard_of)}")
    flagged = 0
    for q in charts:
        lim = q.chart.limits
        bad = [f"session {q.calibrations[i].session_id} (rule "
               f"{', '.join(sorted(q.chart.flags[i]))})" for i in q.chart.out_of_control]
        flagged += len(bad)
        print(f"{q.quantity:<24} {q.unit:<6} n {len(q.calibrations):>3}  mean {lim.mean:.6g}"
              f"  sigma {lim.sigma:.3g}  3s [{lim.line(-3):.6g}, {lim.line(3):.6g}]  "
              f"{'OUT OF CONTROL: ' + '; '.join(bad) if bad else 'in control'}")
    print(f"{flagged} flagged point(s) in {len(charts)} chart(s) of {len(h.calibrations)} "
          f"calibration(s)")
    if args.csv is not None:
        write_atomic(args.csv, chart_csv(charts), protected)
        print(f"points written to {args.csv}")
    if args.png is not None:
        write_atomic(args.png, chart_png(h.serial, charts), protected)
        print(f"charts written to {args.png}")
    return 1 if flagged else 0


def chart_csv(charts: list[QuantityChart]) -> str:
    """One row per point: quantity, session, date, value, mean, limits, broken rules."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for q in charts:
        lim = q.chart.limits
        for c, v, f in zip(q.calibrations, q.chart.values, q.chart.flags, strict=True):
            w.writerow([q.quantity, q.unit, c.session_id, c.uid, c.created_at, repr(v),
                        repr(lim.mean), repr(lim.sigma),
                        *(repr(lim.line(k)) for k in (-3, -2, -1, 1, 2, 3)),
                        ";".join(sorted(f))])
    return buf.getvalue()


def chart_png(serial: str, charts: list[QuantityChart]) -> bytes:
    """Every chart: points, mean, 1/2/3 sigma lines, flagged points in red."""
    fig, axes = figure(len(charts), f"unit {serial}: control charts (individuals)")
    for ax, q in zip(axes, charts, strict=True):
        lim = q.chart.limits
        xs = list(range(len(q.chart.values)))
        ax.plot(xs, q.chart.values, "o-", color="#1f5fa8", markersize=4)
        ax.axhline(lim.mean, color="black", linewidth=1)
        for k, style in ((1, ":"), (2, "--"), (3, "-")):
            for sign in (-1, 1):
                ax.axhline(lim.line(sign * k), color="#b03030", linestyle=style,
                           linewidth=0.8)
        bad = q.chart.out_of_control
        ax.plot(bad, [q.chart.values[i] for i in bad], "o", color="red", markersize=8,
                fillstyle="none")
        ax.set_title(f"{q.quantity} ({q.unit})", fontsize=9)
        ax.set_xticks(xs, [str(c.session_id) for c in q.calibrations], fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    return png_bytes(fig)
