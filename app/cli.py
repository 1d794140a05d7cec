"""The `magbench` command line: one subcommand per module in app/commands/."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence

from app import __version__
from app.errors import USER_ERRORS

# Each module in app/commands/ has `register(subparsers)`, which adds its subcommand and
# sets `func(args) -> int` as the handler.
COMMANDS: list[str] = [
    "fit",
    "correct",
    "sim",
    "run",
    "resume",
    "sessions",
    "reanalyze",
    "export",
    "procedures",
    "design",
    "certificate",
    "verify",
    "check",
    "db",
    "history",
    "control_chart",
    "gui",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="magbench", description="Calibration bench for borehole inclinometer probes."
    )
    parser.add_argument("--version", action="version", version=f"magbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"app.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from app.commands._store_args import NOTICES, flush_notices

    try:
        rc = int(args.func(args))
    except USER_ERRORS as exc:
        NOTICES.clear()  # a user's mistake is one line
        print(f"magbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        NOTICES.clear()
        print("magbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _reader_gone()
    flush_notices()  # stderr: after the command's own output, only when it succeeded
    return rc


def _reader_gone() -> int:
    """The reader of stdout left (`magbench sessions | head -1`): not an error of ours.

    Point stdout at /dev/null so the interpreter's last flush cannot fail again, and exit
    as a tool killed by SIGPIPE would (128 + 13), which no script reads as 0, 1 or 2.
    """
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 141


if __name__ == "__main__":
    sys.exit(main())
