"""`magbench design`: write a procedure whose attitudes reach a target U in the least time."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    """Add the `design` subcommand."""
    p = subparsers.add_parser(
        "design", help="design a procedure: the attitudes that reach a target uncertainty "
        "in the least bench time",
        description="Choose reversal sets of attitudes from candidates so that the predicted "
        "U (k=2) of azimuth (and zenith, toolface) over held-out attitudes meets the targets "
        "in the least bench time on the bench's turntable; write an ordinary procedure file "
        "with the predicted U and the estimated duration in its header.")
    p.add_argument("--model", required=True, choices=("room", "thermal"),
                   help="room temperature, or the thermal model over the thermal-4 plateaus")
    p.add_argument("--target-u-az", type=float, required=True, metavar="DEG",
                   help="target U(azimuth), k=2, deg")
    p.add_argument("--target-u-zen", type=float, metavar="DEG", help="target U(zenith), deg")
    p.add_argument("--target-u-tf", type=float, metavar="DEG", help="target U(toolface), deg")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--bench", metavar="BENCH.toml", help="the bench file (its turntable "
                       "kinematics, field and chamber)")
    where.add_argument("--sim", action="store_true", help="the built-in simulated bench")
    p.add_argument("--out", required=True, metavar="P.toml", help="procedure file to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--stop", action="store_true", help="room: write a [stop] section with "
                   "the targets, so the run stops acquiring once they are met; the design is "
                   "then predicted at the file's held-out attitudes, where the stop rule "
                   "predicts U")
    p.add_argument("--readings", type=int, metavar="N", help="readings per attitude (default: "
                   "the fastest of 20, 50, 100, 200)")
    p.add_argument("--candidates", metavar="SPEC", help="base attitudes of the candidate "
                   "reversal sets, e.g. 'alpha=0:180:45 theta=15:91:15 phi=0:360:30' "
                   "(start:stop:step, stop excluded, or comma lists; deg)")
    p.add_argument("--statistic", choices=("max", "rms"), default="max",
                   help="U over the envelope: the worst held-out attitude (default) or RMS")
    p.add_argument("--noise-nt", type=float, default=10.0, metavar="NT",
                   help="magnetometer noise per reading, 1 sigma (default 10 nT)")
    p.add_argument("--acc-noise", type=float, default=0.002, metavar="MS2",
                   help="accelerometer noise per reading, 1 sigma (default 0.002 m/s^2)")
    p.add_argument("--degrees", default="2,1,1", metavar="O,S,M",
                   help="thermal model: polynomial degrees of offset, sensitivity, "
                   "misalignment (default 2,1,1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle `magbench design`."""
    from procedures.bench import load_bench, sim_bench
    from procedures.design import (
        DEFAULT_CANDIDATES,
        TEMPLATES,
        design_procedure,
        mmss,
        write_designed,
    )
    from procedures.procedure import BUILTIN_DIR

    bench = load_bench(args.bench) if args.bench else sim_bench(thermal=args.model == "thermal")
    targets = {"azimuth": args.target_u_az}
    if args.target_u_zen is not None:
        targets["zenith"] = args.target_u_zen
    if args.target_u_tf is not None:
        targets["toolface"] = args.target_u_tf
    inputs: list[tuple[str, Any]] = [
        ("the procedure template", BUILTIN_DIR / f"{TEMPLATES[args.model]}.toml")]
    if args.bench:
        inputs.append(("the bench file (an input)", args.bench))
    # Refuse a bad --out before minutes of choosing, not after.
    from procedures.outputs import check_output

    check_output(args.out, inputs, exclusive=not args.force)
    if args.stop:  # before minutes of choosing, as --out
        from procedures.design import check_stop

        check_stop(args.model, targets, args.statistic)
    d = design_procedure(
        args.model, targets, bench, readings=args.readings,
        candidates=args.candidates or DEFAULT_CANDIDATES, statistic=args.statistic,
        mag_noise_nt=args.noise_nt, acc_noise_ms2=args.acc_noise, degrees=args.degrees,
        stop=args.stop)
    written = write_designed(args.out, d.text, inputs, args.force)
    des = d.design
    print(f"designed {len(des.attitudes_deg)} attitudes ({len(des.bases_deg)} reversal sets) "
          f"x {des.readings} readings, {len(d.procedure.verify_attitudes)} held out")
    print(f"predicted U (k=2, {args.statistic} over {d.envelope}):")
    for q in ("azimuth", "zenith", "toolface"):
        target = f"  (target {targets[q]:g})" if q in targets else ""
        print(f"  {q:<9}{des.u.of(q, args.statistic):>9.4f} deg{target}")
    print(f"estimated duration on bench {bench.id}: {mmss(d.duration_s)} "
          f"(moves {mmss(d.moves_s)})")
    if args.stop:
        print("stop rule: the run stops acquiring once these targets are met (fitted "
              "covariance, worst held-out attitude) and the held-out attitudes pass")
    print(f"wrote {written}")
    return 0

