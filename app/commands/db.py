"""`magbench db`: operations on whole stores; `db copy` moves a bench's SQLite store
onto the lab's PostgreSQL database (procedures.store.copy)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the `db` subcommand group."""
    p = subparsers.add_parser("db", help="copy a store onto the lab database",
                              description="Operations on whole session stores.")
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    c = sub.add_parser(
        "copy", help="copy an SQLite store's sessions into a PostgreSQL database",
        description="Copy every session (with its fits and events) of an SQLite store into "
                    "a PostgreSQL database, checking each copy's raw-data digest. A second "
                    "copy adds nothing; a session in both with different data is refused "
                    "and nothing is written. The SQLite file is only read. Certificates "
                    "issued from the file stay in the register next to it.")
    c.add_argument("source", metavar="SQLITE_FILE", help="the bench's session store file")
    c.add_argument("--to", required=True, metavar="URL",
                   help="the lab database, a postgresql:// URL")
    c.set_defaults(func=run_copy)


def run_copy(args: argparse.Namespace) -> int:
    """Handle `magbench db copy`."""
    from app.errors import UserError
    from procedures.store import SessionStore
    from procedures.store.copy import UID_SHOWN, copy_store
    from procedures.store.postgres import PostgresStore, shown_url
    from procedures.store.select import is_url

    if is_url(args.source):
        raise UserError(f"db copy: the source {shown_url(args.source)} is a database "
                        "URL; give the bench's SQLite store file")
    if not is_url(args.to):
        raise UserError(f"db copy: --to {args.to!r} is not a postgresql:// URL")
    source = SessionStore(Path(args.source), create=False)  # never created nor initialised
    try:
        dest = PostgresStore(args.to)
        try:
            report = copy_store(source, dest)
        finally:
            dest.close()
    finally:
        source.close()
    for s in report.sessions:
        what = f"copied as {s.dest_id}" if s.copied else f"already there as {s.dest_id}"
        print(f"session {s.source_id} ({s.uid[:UID_SHOWN]}): {what}, digest {s.digest[:12]}")
    print(f"copied {report.copied} sessions, {report.already_there} already there, "
          f"digests equal ({report.sessions_checked} checked)")
    return 0
