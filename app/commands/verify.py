"""`magbench verify CERT.json --db PATH`: is a certificate intact, or what was altered."""

from __future__ import annotations

import argparse
from pathlib import Path

from procedures.store import default_db_path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `verify` subcommand."""
    p = subparsers.add_parser(
        "verify",
        help="check a certificate against its session: intact or altered, and what",
        description="Recompute a certificate's content digest, its session's raw-data "
        "digest and its content from the session store, and say intact (exit 0) or "
        "altered, and what (exit 1).",
    )
    p.add_argument("certificate", type=Path, metavar="CERT.json")
    p.add_argument("--db", type=Path, default=None, help="session store")
    p.add_argument("--register", type=Path, default=None, metavar="FILE",
                   help="certificate-number register (default: certificates.sqlite next to "
                   "the session store; skipped when absent)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print what was checked; exit 1 when anything was altered."""
    from procedures.certify import check

    rep = check(args.certificate, args.db or default_db_path(), args.register)
    if rep.intact:
        print(f"{rep.number}: intact")
        for line in rep.passed:
            print(f"  ok: {line}")
        for line in rep.notes:
            print(f"  note: {line}")
        return 0
    print(f"{rep.number}: ALTERED")
    for line in rep.altered:
        print(f"  {line}")
    for line in rep.passed:
        print(f"  ok: {line}")
    for line in rep.notes:
        print(f"  note: {line}")
    return 1
