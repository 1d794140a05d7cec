"""Shared pieces of the store commands: the --db option and a progress display."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from procedures.engine import Event
from procedures.store import default_db_path


def add_db(p: argparse.ArgumentParser) -> None:
    """The --db option every store command takes after the subcommand."""
    p.add_argument("--db", type=Path, default=None, metavar="PATH",
                   help=f"session store (default: {default_db_path()})")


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
        if e.kind == "notice":  # said even when quiet: it is about what the run uses
            with self.lock:
                self._line(str(e.data.get("message", "")))
            return
        if self.quiet:
            return
        with self.lock:
            if e.kind == "session":
                resumed = e.data.get("resumed_at")
                extra = f", resuming at plan entry {resumed}" if resumed is not None else ""
                self._line(f"session {e.data['id']} ({e.data['uid'][:12]}): unit "
                           f"{e.data['unit']}, {e.data['procedure']}, "
                           f"{e.data['attitudes']} attitudes{extra}")
            elif e.kind == "progress":
                self.done, self.total, self.eta = e.data["done"], e.data["total"], e.data["eta_s"]
                self._bar(final=not self.tty)
            elif e.kind == "attitude":
                a, t, p = e.data["commanded"]
                self.current = f"{e.data['key']} ({a:g}, {t:g}, {p:g})"
                self.settle = "moving"
                if self.tty:
                    self._bar()
            elif e.kind == "settle" and self.tty:
                self.settle = e.data["state"]
                self._bar()
            elif e.kind == "acquire" and self.tty:
                self.settle = "acquiring"
                self._bar()
            elif e.kind in ("fault", "pause", "resume", "abort", "settle_timeout"):
                self._line(f"{e.kind}: {_describe(e.data)}")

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
    print_fit(out.session_id, out.revision, out.passed, out.summary or {}, s)


def print_fit(session_id: int, revision: int | None, passed: bool | None,
              summary: dict[str, Any], stream: TextIO | None = None) -> None:
    """A fit revision's decision, check by check."""
    s = stream or sys.stdout
    verdict = "PASS" if passed else "FAIL"
    s.write(f"session {session_id}, fit revision {revision}: {verdict} "
            f"({summary.get('verified_on', '')}, {summary.get('n_verify_attitudes', '?')} "
            f"attitudes)\n")
    s.write(f"  decision rule: {summary.get('decision_rule', 'not stated')}\n")
    if not passed and summary.get("worst_finding"):
        n = len(summary.get("findings") or [])
        s.write(f"  FAIL because {summary['worst_finding']}"
                f"{f' (and {n - 1} more finding(s))' if n > 1 else ''}\n")
    found = summary.get("findings") or []
    for name, c in summary.get("checks", {}).items():
        v = c.get("max_abs")
        vs = "n/a" if v is None else f"{v:.4f}"
        mine = [f for f in found if f.get("quantity") == name]
        state = ("ok" if c["ok"] else "OUT" if not mine or any(
            f.get("outside_tolerance") for f in mine) else "GUARD BAND")
        s.write(f"  {name:<12} max |error| {vs:>10} {c['unit']:<3} limit {c['limit']:g} "
                f"{state}\n")
    after = summary.get("verification", {}).get("after", {}).get("azimuth", {})
    if after:
        s.write(f"  azimuth RMS after correction {after.get('rms', float('nan')):.4f} deg; "
                f"alpha0 {summary.get('alpha0_deg', float('nan')):.3f} deg, "
                f"dip {summary.get('dip_deg', float('nan')):.3f} deg\n")
