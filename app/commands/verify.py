"""`magbench verify CERT.json --db PATH`: is a certificate intact, or what was altered."""

from __future__ import annotations

import argparse
from pathlib import Path

from procedures.store.select import db_arg, resolve_db


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `verify` subcommand."""
    p = subparsers.add_parser(
        "verify",
        help="check a certificate against its session: intact or altered, and what",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Recompute a certificate's content digest, its session's raw-data "
        "digest and its content from the session store, check its issue record in the "
        "certificate register and its PDF, and say what was checked and what was altered."
        "\n\nexit codes:\n"
        "  0  intact: every check was made and nothing is altered\n"
        "  1  ALTERED: the certificate, its PDF or its session's data changed since issue\n"
        "  2  a mistake in the command (a missing or unreadable file)\n"
        "  3  NOT FULLY CHECKED: nothing found altered, but the register or the PDF\n"
        "     could not be checked (each is named)",
    )
    p.add_argument("certificate", type=Path, metavar="CERT.json")
    p.add_argument("--db", type=db_arg, default=None, metavar="PATH|URL",
                   help="session store: an SQLite file or a postgresql:// URL")
    p.add_argument("--register", type=Path, default=None, metavar="FILE",
                   help="certificate-number register file (default: certificates.sqlite "
                   "next to an SQLite store; with a PostgreSQL store the lab register in "
                   "its database, or the file a bench issued from before it moved there)")
    p.add_argument("--pdf", type=Path, default=None, metavar="FILE",
                   help="the certificate's PDF (default: the .pdf next to CERT.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print what was checked; the exit code says intact, altered or not fully checked."""
    from procedures.certify import check

    rep = check(args.certificate, resolve_db(args.db), args.register,
                pdf_path=args.pdf)
    print(f"{rep.number}: {rep.verdict}")
    for line in rep.altered:
        print(f"  {line}")
    for line in rep.unchecked:
        print(f"  not checked: {line}")
    for line in rep.passed:
        print(f"  ok: {line}")
    for line in rep.notes:
        print(f"  note: {line}")
    return rep.exit_code
