"""`magbench check`: a technician's pre-flight of a bench, nothing moved.

One line per check (ok or FAIL, with what to do); exit 0 when every check passed, 2 when
one failed. `run` and `resume` make the same file checks before the first move.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from typing import Any

from app.commands._store_args import add_db


def register(subparsers: Any) -> None:
    """Add the `check` subcommand."""
    p = subparsers.add_parser(
        "check", help="pre-flight: check a bench (and a procedure) without moving anything",
        description="Check the bench file, the reference field, the procedure's plan "
        "against the turntable's limits, the session store, and talk to the turntable "
        "(answers, homed, heartbeat), the probe (identity, rate) and a [reference] "
        "magnetometer (answers, identity, its field agrees with the bench's) without moving "
        "anything. One line per check; exit code 0 all ok, 2 otherwise.")
    p.add_argument("--bench", required=True, metavar="BENCH.toml", help="bench file")
    p.add_argument("--procedure", metavar="NAME|FILE",
                   help="also check this procedure (built-in name or TOML file)")
    p.add_argument("--unit", metavar="SN", help="the probe on the bench must report this "
                   "serial number")
    add_db(p)
    p.set_defaults(func=run)


def checks(args: argparse.Namespace) -> Iterator[Any]:
    """Every check, in order, as it is made (devices last: they take a second or two)."""
    from drivers.errors import DriverError
    from procedures import preflight as pf
    from procedures.api import device_profiles, reference_profile
    from procedures.bench import load_bench
    from procedures.errors import ProceduresError
    from procedures.procedure import load_procedure
    from procedures.store.select import resolve_db

    Check = pf.Check
    try:
        bench = load_bench(args.bench)
    except (ProceduresError, DriverError) as exc:
        yield Check("bench file", False, str(exc))
        return
    yield Check("bench file", True, f"{args.bench} (bench {bench.id})")
    yield pf.field_check(bench)
    try:
        tprof, pprof, port = device_profiles(bench)
    except (ProceduresError, DriverError) as exc:
        yield Check("device profiles", False, str(exc))
        return
    yield Check("device profiles", True, f"{tprof.path}, {pprof.path}")
    rate = None
    if args.procedure:
        try:
            proc = load_procedure(args.procedure)
        except (ProceduresError, DriverError) as exc:
            yield Check("procedure", False, str(exc))
        else:
            yield Check("procedure", True, f"{proc.name} ({len(proc.attitudes)} attitudes)")
            yield from pf.plan_checks(pf.plan_of(proc), tprof)
            if proc.plateaus:
                yield pf.plateau_check(bench, proc.plateaus)
            rate = proc.acquisition.rate_hz
    yield pf.store_check(resolve_db(args.db))
    yield from pf.turntable_checks(tprof)
    yield from pf.probe_checks(pprof, port, rate, args.unit)
    if bench.reference is not None:
        try:
            rprof = reference_profile(bench)
        except (ProceduresError, DriverError) as exc:
            yield Check("reference magnetometer profile", False, str(exc))
            return
        yield from pf.reference_device_checks(rprof, bench.reference, bench)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench check`."""
    all_ok = True
    for c in checks(args):
        print(c.line(), flush=True)
        all_ok = all_ok and c.ok
    if not all_ok:
        print("magbench: check: at least one check failed; fix it before a run",
              file=sys.stderr)
    return 0 if all_ok else 2
