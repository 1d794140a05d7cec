"""`magbench reanalyze`: refit stored raw data as a new revision and show what changed."""

from __future__ import annotations

import argparse
from typing import Any

from app.commands._store_args import add_db, print_fit
from calibration.fit import FREE_CHOICES, ROBUST_CHOICES
from procedures.analysis import DEFAULT_FREE, DEFAULT_ROBUST
from procedures.field_choice import BLOCK_S_MAX, BLOCK_S_MIN, DEFAULT_BLOCK_S, FIELD_CHOICES
from procedures.fit_summary import FitSummary, verdict_word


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
                   f"{','.join(FREE_CHOICES)}, or 'none' (default: {','.join(DEFAULT_FREE)})")
    p.add_argument("--robust", nargs="?", const=DEFAULT_ROBUST, default=None,
                   choices=ROBUST_CHOICES,
                   help=f"robust loss ({DEFAULT_ROBUST} when given without a value)")
    p.add_argument("--field", default=None, choices=FIELD_CHOICES,
                   help="which field the fit expects: the site field plus the reference "
                   "magnetometer's variation (reference), the dip floated per temperature "
                   "plateau (float-plateau), total field and dip per block of run time "
                   "(float-block), or the bench's field as stated (fixed); default: "
                   "reference when the session has reference frames, else fixed")
    p.add_argument("--field-block-s", type=float, default=None, metavar="S",
                   help=f"block length of --field float-block, {BLOCK_S_MIN:g} to "
                   f"{BLOCK_S_MAX:g} s (default {DEFAULT_BLOCK_S:g})")
    p.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                   help="processes computing the fits of --all (default: one per core); the "
                   "revisions are stored in session order whatever N")
    add_db(p)
    p.set_defaults(func=run)


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 256:
        raise argparse.ArgumentTypeError(f"--jobs {text!r}: a number of processes, 1 to 256")
    return n


def _free(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    if text.strip().lower() == "none":
        return ()
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _changes(old: FitSummary, new: FitSummary) -> list[str]:
    out = []
    for name, c in new.checks.items():
        o = old.checks.get(name)
        a, b = None if o is None else o.max_abs, c.max_abs
        if a is None or b is None:
            continue
        out.append(f"  {name:<12} max |error| {a:.4f} -> {b:.4f} {c.unit} "
                   f"({b - a:+.4f})")
    for key in ("alpha0_deg", "dip_deg"):
        x, y = getattr(old, key), getattr(new, key)
        if x is not None and y is not None:
            out.append(f"  {key:<12} {x:.4f} -> {y:.4f} ({y - x:+.4f})")
    return out


def run(args: argparse.Namespace) -> int:
    """Handle `magbench reanalyze`."""
    from procedures.api import open_store
    from procedures.reanalysis import default_jobs, reanalyze_many
    from procedures.store.select import resolve_db

    db = resolve_db(args.db)
    store = open_store(db, create=False)
    if args.all:
        targets = [sid for sid in store.session_ids() if store.next_plan_index(sid) is None]
        if not targets:
            print("no fully recorded sessions to reanalyze")
            return 0
    else:
        targets = [store.resolve(args.session)]
    jobs = default_jobs() if args.jobs is None else args.jobs
    worst = 0
    for new, prev in reanalyze_many(store, db, targets, jobs, free=_free(args.free),
                                    robust=args.robust, field=args.field,
                                    field_block_s=args.field_block_s):
        sid = new.session_id
        print_fit(sid, new.revision, new.summary)
        if prev is not None:
            verdict = ("unchanged" if prev.passed == new.passed else
                       f"{verdict_word(prev.passed)} -> {verdict_word(new.passed)}")
            print(f"  changes from revision {prev.revision} (decision {verdict}):")
            for line in _changes(prev.summary, new.summary):
                print(line)
        worst = max(worst, 0 if new.passed else 1)
    return worst
