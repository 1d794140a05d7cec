"""`magbench reanalyze`: refit stored raw data as a new revision and show what changed."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._store_args import add_db, print_fit
from calibration.fit import FREE_CHOICES, ROBUST_CHOICES


def register(subparsers: Any) -> None:
    """Add the `reanalyze` subcommand."""
    p = subparsers.add_parser(
        "reanalyze", help="refit a stored session's raw data (a new revision; nothing is "
        "overwritten)",
        description="Fit the stored raw readings again with other options, store the fit as "
        "a new revision, and show what changed against the previous one. Exit code 0 if "
        "every refit passes, 1 if one is out of tolerance, 2 on an error.")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("session", nargs="?", metavar="SESSION", help="session id (or uid prefix)")
    who.add_argument("--all", action="store_true", help="every fully recorded session")
    p.add_argument("--free", default=None,
                   help=f"bench quantities to estimate, comma-separated from "
                   f"{','.join(FREE_CHOICES)}, or 'none' (default: dip,alpha0)")
    p.add_argument("--robust", nargs="?", const="soft_l1", default=None, choices=ROBUST_CHOICES,
                   help="robust loss (soft_l1 when given without a value)")
    add_db(p)
    p.set_defaults(func=run)


def _free(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    if text.strip().lower() == "none":
        return ()
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _changes(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    out = []
    for name, c in new.get("checks", {}).items():
        o = old.get("checks", {}).get(name, {})
        a, b = o.get("max_abs"), c.get("max_abs")
        if a is None or b is None:
            continue
        out.append(f"  {name:<12} max |error| {a:.4f} -> {b:.4f} {c['unit']} "
                   f"({b - a:+.4f})")
    for key in ("alpha0_deg", "dip_deg"):
        if key in old and key in new and old[key] is not None and new[key] is not None:
            out.append(f"  {key:<12} {old[key]:.4f} -> {new[key]:.4f} "
                       f"({new[key] - old[key]:+.4f})")
    return out


def run(args: argparse.Namespace) -> int:
    """Handle `magbench reanalyze`."""
    from procedures.api import open_store, reanalyze

    store = open_store(args.db, create=False)
    if args.all:
        targets = [sid for sid in store.session_ids() if store.next_plan_index(sid) is None]
        if not targets:
            print("no fully recorded sessions to reanalyze")
            return 0
    else:
        targets = [store.resolve(args.session)]
    worst = 0
    for sid in targets:
        new, prev = reanalyze(sid, db=store, free=_free(args.free), robust=args.robust)
        print_fit(sid, new.revision, new.passed, new.summary)
        if prev is not None:
            verdict = ("unchanged" if prev.passed == new.passed else
                       f"{'PASS' if prev.passed else 'FAIL'} -> {'PASS' if new.passed else 'FAIL'}")
            print(f"  changes from revision {prev.revision} (decision {verdict}):")
            for line in _changes(prev.summary, new.summary):
                print(line)
        worst = max(worst, 0 if new.passed else 1)
    return worst
