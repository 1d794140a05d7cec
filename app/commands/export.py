"""`magbench export`: a session's readings as READINGS.csv (docs/readings-csv.md)."""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path
from typing import Any

from app.commands._store_args import add_db, open_to_read
from procedures.errors import ProceduresInputError
from procedures.outputs import check_output, store_files, write_atomic
from reports.register import default_path as default_register


def register(subparsers: Any) -> None:
    """Add the `export` subcommand."""
    p = subparsers.add_parser(
        "export", help="export a session's acquisition readings as READINGS.csv",
        description="Write the acquisition readings of every fully recorded attitude in the "
        "READINGS.csv format `magbench fit` reads; extra columns (role, key, seq, t_ms, "
        "host_time) are ignored by it.")
    p.add_argument("session", metavar="SESSION", help="session id (or uid prefix)")
    p.add_argument("--csv", type=Path, metavar="FILE", help="readings file to write")
    p.add_argument("--truth", type=Path, metavar="FILE",
                   help="(simulated sessions) write the probe's truth in the format of "
                   "magbench sim --unit-truth")
    p.add_argument("--role", choices=("all", "fit", "verify"), default="all",
                   help="which attitudes (fit: what the session's fit used; default all)")
    add_db(p)
    p.set_defaults(func=run)


COLUMNS = ["alpha_deg", "theta_deg", "phi_deg", "mx", "my", "mz", "ax", "ay", "az", "temp_c",
           "role", "key", "seq", "t_ms", "host_time"]


def export_csv(store: Any, session_id: int, role: str = "all") -> str:
    """The CSV text (floats in repr form, so a round trip keeps every reading exactly)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for entry, _, rows in store.acquisition(session_id):
        if role != "all" and entry.role != role:
            continue
        for r in rows:
            w.writerow([repr(entry.alpha_deg), repr(entry.theta_deg), repr(entry.phi_deg),
                        *map(repr, r.mag), *map(repr, r.acc), repr(r.temp_c), entry.role,
                        entry.key, r.seq, r.t_ms, repr(r.host_time)])
    return buf.getvalue()


def run(args: argparse.Namespace) -> int:
    """Handle `magbench export`."""
    from procedures.store.select import resolve_db

    if args.csv is None and args.truth is None:
        raise ProceduresInputError("export: give --csv FILE (and/or --truth FILE)")
    store = open_to_read(args.db)
    where = resolve_db(args.db)  # a database on a server has no files to protect here
    protected = _protected(where) if isinstance(where, Path) else []
    truth_protected = protected + ([("the --csv output", args.csv)] if args.csv else [])
    if args.csv is not None:  # both refused before either is written
        check_output(args.csv, protected)
    if args.truth is not None:
        check_output(args.truth, truth_protected)
    sid = store.resolve(args.session)
    if args.csv is not None:
        text = export_csv(store, sid, args.role)
        write_atomic(args.csv, text, protected)
        print(f"session {sid}: {text.count(chr(10)) - 1} readings written to {args.csv}")
    if args.truth is not None:
        info = store.session(sid)
        if not info.simulated or not info.sim:
            raise ProceduresInputError(f"session {sid} is not simulated: it has no truth")
        field = info.bench["field"]
        doc = {**info.sim["truth"],
               "noise": {"mag_nt": info.sim["mag_noise_nt"],
                         "acc_ms2": info.sim["acc_noise_ms2"]},
               "field": {"total_nt": field["total_nt"], "dip_deg": field["dip_deg"]},
               "alpha0_deg": info.sim["alpha0_deg"],
               "channel_lag_s": info.sim.get("channel_lag_s", 0.0)}
        write_atomic(args.truth, json.dumps(doc, indent=2) + "\n", truth_protected)
        print(f"session {sid}: simulated probe truth written to {args.truth}")
    return 0


def _protected(db: Path) -> list[tuple[str, str | Path]]:
    """What an export must never overwrite: the store it reads and its register."""
    out: list[tuple[str, str | Path]] = [("the session store", p) for p in store_files(db)]
    out += [("the certificate register", p) for p in store_files(default_register(db))]
    return out
