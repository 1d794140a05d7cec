"""Total move time of each built-in procedure: optimised order, written order, lower bound.

Uses the turntable kinematics of a typical bench (20 deg/s, 40 deg/s^2 per axis, axes
moving together) and of the built-in simulated bench.
"""

from __future__ import annotations

import time

from procedures.bench import Kinematics, sim_bench
from procedures.ordering import lower_bound, optimise, tour_time
from procedures.procedure import builtin_names, load_procedure

START = (0.0, 0.0, 0.0)


def main() -> None:
    for label, kin in (
        ("typical bench 20 deg/s, 40 deg/s^2", Kinematics(20.0, 40.0, 0.0)),
        ("built-in simulated bench", sim_bench().kinematics),
    ):
        print(f"== {label} (overhead {kin.overhead_s:g} s per move)")
        print(
            f"{'procedure':<14}{'n':>4}{'written s':>12}{'optimised s':>13}{'lower bound s':>15}"
            f"{'opt/written':>13}{'opt/bound':>11}{'solve ms':>10}"
        )
        for name in builtin_names():
            pts = [a.angles for a in load_procedure(name).attitudes]
            t0 = time.perf_counter()
            order = optimise(START, pts, kin)
            solve = (time.perf_counter() - t0) * 1000
            opt = tour_time(START, [pts[i] for i in order], kin)
            written = tour_time(START, pts, kin)
            lb = lower_bound(START, pts, kin)
            print(
                f"{name:<14}{len(pts):>4}{written:>12.1f}{opt:>13.1f}{lb:>15.1f}"
                f"{opt / written:>13.3f}{opt / lb:>11.3f}{solve:>10.0f}"
            )


if __name__ == "__main__":
    main()
