"""`magbench certificate SESSION --out DIR`: PDF, JSON and firmware files for a fit."""

from __future__ import annotations

import argparse
from pathlib import Path

from procedures.store.select import db_arg, resolve_db


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `certificate` subcommand."""
    p = subparsers.add_parser(
        "certificate",
        help="issue a calibration certificate (PDF, JSON, C header, coefficient file)",
        description="Issue a calibration certificate for a session's fit revision: a PDF "
        "for people, a JSON file for machines (schema certificate-v2) and coefficient "
        "files for firmware. Each takes the lab's next certificate number (from the lab "
        "register in the database when the store is PostgreSQL). Files are "
        "written atomically and never over an existing file, the store or the register.",
    )
    p.add_argument("session", metavar="SESSION", help="session id or uid")
    p.add_argument("--db", type=db_arg, default=None, metavar="PATH|URL",
                   help="session store: an SQLite file or a postgresql:// URL (default: "
                   "$MAGBENCH_DB, else the default file)")
    p.add_argument("--revision", type=int, default=None, metavar="N",
                   help="fit revision to certify (default: the latest)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--lab", type=Path, default=None, metavar="FILE",
                   help="lab file (default: lab.toml next to the session store)")
    p.add_argument("--register", type=Path, default=None, metavar="FILE",
                   help="certificate-number register of an SQLite store (default: "
                   "certificates.sqlite next to it; a PostgreSQL store's is the lab register "
                   "in its database)")
    p.add_argument("--customer", default=None, help="customer (default: from the lab file)")
    p.add_argument("--authoriser", default=None,
                   help="authorising signatory (default: from the lab file)")
    p.add_argument("--template", type=Path, default=None, metavar="FILE",
                   help="typst template (default: the lab file's, else the built-in one)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Issue the certificate and say where its files are."""
    from procedures.certify import issue

    db = resolve_db(args.db)
    files = issue(db, args.session, args.out, revision=args.revision, lab_path=args.lab,
                  register_path=args.register, customer=args.customer,
                  authoriser=args.authoriser, template=args.template)
    print(f"certificate {files.number}: {files.verdict}")
    for path in (files.pdf, files.json, files.header, files.coefficients):
        print(f"  {path}")
    return 0
