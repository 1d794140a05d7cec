"""`magbench history SERIAL`: every calibration of a unit, its parameters and their drift."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

from app.commands._store_args import add_db, open_to_read
from procedures.fit_summary import verdict_word
from procedures.history import UnitHistory


def register(subparsers: Any) -> None:
    """Add the `history` subcommand."""
    p = subparsers.add_parser(
        "history", help="a unit's calibrations across benches and their drift",
        description="Every calibration of a unit (the latest fit revision of each session "
                    "that is not verify-only), each parameter with U (k=2), and its drift "
                    "between consecutive calibrations; SIGNIFICANT when |drift| > U.")
    p.add_argument("serial", metavar="SERIAL", help="the unit's serial")
    p.add_argument("--png", metavar="FILE", type=Path, help="also plot the parameters to FILE")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    add_db(p)
    p.set_defaults(func=run)


def protected_outputs(db: str | Path | None) -> list[tuple[str, str | Path]]:
    """What an output file must never be: the session store (and its journal files)."""
    from procedures.outputs import store_files
    from procedures.store.select import resolve_db

    where = resolve_db(db)
    return [] if isinstance(where, str) else [("the session store", p)
                                             for p in store_files(where)]


def run(args: argparse.Namespace) -> int:
    """Handle `magbench history`."""
    from procedures.history import read_history
    from procedures.outputs import check_output, write_atomic

    protected = protected_outputs(args.db)
    if args.png is not None:  # refused before anything is read
        check_output(args.png, protected)
    with contextlib.closing(open_to_read(args.db)) as store:
        h = read_history(args.serial, store)
    if args.json:
        json.dump(to_json(h), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for line in table(h):
            print(line)
    if args.png is not None:
        write_atomic(args.png, history_png(h), protected)
        if not args.json:
            print(f"plot written to {args.png}")
    return 0


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def to_json(h: UnitHistory) -> dict[str, Any]:
    """The history as JSON-ready data (NaN as null)."""
    return {
        "serial": h.serial, "n_sessions": h.n_sessions,
        "calibrations": [{
            "session": c.session_id, "uid": c.uid, "bench": c.bench_id,
            "created_at": c.created_at, "revision": c.revision, "passed": c.passed,
            "parameters": {n: {"value": p.value, "u1": p.u1, "U_k2": p.expanded,
                               "unit": p.unit} for n, p in c.parameters.items()},
            "verification": {k: _num(v) for k, v in c.verification.items()},
        } for c in h.calibrations],
        "drifts": [{"parameter": d.name, "from_session": d.from_session,
                    "to_session": d.to_session, "diff": d.diff, "U_k2": d.expanded,
                    "unit": d.unit, "significant": d.significant} for d in h.drifts],
    }


def decimals(u: float) -> int:
    """Decimals that show U (k=2) to two significant digits."""
    if not (math.isfinite(u) and u > 0):
        return 6
    return max(0, 1 - math.floor(math.log10(u)))


def table(h: UnitHistory) -> list[str]:
    """The history as text: the calibrations, then each parameter with its drifts."""
    cals = h.calibrations
    out = [f"unit {h.serial}: {len(cals)} calibration(s) in {h.n_sessions} session(s)"]
    if not cals:
        out.append("  no fitted calibration yet (only verify-only or unfitted sessions)")
        return out
    out.append(f"{'session':>7}  {'date':<10}  {'bench':<12} {'rev':>3}  {'verdict':<12}"
               f" {'az RMS':>8} {'az max':>8}  (deg, after correction)")
    for c in cals:
        verdict = verdict_word(c.passed)
        rms, mx = c.verification["azimuth_rms_after"], c.verification["azimuth_max_after"]
        out.append(f"{c.session_id:>7}  {c.date:<10}  {c.bench_id:<12} {c.revision:>3}  "
                   f"{verdict:<12} {rms:>8.4f} {mx:>8.4f}")
    drift = {(d.name, d.to_session): d for d in h.drifts}
    for name in h.parameter_names():
        unit = next(c.parameters[name].unit for c in cals if name in c.parameters)
        out.append(f"{name} ({unit}), value +- U (k=2)")
        for c in cals:
            p = c.parameters.get(name)
            if p is None:
                continue
            n = decimals(p.expanded)
            line = f"  {c.session_id:>5}  {c.date:<10}  {p.value:>14.{n}f} +- {p.expanded:.{n}f}"
            d = drift.get((name, c.session_id))
            if d is not None:
                m = decimals(d.expanded)
                line += (f"   drift {d.diff:+.{m}f} +- {d.expanded:.{m}f}"
                         f"{'  SIGNIFICANT' if d.significant else ''}")
            out.append(line)
    n_sig = sum(d.significant for d in h.drifts)
    out.append(f"{n_sig} significant drift(s) (|drift| > U) among {len(h.drifts)}")
    return out


def png_bytes(fig: Any) -> bytes:
    """A matplotlib figure as PNG bytes (written by the caller, atomically)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return buf.getvalue()


def figure(n_panels: int, title: str) -> tuple[Any, list[Any]]:
    """A headless figure with a grid of `n_panels` axes (4 columns)."""
    from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global state

    cols = min(4, max(1, n_panels))
    rows = max(1, math.ceil(n_panels / cols))
    # fixed margins: constrained layout took over 30 s for 26 panels on a loaded machine
    fig = Figure(figsize=(4.2 * cols, 2.8 * rows + 0.6))
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.6 / (2.8 * rows + 0.6),
                        top=1 - 0.9 / (2.8 * rows + 0.6), wspace=0.35, hspace=0.55)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n_panels)]
    for ax in axes:
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_xlabel("session", fontsize=7)
    fig.suptitle(title)
    return fig, axes


def history_png(h: UnitHistory) -> bytes:
    """Every parameter of the unit against its calibrations, with U (k=2) bars."""
    names = h.parameter_names()
    fig, axes = figure(len(names), f"unit {h.serial}: calibration history (U, k=2)")
    labels = [str(c.session_id) for c in h.calibrations]
    for ax, name in zip(axes, names, strict=True):
        xs = [i for i, c in enumerate(h.calibrations) if name in c.parameters]
        ps = [h.calibrations[i].parameters[name] for i in xs]
        ax.errorbar(xs, [p.value for p in ps], yerr=[p.expanded for p in ps], fmt="o-",
                    capsize=3)
        ax.set_title(f"{name} ({ps[0].unit})", fontsize=9)
        ax.set_xticks(range(len(labels)), labels, fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    return png_bytes(fig)
