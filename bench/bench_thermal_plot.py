"""Redraw time of the run tab's temperature plot with an 8-hour thermal run behind it.

Offscreen Qt. 57,600 probe and 57,600 chamber-air points (one per half second for eight
hours, what the plot keeps of a real thermal-4 run); each frame hands the decimated
curves to pyqtgraph and repaints the widget synchronously. The plot redraws twice a
second on the GUI thread: a frame must stay well under the 50 ms event-loop budget.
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

from app.gui.thermal_panel import ThermalPlot  # noqa: E402

POINTS = 57_600  # 8 h at one point per 0.5 s
FRAMES = 20


def main() -> None:
    app = QApplication.instance() or QApplication(["bench"])
    plot = ThermalPlot()
    plot.resize(800, 300)
    plot.show()
    t = np.arange(POINTS) * 0.5
    probe = 23.0 + 127.0 * (1.0 - np.exp(-t / 3600.0))
    plot.add_probe(list(zip(t.tolist(), probe.tolist(), strict=True)))
    for ti, ci in zip(t.tolist(), (probe + 2.0).tolist(), strict=True):
        plot.add_air(ti, ci)
    app.processEvents()
    times = []
    for _ in range(FRAMES):
        t0 = time.perf_counter()
        plot.redraw()
        plot.repaint()
        plot.grab()
        times.append(time.perf_counter() - t0)
    print(f"temperature plot, {POINTS} probe + {POINTS} air points, {FRAMES} frames: "
          f"median {1000 * statistics.median(times):.1f} ms, worst {1000 * max(times):.1f} ms")
    plot.stop()


if __name__ == "__main__":
    main()
