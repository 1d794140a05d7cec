"""Shared pieces of the store commands: the --db option and a progress display."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from procedures import events
from procedures.events import (
    Acquiring,
    AttitudeStarted,
    Event,
    Fault,
    Paused,
    Resumed,
    RunAborted,
    SessionStarted,
    Settled,
    SettleDwell,
    SettleTimeout,
)
from procedures.fit_summary import FitSummary
from procedures.store import default_db_path
from procedures.store.interface import Store
from procedures.store.select import DB_ENV, db_arg, read_notice

#: what --db takes, for every command that opens a store (the GUI too)
DB_HELP = ("session store: an SQLite file or a postgresql:// URL "
           f"(default: ${DB_ENV}, else {default_db_path()})")


#: Notes for stderr once the command has done its work (`app.cli.main` prints them; a
#: command refused for a user's mistake drops them, so the mistake stays one line).
NOTICES: list[str] = []


def note_after(notice: str | None) -> None:
    """Say `notice` on stderr when the command succeeds."""
    if notice is not None:
        NOTICES.append(notice)


def flush_notices() -> None:
    """Print the notes kept by `note_after` (called by app.cli.main after the command)."""
    while NOTICES:
        print(NOTICES.pop(0), file=sys.stderr)


def open_to_read(db: str | Path | None) -> Store:
    """The store a command that only reads opens: read-only, never migrated; when it is an
    older schema read through an upgraded copy, the one-line notice goes to stderr once
    the command has succeeded."""
    from procedures.api import open_store

    store = open_store(db, create=False, read_only=True)
    note_after(read_notice(store))
    return store


def add_db(p: argparse.ArgumentParser) -> None:
    """The --db option every store command takes after the subcommand."""
    p.add_argument("--db", type=db_arg, default=None, metavar="PATH|URL", help=DB_HELP)


def _clock(seconds: float) -> str:
    s = max(0, int(round(seconds)))
    return f"{s // 60}:{s % 60:02d}"


class Progress:
    """A progress bar with ETA on stderr (one line per attitude when not a terminal)."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.quiet = quiet
        self.lock = threading.Lock()
        self.done = 0
        self.total = 0
        self.eta = 0.0
        self.current = ""
        self.settle = ""
        self.t0 = time.time()

    def __call__(self, e: Event) -> None:
        if isinstance(e, events.Notice):  # said even when quiet: it is about what the run uses
            with self.lock:
                self._line(e.message)
            return
        if isinstance(e, events.TargetReached | events.TargetNotReached):  # the run's outcome
            reached = "target reached: " if isinstance(e, events.TargetReached) else ""
            with self.lock:
                self._line(f"stop rule: {reached}{e.reason}")
            return
        if self.quiet:
            return
        with self.lock:
            match e:
                case SessionStarted():
                    extra = (f", resuming at plan entry {e.resumed_at}"
                             if e.resumed_at is not None else "")
                    self._line(f"session {e.id} ({e.uid[:12]}): unit {e.unit}, {e.procedure}, "
                               f"{e.attitudes} attitudes{extra}")
                case events.Progress():
                    self.done, self.total, self.eta = e.done, e.total, e.eta_s
                    self._bar(final=not self.tty)
                case AttitudeStarted():
                    a, t, p = e.commanded
                    self.current = f"{e.key} ({a:g}, {t:g}, {p:g})"
                    self.settle = "moving"
                    if self.tty:
                        self._bar()
                case Settled() | SettleDwell() if self.tty:
                    self.settle = e.state
                    self._bar()
                case Acquiring() if self.tty:
                    self.settle = "acquiring"
                    self._bar()
                case Fault() | Paused() | Resumed() | RunAborted() | SettleTimeout():
                    self._line(f"{e.kind}: {_describe(e.to_dict())}")

    def _bar(self, final: bool = False) -> None:
        width = 30
        frac = self.done / self.total if self.total else 0.0
        filled = int(round(width * frac))
        text = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
                f"{100 * frac:3.0f}%  elapsed {_clock(time.time() - self.t0)}  "
                f"ETA {_clock(self.eta)}")
        if self.tty:
            text += f"  {self.current} {self.settle}"
            self.stream.write("\r" + text[:160].ljust(100))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def _line(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r" + " " * 110 + "\r")
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def _describe(data: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in data.items())


def print_outcome(out: Any, stream: TextIO | None = None) -> None:
    """The result of a run: PASS/FAIL per check, or why it stopped."""
    s = stream or sys.stdout
    if out.status == "acquired":  # every attitude recorded, the fit refused
        s.write(f"session {out.session_id}: all {out.total} attitudes {out.error}; the data "
                f"are kept, refit with: magbench reanalyze {out.session_id} --free ...\n")
        return
    if out.status != "completed":
        s.write(f"session {out.session_id}: {out.status} after {out.done}/{out.total} "
                f"attitudes{': ' + out.error if out.error else ''}; "
                f"resume with: magbench resume {out.session_id}\n")
        return
    assert out.summary is not None  # a completed outcome carries its fit
    print_fit(out.session_id, out.revision, out.summary, s)


def print_fit(session_id: int, revision: int | None, summary: FitSummary,
              stream: TextIO | None = None) -> None:
    """A fit revision's decision, check by check (the GUI shows the same lines)."""
    s = stream or sys.stdout
    s.write(f"session {session_id}, fit revision {revision}: {summary.headline()}\n")
    for line in summary.lines():
        s.write(f"  {line}\n")
