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

    chamber: dict[str, float] = {}
    if args.bench:
        bench = load_bench(args.bench)
        kin, where, chamber = bench.kinematics, args.bench, bench.chamber
    elif args.sim:
        bench = sim_bench(thermal=True)
        kin, where, chamber = bench.kinematics, "the built-in simulated bench", bench.chamber
    else:
        kin, where = Kinematics(), "a 20 deg/s, 40 deg/s^2 turntable"
    names = args.files or builtin_names()
    procs = [load_procedure(name) for name in names]
    soaks = ("; with plateaus including the soaks (ramp, the probe's lag, the window)"
             if any(p.plateaus for p in procs) else "")
    print(f"estimated on {where} ({kin.speed_deg_s:g} deg/s, {kin.accel_deg_s2:g} deg/s^2)"
          + soaks)
    print(f"{'procedure':<16}{'fit':>5}{'held out':>9}{'duration':>10}{'moves':>8}"
          f"{'plateaus':>9}  title")
    for p in procs:
        total, moves = estimate_s(p, kin, chamber)
        print(f"{p.name:<16}{len(p.fit_attitudes):>5}{len(p.verify_attitudes):>9}"
              f"{_mmss(total):>10}{_mmss(moves):>8}{_plateaus(p):>9}  {p.title}")
    for p in procs:
        if p.ramp is not None:  # its schedule is in the duration: say what it is
            print(f"{p.name}: {p.ramp.describe()}")
    return 0


def _plateaus(p: Any) -> str:
    """The plateaus column: how many, a ramp shown as `ramp+N` (N [[plateau]]s after it)."""
    if p.ramp is not None:
        return f"ramp+{len(p.plateaus) - 1}"
    return str(len(p.plateaus) or "-")


def _mmss(s: float) -> str:
    """m:ss, or h:mm:ss from an hour on (a thermal procedure takes hours)."""
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"
