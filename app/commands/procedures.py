"""`magbench procedures`: the built-in procedures (or given files) with estimated durations."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    """Add the `procedures` subcommand."""
    p = subparsers.add_parser(
        "procedures", help="list built-in procedures with their estimated duration",
        description="List the built-in procedures (or check procedure files) with the number "
        "of attitudes and the estimated duration on a bench's turntable.")
    p.add_argument("files", nargs="*", metavar="FILE", help="procedure files to check instead")
    p.add_argument("--bench", metavar="BENCH.toml",
                   help="estimate with this bench's turntable (default: a 20 deg/s bench)")
    p.add_argument("--sim", action="store_true", help="estimate for the built-in simulated bench")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench procedures`."""
    from procedures.bench import Kinematics, load_bench, sim_bench
    from procedures.estimate import estimate_s
    from procedures.procedure import builtin_names, load_procedure

    if args.bench:
        kin, where = load_bench(args.bench).kinematics, args.bench
    elif args.sim:
        kin, where = sim_bench().kinematics, "the built-in simulated bench"
    else:
        kin, where = Kinematics(), "a 20 deg/s, 40 deg/s^2 turntable"
    names = args.files or builtin_names()
    print(f"estimated on {where} ({kin.speed_deg_s:g} deg/s, {kin.accel_deg_s2:g} deg/s^2)")
    print(f"{'procedure':<16}{'fit':>5}{'held out':>9}{'duration':>10}{'moves':>8}  title")
    for name in names:
        p = load_procedure(name)
        total, moves = estimate_s(p, kin)
        print(f"{p.name:<16}{len(p.fit_attitudes):>5}{len(p.verify_attitudes):>9}"
              f"{_mmss(total):>10}{_mmss(moves):>8}  {p.title}")
    return 0


def _mmss(s: float) -> str:
    s = int(round(s))
    return f"{s // 60}:{s % 60:02d}"
