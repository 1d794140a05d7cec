"""`magbench resume`: continue a session at its first attitude not fully recorded."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._store_args import add_db, print_outcome
from app.commands.run import listeners_for


def register(subparsers: Any) -> None:
    """Add the `resume` subcommand."""
    p = subparsers.add_parser(
        "resume", help="continue an interrupted session (after a fault, an abort or a crash)",
        description="Continue at the first attitude not fully recorded (finished attitudes "
        "are never replayed, none is skipped), then fit, verify and store.")
    p.add_argument("session", metavar="SESSION", help="session id (or uid prefix)")
    p.add_argument("--seed", type=int, help="seed of the simulated probe's noise")
    p.add_argument("--events", metavar="FILE.jsonl", help="append every event as JSON lines")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_db(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench resume`."""
    from procedures.api import resume_session
    from procedures.interrupt import sigterm_as_interrupt

    progress, listeners = listeners_for(args)
    try:
        with sigterm_as_interrupt():  # SIGTERM while homing ends as Ctrl-C does
            out = resume_session(args.session, db=args.db, listeners=listeners, seed=args.seed)
    finally:
        progress.close()
        for listener in listeners[1:]:
            listener.close()
    print_outcome(out)
    return out.exit_code
