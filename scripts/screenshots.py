"""Render the GUI's screenshots into docs/screenshots/*.png (offscreen, simulated bench).

    python scripts/screenshots.py [--out docs/screenshots]

Runs the real window against the in-process simulators: a quick-12 run (screenshot
mid-run and of its results), a reanalysis compared with the first fit, a second run
stopped by an emergency stop, and a two-plateau thermal run (tests/gui/thermal-2.toml:
mid-soak with the chamber and temperatures, then parameters against temperature). Takes
about two minutes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from PySide6.QtCore import QEventLoop, QTimer  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from app.gui.main_window import MainWindow  # noqa: E402
from app.gui.services import GuiServices  # noqa: E402

UNIT = "SN-20431"
THERMAL = ROOT / "tests" / "gui" / "thermal-2.toml"


def wait(pred: Callable[[], bool], timeout: float) -> None:
    """Run the event loop until pred() (or fail after timeout)."""
    loop = QEventLoop()
    end = time.monotonic() + timeout
    timer = QTimer()
    timer.setInterval(20)
    timer.timeout.connect(lambda: (pred() or time.monotonic() > end) and loop.quit())
    timer.start()
    loop.exec()
    timer.stop()
    if not pred():
        raise SystemExit(f"screenshots: timed out waiting ({timeout:g} s)")


def shoot(w: MainWindow, path: Path) -> None:
    QApplication.processEvents()
    w.repaint()
    if not w.grab().save(str(path)):
        raise SystemExit(f"screenshots: could not write {path}")
    print(f"wrote {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    _app = QApplication.instance() or QApplication(["magbench"])  # kept alive until exit
    tmp = Path(tempfile.mkdtemp(prefix="magbench-shots-"))
    services = GuiServices(
        db_path=tmp / "sessions.sqlite", open_files=False, procedure_files=(THERMAL,)
    )
    w = MainWindow(services, sim=True)
    w.resize(1480, 920)
    w.show()
    w.unit.setText(UNIT)
    w.operator.setText("M. Petrova")
    w.connect_devices()
    wait(lambda: w.devices is not None, 30)
    w.procedure.setCurrentIndex(w.procedure.findData("quick-12"))

    # 1. mid-run: live plots, attitude, table filling
    wait(w.start_button.isEnabled, 30)  # enabled once the last background call ended
    w.start_button.click()
    wait(lambda: w.table_model.count("done") >= 7, 120)
    shoot(w, args.out / "run.png")
    wait(lambda: w.last_outcome is not None and not w.running(), 180)
    sid = int(w.last_outcome["session_id"])  # type: ignore[index]

    # 2. results of the run
    wait(lambda: w.tabs.currentWidget() is w.results, 10)
    shoot(w, args.out / "results.png")

    # 3. sessions: a robust reanalysis compared with the first fit
    w.reanalyse(sid, ("dip", "alpha0"), True)
    wait(lambda: len(services.store.fits(sid)) == 2 and not w.background.busy(), 60)
    w.tabs.setCurrentWidget(w.sessions)
    w.sessions.refresh()
    w.sessions.select_session(sid)
    w.sessions.compare()
    shoot(w, args.out / "sessions.png")

    # 4. a fault: the emergency stop pressed during a second run
    w.last_outcome = None
    wait(w.start_button.isEnabled, 30)  # enabled once the last background call ended
    w.start_button.click()
    wait(lambda: w.table_model.count("done") >= 3, 120)
    assert w.devices is not None and w.devices.sim is not None
    w.devices.sim.turntable.inject("estop")
    wait(lambda: w.last_outcome is not None and not w.running(), 60)
    w.tabs.setCurrentIndex(0)
    wait(lambda: w.lights.estop.state == "bad", 10)
    shoot(w, args.out / "fault.png")

    # 5. a thermal run: the chamber, the probe and air temperatures while soaking ...
    w.reset_fault()
    wait(lambda: w.lights.estop.state != "bad" and not w.background.busy(), 30)
    w.last_outcome = None
    w.procedure.setCurrentIndex(w.procedure.findData(str(THERMAL)))
    wait(w.start_button.isEnabled, 30)  # enabled once the last background call ended
    w.start_button.click()
    wait(lambda: w.thermal.plot.soak_state == "soaking" and w.thermal.plot.plateau_key == "T36",
         180)
    wait(lambda: len(w.thermal.plot.probe_c) > 0 and w.thermal.plot.probe_c[-1] > 30.0, 120)
    shoot(w, args.out / "thermal.png")
    # ... and its result: a parameter against temperature
    wait(lambda: w.last_outcome is not None and not w.running(), 240)
    wait(lambda: w.tabs.currentWidget() is w.results, 10)
    w.results.temperature_plot.select("magnetometer offset_x")
    shoot(w, args.out / "thermal-results.png")

    w.confirm = lambda *a: True  # type: ignore[method-assign]
    w.shutdown()
    w.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
