"""Lateness of a 10 ms QTimer in the GUI thread during a simulated calibration run.

Offscreen Qt, the real main window, simulators, engine, store and fit. A PreciseTimer
asks for a tick every 10 ms; each tick's lateness is (time since the previous tick) -
10 ms. The longest gap is the event loop's longest stall: the window did not react for
that long. Printed side by side in one run:

  idle       the window connected, no run (the floor of this machine)
  run        the built-in quick-12 procedure (moves, settling, 50 readings/s, fit, results)
  run+1000/s the same run while a thread also feeds 1000 readings/s into the bridge by the
             engine's own listener call (what a 1000 Hz probe would add; the reference
             probe profile's 115200 baud cannot carry 1000 frames/s itself)

Target: the longest stall under 50 ms.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from PySide6.QtCore import QEventLoop, Qt, QTimer  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from app.gui.main_window import MainWindow, tune_process  # noqa: E402
from app.gui.services import GuiServices  # noqa: E402
from procedures.events import Reading  # noqa: E402

PERIOD_MS = 10
UNIT = "SN-BENCH-1"
IDLE_S = 5.0


class Ticker:
    """Records the gaps between the ticks of a 10 ms timer."""

    def __init__(self) -> None:
        self.timer = QTimer()
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(PERIOD_MS)
        self.timer.timeout.connect(self._tick)
        self.gaps: list[float] = []
        self._last: float | None = None

    def start(self) -> None:
        self.gaps.clear()
        self._last = None
        self.timer.start()

    def stop(self) -> None:
        self.timer.stop()

    def _tick(self) -> None:
        now = time.perf_counter()
        if self._last is not None:
            self.gaps.append(now - self._last)
        self._last = now


def spin(app: QApplication, pred: object, timeout: float) -> bool:
    """Run the real Qt event loop until pred() or the timeout."""
    loop = QEventLoop()
    check = QTimer()
    check.setInterval(20)
    end = time.monotonic() + timeout
    check.timeout.connect(lambda: (pred() or time.monotonic() > end) and loop.quit())  # type: ignore[operator]
    check.start()
    loop.exec()
    check.stop()
    return bool(pred())  # type: ignore[operator]


def feeder(window: MainWindow, stop: threading.Event, counter: list[int]) -> None:
    """1000 readings/s through the bridge's engine listener, in 10 ms batches."""
    t0 = time.perf_counter()
    n = 0
    while not stop.is_set():
        due = int((time.perf_counter() - t0) * 1000)
        while n < due:
            window.bridge.listener(
                Reading(
                    id=n,
                    attempt=1,
                    phase="acquire",
                    seq=n,
                    t_ms=n,
                    host_time=time.time(),
                    mag=[20000.0 + n % 7, 0.0, 45000.0],
                    acc=[0.0, 0.0, 9.81],
                    temp_c=20.0,
                )
            )
            n += 1
        time.sleep(0.01)
    counter.append(n)


def run_case(app: QApplication, w: MainWindow, ticker: Ticker, extra: bool) -> dict:
    w.last_outcome = None
    stop = threading.Event()
    counter: list[int] = []
    th = threading.Thread(target=feeder, args=(w, stop, counter), daemon=True)
    ticker.start()
    t0 = time.perf_counter()
    if extra:
        th.start()
    w.start_button.click()
    ok = spin(app, lambda: w.last_outcome is not None and not w.running(), 600)
    elapsed = time.perf_counter() - t0
    stop.set()
    if extra:
        th.join()
    ticker.stop()
    assert ok and w.last_outcome is not None and w.last_outcome["status"] == "completed", (
        w.last_outcome,
        w.errors_shown,
    )
    return {
        "gaps": list(ticker.gaps),
        "elapsed": elapsed,
        "fed": counter[0] if counter else 0,
        "verdict": w.results.verdict.text(),
    }


def row(label: str, gaps: list[float], extra: str = "") -> float:
    late = sorted((g * 1e3 - PERIOD_MS) for g in gaps)
    worst = late[-1]
    p99 = late[int(0.99 * (len(late) - 1))]
    over = sum(1 for x in late if x > 50.0)
    print(
        f"{label:<12} {len(gaps):>7} {statistics.median(late):>9.2f} {p99:>8.2f} "
        f"{worst:>8.2f} {over:>7}  {extra}"
    )
    return worst


def main() -> int:
    app = QApplication.instance() or QApplication([])
    tmp = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
    services = GuiServices(db_path=tmp / "sessions.sqlite", open_files=False)
    w = MainWindow(services, sim=True)
    w.resize(1400, 900)
    w.show()
    tune_process()  # as `magbench gui` does
    w.unit.setText(UNIT)
    w.operator.setText("bench")
    w.connect_devices()
    assert spin(app, lambda: w.devices is not None, 30), w.errors_shown
    w.procedure.setCurrentIndex(w.procedure.findData("quick-12"))
    ticker = Ticker()
    print(f"10 ms PreciseTimer in the GUI thread, offscreen, {os.cpu_count()} CPUs")
    print(
        f"{'case':<12} {'ticks':>7} {'median':>9} {'p99':>8} {'max':>8} {'>50ms':>7}"
        "  (lateness, ms)"
    )
    ticker.start()
    spin(app, lambda: False, IDLE_S)
    ticker.stop()
    worst = [row("idle", ticker.gaps)]
    a = run_case(app, w, ticker, extra=False)
    worst.append(row("run", a["gaps"], f"{a['elapsed']:.1f} s, {a['verdict']}"))
    b = run_case(app, w, ticker, extra=True)
    worst.append(
        row(
            "run+1000/s",
            b["gaps"],
            f"{b['elapsed']:.1f} s, {b['verdict']}, {b['fed']} extra readings "
            f"({b['fed'] / b['elapsed']:.0f}/s)",
        )
    )
    ok = max(worst[1:]) < 50.0
    print(
        f"longest stall during a run: {max(worst[1:]):.1f} ms "
        f"(target < 50 ms: {'met' if ok else 'MISSED'})"
    )
    w.confirm = lambda *args: True  # type: ignore[method-assign]
    w.shutdown()
    w.close()
    app.processEvents()
    return 0


if __name__ == "__main__":
    sys.exit(main())
