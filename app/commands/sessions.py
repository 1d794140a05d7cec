"""`magbench sessions`: list stored sessions, filter them, or show one."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from typing import Any

from app.commands._store_args import add_db, open_to_read, print_fit
from procedures import events
from procedures.fit_summary import FitSummary

#: the stored events a session's description lists
_SHOWN_EVENTS = frozenset(e.kind for e in events.STORED)


def register(subparsers: Any) -> None:
    """Add the `sessions` subcommand."""
    p = subparsers.add_parser("sessions", help="list and filter stored sessions",
                              description="List sessions (newest last), or show one.")
    p.add_argument("session", nargs="?", metavar="SESSION", help="show this session in detail")
    p.add_argument("--unit", metavar="SN", help="only this probe serial")
    p.add_argument("--status", help="only this status (complete, interrupted, failed, ...)")
    p.add_argument("--procedure", metavar="NAME", help="only this procedure")
    p.add_argument("--bench", metavar="ID", help="only sessions run on this bench (its id)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    add_db(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench sessions`."""
    from pathlib import Path

    from procedures.store.select import resolve_db

    path = resolve_db(args.db)
    if isinstance(path, Path) and not path.exists() and not args.session:
        print(f"no sessions (no store at {path} yet)")
        return 0
    store = open_to_read(path)  # a listing never migrates the file it lists
    if args.session:
        return _show(store, store.resolve(args.session), args.json)
    rows = []
    for sid in store.session_ids():
        s = store.summary(sid)
        if args.unit and s.info.unit_serial != args.unit:
            continue
        if args.status and s.status != args.status:
            continue
        if args.procedure and s.info.procedure_name != args.procedure:
            continue
        if args.bench and bench_id(s.info) != args.bench:
            continue
        rows.append(s)
    if args.json:
        json.dump([{"id": s.info.id, "uid": s.info.uid, "created_at": s.info.created_at,
                    "unit": s.info.unit_serial, "model": s.info.probe_model,
                    "procedure": s.info.procedure_name, "bench": bench_id(s.info),
                    "status": s.status,
                    "done": s.n_done, "planned": s.n_planned, "readings": s.n_readings,
                    "fit_revision": s.last_fit_revision, "passed": s.last_fit_passed,
                    "simulated": s.info.simulated} for s in rows], sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"{'id':>4}  {'created (UTC)':<19}  {'unit':<10} {'procedure':<14} {'status':<12}"
          f"{'done':>9} {'readings':>9}  result")
    for s in rows:
        res = "-" if s.last_fit_revision is None else (
            f"r{s.last_fit_revision} {'PASS' if s.last_fit_passed else 'FAIL'}")
        print(f"{s.info.id:>4}  {s.info.created_at[:19].replace('T', ' '):<19}  "
              f"{s.info.unit_serial:<10} {s.info.procedure_name:<14} {s.status:<12}"
              f"{f'{s.n_done}/{s.n_planned}':>9} {s.n_readings:>9}  {res}"
              f"{'  (sim)' if s.info.simulated else ''}")
    return 0


def bench_id(info: Any) -> str:
    """The bench a session ran on, as its stored bench file names it."""
    return str(info.bench.get("id", info.bench_id))


def _show(store: Any, sid: int, as_json: bool) -> int:
    s = store.summary(sid)
    i = s.info
    if as_json:
        json.dump({"id": i.id, "uid": i.uid, "status": s.status, "unit": i.unit_serial,
                   "probe": {"model": i.probe_model, "serial": i.probe_serial,
                             "firmware": i.probe_firmware},
                   "bench": i.bench, "procedure": i.procedure_name,
                   "procedure_sha256": i.procedure_sha256, "raw_sha256": store.raw_digest(sid),
                   "events": [{"t": t, "kind": k, **d} for t, k, _, d in store.events(sid)],
                   "fits": [{"revision": f.revision, "created_at": f.created_at,
                             "options": f.options, "passed": f.passed, "summary": f.summary}
                            for f in store.fits(sid)]}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"session {i.id}  uid {i.uid}  status {s.status}"
          f"{'  (simulated)' if i.simulated else ''}")
    print(f"  created {i.created_at} by {i.operator}; magbench {i.software_version}")
    print(f"  probe {i.probe_model} serial {i.probe_serial} firmware {i.probe_firmware}")
    print(f"  bench {i.bench_id} ({i.bench.get('lab', '')}); field {i.bench['field']['source']}"
          f" |T| {i.bench['field']['total_nt']:.1f} nT, dip {i.bench['field']['dip_deg']:.3f} deg")
    print(f"  procedure {i.procedure_name} sha256 {i.procedure_sha256[:16]}...")
    print(f"  attitudes {s.n_done}/{s.n_planned} recorded, {s.n_readings} readings; "
          f"raw data sha256 {store.raw_digest(sid)[:16]}...")
    for t, kind, _, data in store.events(sid):
        if kind in _SHOWN_EVENTS:
            detail = ", ".join(f"{k}={v}" for k, v in data.items())
            when = datetime.fromtimestamp(t, UTC).strftime("%H:%M:%S")
            print(f"  {when} {kind:<14} {detail}")
    for f in store.fits(sid):
        print_fit(sid, f.revision, FitSummary.from_dict(f.summary))
    return 0
