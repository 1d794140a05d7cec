"""Redraw time of the live plot per frame with 10 minutes of 1000 readings/s history.

Offscreen Qt. Each frame: 50 ms worth of new readings (50) arrive, are drained into the
ring buffer, the visible window is decimated and the widget is repainted synchronously.
Printed side by side in one run: the full 10-minute window, the default 60 s window, and
the same 10-minute window handed to pyqtgraph undecimated (what the decimation saves),
and the 10-minute window with the reference magnetometer's pane on (10 minutes of its
variation at 5 readings/s, 40 disturbed spells shaded on the three panes, one new
reference reading a frame, and a spell growing live). Target: under 30 ms a frame.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from app.gui.live_plot import LivePlot  # noqa: E402
from procedures.events import FieldDisturbed, ReferenceReading  # noqa: E402

RATE = 1000
HISTORY_S = 600
FRAMES = 60
BATCH = 50  # readings per frame at 20 frames/s
REF_HZ = 5  # reference readings per second in the history
SPANS = 40  # disturbed spells in the history
REPEATS = 3


def synthetic(n: int, t0: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Readings that look like a tumble: slowly turning field plus noise."""
    t = t0 + np.arange(n) / RATE
    a = 0.01 * t
    mag = np.c_[30000 * np.cos(a), 30000 * np.sin(a), 40000 + 0 * t] + rng.normal(0, 5, (n, 3))
    acc = np.c_[9.8 * np.sin(a), 0 * t, 9.8 * np.cos(a)] + rng.normal(0, 0.002, (n, 3))
    return t, mag, acc


def reference(t: float, disturbed: bool) -> ReferenceReading:
    """A quiet-day drift with a wobble, as the reference's variation in NED."""
    v = [20 * np.sin(t / 3000), 5 * np.cos(t / 700), 10 * np.sin(t / 1500)]
    return ReferenceReading(host_time=t, variation_nt=[float(x) for x in v],
                            rate_nt_per_s=3.0 if disturbed else 0.1, disturbed=disturbed)


def run(window_s: float, decimate: bool, app: QApplication, with_ref: bool = False) -> list[float]:
    rng = np.random.default_rng(1)
    plot = LivePlot(window_s=window_s)
    plot.show_reference(with_ref)
    plot.stop()  # frames are driven here, not by the widget's timer
    plot.resize(1280, 720)
    plot.show()
    app.processEvents()
    n = RATE * HISTORY_S
    t, mag, acc = synthetic(n, 0.0, rng)
    plot.push(t, mag, acc)
    if with_ref:
        plot.push_reference([reference(x, False) for x in np.arange(0, HISTORY_S, 1 / REF_HZ)])
        for start in np.linspace(5, HISTORY_S - 20, SPANS):
            plot.add_disturbed(FieldDisturbed(start_host_time=float(start),
                                              end_host_time=float(start + 4),
                                              max_rate_nt_per_s=3.0, limit_nt_per_s=2.0))
    plot.drain()
    assert len(plot.ring) == n
    plot.decimate = decimate
    times = []
    t_next = t[-1] + 1 / RATE
    for _ in range(FRAMES):
        tb, mb, ab = synthetic(BATCH, t_next, rng)
        t_next = tb[-1] + 1 / RATE
        start = time.perf_counter()
        plot.push(tb, mb, ab)
        if with_ref:  # the field is disturbed now: the newest spell grows each frame
            plot.push_reference([reference(float(tb[-1]), True)])
        plot.drain()
        plot.redraw()
        plot.repaint()
        times.append(time.perf_counter() - start)
    plot.close()
    plot.deleteLater()
    app.processEvents()
    return times


def main() -> int:
    app = QApplication.instance() or QApplication([])
    print(f"live plot, {HISTORY_S} s of history at {RATE} readings/s, 1280x720, {FRAMES} frames,"
          f" best of {REPEATS} passes; load average {os.getloadavg()[0]:.1f}")
    print(f"{'case':<34} {'median ms':>10} {'p95 ms':>8} {'max ms':>8}")
    cases = (
        ("10 min window, min/max decimation", 600.0, True, False),
        ("60 s window, min/max decimation", 60.0, True, False),
        ("10 min window, no decimation", 600.0, False, False),
        ("10 min window + reference pane", 600.0, True, True),
    )
    # the cases in turn, REPEATS times; each case's least disturbed pass (lowest median)
    # is printed, so a busy machine's load does not fall on one case only
    best: dict[str, tuple[float, float, float]] = {}
    for _ in range(REPEATS):
        for label, window, dec, ref in cases:
            ts = sorted(x * 1e3 for x in run(window, dec, app, ref))
            got = (statistics.median(ts), ts[int(0.95 * (len(ts) - 1))], ts[-1])
            if label not in best or got[0] < best[label][0]:
                best[label] = got
    rows = []
    for label, *_ in cases:
        med, p95, worst = best[label]
        rows.append((label, med, worst))
        print(f"{label:<34} {med:>10.2f} {p95:>8.2f} {worst:>8.2f}")
    ratio = rows[2][1] / rows[0][1]
    print(f"decimation speed-up (median, 10 min window): {ratio:.1f}x")
    print(f"reference pane's cost (median, 10 min window): {rows[3][1] - rows[0][1]:+.2f} ms")
    ok = rows[0][2] < 30.0 and rows[1][2] < 30.0 and rows[3][2] < 30.0
    print(f"target < 30 ms per frame (worst frame, decimated): {'met' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
