"""Practice mode with a reference magnetometer, by clicks: on the built-in simulated bench
with the practice option (SimOptions.reference, as `magbench run --sim --reference`) or on
a bench file with [reference], connecting starts the simulated reference beside the
table and probe; during the run its pane draws the field variation it measures and its
light is green with its identity; the session records its frames."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from PySide6.QtCore import Qt

from app.gui.main_window import MainWindow
from app.gui.services import GuiServices
from procedures.bench import SIM_BENCH_TOML
from procedures.simbench import SimOptions

FAST = Path(__file__).with_name("fast-16.toml")
UNIT = "SN-GUI-REF"
RUN_TIMEOUT_MS = 120_000


def _stop_everything(w: MainWindow) -> None:
    w.confirm = lambda *a: True  # type: ignore[method-assign]
    w.shutdown()


def _drawn(w: MainWindow) -> int:
    x = w.plot.ref_curves[0].getData()[0]
    return 0 if x is None else len(x)


@pytest.mark.parametrize("where", ["practice option", "bench file"])
def test_a_practice_run_shows_the_simulated_reference(qtbot: Any, tmp_path: Path,
                                                      where: str) -> None:
    bench = None
    if where == "bench file":
        bench = tmp_path / "bench.toml"
        bench.write_text(SIM_BENCH_TOML + '\n[reference]\nprofile = "refmag"\n')
    services = GuiServices(
        db_path=tmp_path / "sessions.sqlite", bench_path=bench,
        certificate_dir=tmp_path / "certificates",
        sim_options=SimOptions(speed_scale=30.0, reference=bench is None, variation="quiet"),
        open_files=False, procedure_files=(FAST,),
    )
    w = MainWindow(services, sim=True)
    qtbot.addWidget(w, before_close_func=_stop_everything)
    w.show()
    qtbot.keyClicks(w.unit, UNIT)
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert w.devices is not None, w.errors_shown
    assert w.devices.reference is not None  # the simulated reference's line is open
    assert w.plot.ref_plot.isVisible() and w.lights.reference_box.isVisible()

    w.procedure.setCurrentIndex(w.procedure.findData(str(FAST)))
    qtbot.waitUntil(w.start_button.isEnabled, timeout=5000)
    qtbot.mouseClick(w.start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.running() or bool(w.errors_shown), timeout=10_000)
    assert w.running(), w.errors_shown
    # the reference's frames reach the pane while the run goes on, its light green
    qtbot.waitUntil(lambda: _drawn(w) >= 5, timeout=30_000)
    qtbot.waitUntil(lambda: w.lights.reference_link.state == "on", timeout=5000)
    assert "SN " in w.lights.reference_identity.text()
    assert w.running()

    qtbot.waitUntil(lambda: w.last_outcome is not None and not w.running(),
                    timeout=RUN_TIMEOUT_MS)
    assert w.last_outcome is not None
    assert w.last_outcome["status"] == "completed", (w.last_outcome, w.errors_shown)
    assert not w.errors_shown, w.errors_shown
    assert w.lights.reference_link.state == "on"
    sid = w.last_outcome["session_id"]
    assert w.services.store.reference_samples(sid)
    assert w.services.store.session(sid).bench.get("reference") is not None
