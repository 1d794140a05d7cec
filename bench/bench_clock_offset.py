"""The clock-offset estimate's cost at 1e5 and 1.8e6 frames: the old pure-Python sort
(kept here for the comparison only), `estimate_clock_offset` in numpy, and the recorder's
status under `ClockOffsetTracker` (running minimum, median by a partition). Prints the
seconds of each side by side, and that all three agree.

    python bench/bench_clock_offset.py [--frames 100000 1800000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.clock_offset import ClockOffsetTracker, estimate_clock_offset  # noqa: E402


def old_estimate(stamps_s: Sequence[float], arrivals_s: Sequence[float]
                 ) -> tuple[float, float]:
    """The implementation before numpy: (offset, median latency) by a sort of lists."""
    d = sorted(a - s for s, a in zip(stamps_s, arrivals_s, strict=True))
    if not all(math.isfinite(x) for x in d):
        raise ValueError("not finite")
    mid = len(d) // 2
    median = d[mid] if len(d) % 2 else 0.5 * (d[mid - 1] + d[mid])
    return d[0], median - d[0]


def best_of(repeat: int, f: Callable[[], object]) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100_000, 1_800_000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    print(f"{'frames':>10} {'old sort s':>11} {'numpy s':>9} {'recorder status s':>18}  agree")
    for n in args.frames:
        # 50 Hz frames, 3.2 s offset, 1-20 ms of latency
        stamps = 1.76e9 + 0.02 * np.arange(n)
        arrivals = stamps + 3.2 + rng.uniform(0.001, 0.020, n)
        ls, la = stamps.tolist(), arrivals.tolist()   # the recorder's lists, as before
        t_old, old = best_of(args.repeat, lambda ls=ls, la=la: old_estimate(ls, la))
        t_new, new = best_of(args.repeat,
                             lambda ls=ls, la=la: estimate_clock_offset(ls, la))
        tracker = ClockOffsetTracker()
        for i in range(0, n, 10):   # the recorder's batches: 0.2 s of frames at 50 Hz
            tracker.add(ls[i:i + 10], la[i:i + 10])
        t_rec, rec = best_of(args.repeat, tracker.estimate)
        assert isinstance(old, tuple)
        agree = all(abs(c.offset_s - old[0]) < 1e-9          # type: ignore[union-attr]
                    and abs(c.median_latency_s - old[1]) < 1e-9  # type: ignore[union-attr]
                    for c in (new, rec))
        print(f"{n:>10} {t_old:>11.3f} {t_new:>9.3f} {t_rec:>18.4f}  {agree}")


if __name__ == "__main__":
    main()
