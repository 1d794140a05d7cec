"""`magbench db`: operations on whole stores; `db copy` moves a bench's SQLite store
onto the lab's PostgreSQL database (procedures.store.copy), `db roles` makes its bench and
viewer roles (procedures.store.pg_roles)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.commands._store_args import note_after


def register(subparsers: Any) -> None:
    """Add the `db` subcommand group."""
    p = subparsers.add_parser("db", help="copy a store onto the lab database, make its roles",
                              description="Operations on whole session stores.")
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    c = sub.add_parser(
        "copy", help="copy an SQLite store's sessions into a PostgreSQL database",
        description="Copy every session (with its fits and events) of an SQLite store into "
                    "a PostgreSQL database, checking each copy's raw-data digest. A second "
                    "copy adds nothing; a session in both with different data is refused "
                    "and nothing is written. The SQLite file is only read. The numbers and "
                    "issue records of the bench's certificate register (certificates.sqlite "
                    "next to the file, or --register) go into the lab register, so its "
                    "certificates verify against the database and no new number repeats "
                    "one of them.")
    c.add_argument("source", metavar="SQLITE_FILE", help="the bench's session store file")
    c.add_argument("--to", required=True, metavar="URL",
                   help="the lab database, a postgresql:// URL")
    c.add_argument("--register", type=Path, default=None, metavar="FILE",
                   help="the bench's certificate register (default: certificates.sqlite "
                   "next to SQLITE_FILE, if there is one)")
    c.set_defaults(func=run_copy)
    r = sub.add_parser(
        "roles", help="make the lab database's bench and viewer roles",
        description="Make (if missing, without a login) and grant the roles of a lab "
                    "database: a bench role may read and insert but never update or delete "
                    "(a run records, a resume continues, a refit adds a revision), a viewer "
                    "role may only read. Run it as the database's owner; it creates or "
                    "migrates the magbench schema first. Give each bench or person a login "
                    "in a role: CREATE ROLE bench3 LOGIN PASSWORD '...' IN ROLE NAME.")
    r.add_argument("url", metavar="URL", help="the lab database, a postgresql:// URL of its "
                                              "owner")
    r.add_argument("--bench-role", metavar="NAME", default=None,
                   help="the role benches record as (select, insert)")
    r.add_argument("--viewer-role", metavar="NAME", default=None,
                   help="the role viewers read as (select)")
    r.set_defaults(func=run_roles)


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
    from procedures.certify import import_register
    from reports.register import default_path

    reg = args.register or default_path(Path(args.source))
    if args.register is not None and not reg.is_file():
        raise UserError(f"db copy: --register {reg}: no such file")
    # never created, initialised nor migrated: an older schema is read through a copy
    source = SessionStore(Path(args.source), read_only=True)
    note_after(source.notice)
    try:
        dest = PostgresStore(args.to)
        try:
            report = copy_store(source, dest)
            imported = (import_register(args.to, dest.identity, reg) if reg.is_file()
                        else None)
        finally:
            dest.close()
    finally:
        source.close()
    for s in report.sessions:
        what = f"copied as {s.dest_id}" if s.copied else f"already there as {s.dest_id}"
        print(f"session {s.source_id} ({s.uid[:UID_SHOWN]}): {what}, digest {s.digest[:12]}")
    print(f"copied {report.copied} sessions, {report.already_there} already there, "
          f"digests equal ({report.sessions_checked} checked)")
    if imported is not None:
        numbers, issued, there = imported
        print(f"certificate register {reg}: {numbers} numbers and {issued} issue records "
              f"added to the lab register, {there} already there")
    return 0


def run_roles(args: argparse.Namespace) -> int:
    """Handle `magbench db roles`."""
    from app.errors import UserError
    from procedures.store.pg_roles import check_role_name
    from procedures.store.postgres import PostgresStore
    from procedures.store.select import is_url

    if not is_url(args.url):
        raise UserError(f"db roles: {args.url!r} is not a postgresql:// URL (roles are "
                        "PostgreSQL's; an SQLite store has none)")
    if args.bench_role is None and args.viewer_role is None:
        raise UserError("db roles: give --bench-role NAME, --viewer-role NAME or both")
    bench = None if args.bench_role is None else check_role_name(args.bench_role,
                                                                 "--bench-role")
    viewer = None if args.viewer_role is None else check_role_name(args.viewer_role,
                                                                   "--viewer-role")
    with PostgresStore(args.url) as store:
        done = store.grant_roles(bench, viewer)
        where = store.url
    for g in done:
        what = ("select, insert (never update, delete)" if g.kind == "bench"
                else "select only")
        how = "made without a login" if g.created else "existing role"
        print(f"{g.kind} role {g.role} ({how}): {what} on {where}")
    made = [g.role for g in done if g.created]
    if made:
        print(f"give logins with: CREATE ROLE NAME LOGIN PASSWORD '...' IN ROLE {made[0]}")
    return 0
