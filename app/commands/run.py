"""`magbench run`: calibrate one probe on the bench (or on the built-in simulators)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.commands._store_args import Progress, add_db, print_outcome
from app.errors import UserError
from calibration.thermal_lag import MAX_LAG_S
from drivers.sim.field_variation import VARIATION_PRESETS
from procedures.events import Event
from procedures.simbench import (
    DEFAULT_CHANNEL_LAG_S,
    DEFAULT_SOAK_TIME_SCALE,
    MAX_SOAK_TIME_SCALE,
    channel_lag_problem,
)


def register(subparsers: Any) -> None:
    """Add the `run` subcommand."""
    p = subparsers.add_parser(
        "run", help="run a calibration procedure on a probe, fit, verify and store it",
        description="Move through the procedure's attitudes, record every reading, fit and "
        "verify, store the session. Exit code 0 pass, 1 out of tolerance, 2 error.")
    p.add_argument("--procedure", required=True, metavar="NAME|FILE",
                   help="a built-in procedure (magbench procedures) or a procedure TOML file")
    p.add_argument("--unit", required=True, metavar="SN", help="serial number of the probe")
    p.add_argument("--bench", metavar="BENCH.toml", help="bench file (default with --sim: a "
                   "built-in simulated bench)")
    p.add_argument("--sim", action="store_true",
                   help="start the turntable and probe simulators in this process")
    p.add_argument("--operator", help="who runs it (default: $USER)")
    p.add_argument("--seed", type=int, help="seed of the simulated probe's noise")
    p.add_argument("--soak-time-scale", type=float, default=DEFAULT_SOAK_TIME_SCALE,
                   metavar="X", help="with --sim and a procedure with temperature plateaus: "
                   "the simulated world runs X times faster during soaks (default "
                   f"{DEFAULT_SOAK_TIME_SCALE:g}, at most {MAX_SOAK_TIME_SCALE:g})")
    p.add_argument("--variation", metavar="NAME", default="none",
                   help="with --sim: how the simulated field at the bench varies: "
                   + ", ".join(VARIATION_PRESETS) + " (default none)")
    p.add_argument("--reference", action="store_true",
                   help="with --sim and the built-in bench: a simulated reference "
                   "magnetometer records the field's variation beside the probe (a bench "
                   "file states its own in [reference])")
    p.add_argument("--channel-lag", metavar="S", type=float, default=None,
                   help="with --sim and a procedure with temperatures: the simulated probe's "
                   "temperature channel lags its sensors by S seconds (default "
                   f"{DEFAULT_CHANNEL_LAG_S:g}; 0 to {MAX_LAG_S:g})")
    p.add_argument("--events", metavar="FILE.jsonl",
                   help="append every event (progress, readings, faults) as JSON lines")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_db(p)
    p.set_defaults(func=run)


class JsonlEvents:
    """A listener that appends events to a JSON-lines file (flushed per event)."""

    def __init__(self, path: str) -> None:
        try:
            self.f = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise UserError(f"--events {path}: cannot write there "
                            f"({exc.strerror or type(exc).__name__})") from None

    def __call__(self, e: Event) -> None:
        self.f.write(json.dumps({"t": e.time, "kind": e.kind, **e.to_dict()}) + "\n")
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def listeners_for(args: argparse.Namespace) -> tuple[Progress, list[Any]]:
    """The progress bar and optional event log of a run or resume."""
    progress = Progress(quiet=args.quiet)
    out: list[Any] = [progress]
    if getattr(args, "events", None):
        out.append(JsonlEvents(args.events))
    return progress, out


def run(args: argparse.Namespace) -> int:
    """Handle `magbench run`."""
    from procedures.api import run_calibration
    from procedures.interrupt import sigterm_as_interrupt

    progress, listeners = listeners_for(args)
    try:
        with sigterm_as_interrupt():  # SIGTERM while homing ends as Ctrl-C does
            out = run_calibration(args.procedure, args.unit, bench=args.bench,
                                  sim=_sim(args), db=args.db, operator=args.operator,
                                  listeners=listeners, seed=args.seed)
    finally:
        progress.close()
        for listener in listeners[1:]:
            listener.close()
    print_outcome(out)
    if out.simulated_bench_s is not None:
        print(f"simulated: {out.simulated_bench_s / 3600:.2f} bench hours (soaks at "
              f"{args.soak_time_scale:g}x)")
    return out.exit_code


def _sim(args: argparse.Namespace) -> Any:
    """--sim as run_calibration takes it (with the soak time scale, for thermal runs)."""
    if not args.sim:
        if args.channel_lag is not None:
            raise UserError("--channel-lag: only with --sim (a real probe's channel lag is "
                            "what it is; [model] lag estimates it)")
        for flag, given in (("--reference", args.reference),
                            ("--variation", args.variation != "none")):
            if given:
                raise UserError(f"{flag}: only with --sim (a real bench's field is what it "
                                "is; its reference magnetometer is the bench file's "
                                "[reference])")
        return False
    from procedures.simbench import SimOptions

    if not (args.soak_time_scale > 0 and args.soak_time_scale <= MAX_SOAK_TIME_SCALE):
        raise UserError(f"--soak-time-scale: expected a number above 0 and at most "
                        f"{MAX_SOAK_TIME_SCALE:g}, got {args.soak_time_scale:g}")
    check_sim_field(args)
    if args.channel_lag is not None and (problem := channel_lag_problem(args.channel_lag)):
        raise UserError(f"--channel-lag: {problem}")
    return SimOptions(soak_time_scale=args.soak_time_scale, variation=args.variation,
                      reference=args.reference,
                      **({} if args.channel_lag is None else {"channel_lag_s": args.channel_lag}))


def check_sim_field(args: argparse.Namespace) -> None:
    """--variation and --reference beside --sim (`run` and `gui` take both): a preset
    name, and --reference on the built-in bench only; a mistake is one UserError line."""
    if args.variation not in VARIATION_PRESETS:
        raise UserError(f"--variation: expected one of {', '.join(VARIATION_PRESETS)}, "
                        f"got {args.variation!r}")
    if args.reference and args.bench:
        raise UserError("--reference: the built-in simulated bench's reference; with "
                        "--bench the bench file's [reference] is simulated")

