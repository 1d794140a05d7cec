"""A thermal procedure run from the window against the real simulators (turntable and
chamber over Modbus TCP, the probe on a pty), and a thermal result's parameters against
temperature in the Results tab.

The run uses tests/gui/thermal-2.toml (two plateaus above the simulated room, the fast-16
attitudes at each) with the simulated world 100x faster during soaks (as `magbench run --sim`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PySide6.QtCore import Qt

from app.gui.main_window import MainWindow
from app.gui.results_panel import ResultsPanel, ResultSummary
from app.gui.services import GuiServices
from app.gui.thermal_results import parameter_curves
from calibration.designs import standard_36
from calibration.fit import fit
from calibration.readings import concatenate
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth
from procedures.simbench import SimOptions

THERMAL = Path(__file__).with_name("thermal-2.toml")
UNIT = "SN-GUI-T1"
ROOM_C = 23.0  # the chamber simulator's ambient
RUN_TIMEOUT_MS = 180_000


@pytest.fixture
def window(qtbot: Any, tmp_path: Path) -> Any:
    services = GuiServices(
        db_path=tmp_path / "sessions.sqlite",
        certificate_dir=tmp_path / "certificates",
        sim_options=SimOptions(speed_scale=30.0, soak_time_scale=100.0),
        open_files=False,
        procedure_files=(THERMAL,),
    )
    w = MainWindow(services, sim=True)
    qtbot.addWidget(w, before_close_func=_stop_everything)
    w.show()
    yield w


def _stop_everything(w: MainWindow) -> None:
    w.confirm = lambda *a: True  # type: ignore[method-assign]
    w.shutdown()


def test_a_thermal_run_from_the_window_shows_the_chamber_and_the_temperatures(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    w.procedure.setCurrentIndex(w.procedure.findData(str(THERMAL)))
    connect(qtbot, w)
    # a thermal procedure chosen: practice mode starts the chamber's simulator too
    assert w.devices is not None and w.devices.chamber is not None and w.thermal.isVisible()
    box = w.thermal.box
    qtbot.waitUntil(lambda: box.mode.text() != "—", timeout=30_000)
    assert box.connected.state == "on" and box.mode.text() == "off"
    assert box.alarm.state == box.over_temperature.state == box.sensor_break.state == "off"
    air = float(box.air.text().split()[0])
    assert air == pytest.approx(ROOM_C, abs=2.0)

    start(qtbot, w)
    plot = w.thermal.plot
    # during the first soak: the chamber heats under the engine's polls
    qtbot.waitUntil(lambda: plot.soak_state == "soaking", timeout=60_000)
    assert "T26" in plot.soak_label.text() and plot.setpoint_c == 26.0
    assert plot.band.isVisible() and plot.band.getRegion() == pytest.approx((25.0, 27.0))
    qtbot.waitUntil(lambda: box.mode.text() == "auto", timeout=30_000)
    qtbot.waitUntil(lambda: box.setpoint.text() == "26.0 °C", timeout=30_000)

    qtbot.waitUntil(lambda: w.last_outcome is not None and not w.running(), timeout=RUN_TIMEOUT_MS)
    out = w.last_outcome
    assert out is not None and out["status"] == "completed", (out, w.errors_shown)
    assert w.table_model.count("done") == 28

    # the probe's temperature from room up to the last plateau, sampled all along
    t = np.array(plot.probe_t)
    c = np.array(plot.probe_c)
    assert len(c) > 40 and np.all(np.diff(t) > 0)
    assert c[0] < 25.0  # it started at the room's temperature
    assert c.max() >= 35.0 and c[-1] == pytest.approx(36.0, abs=1.0)
    # rising overall: the last tenth well above the first tenth
    n = len(c) // 10
    assert c[-n:].mean() - c[:n].mean() > 8.0
    # the chamber's air, from the engine's polls, leads the probe to the setpoint
    air_c = np.array(plot.air_c)
    assert len(air_c) > 20 and np.isfinite(air_c).all()
    assert air_c.max() == pytest.approx(36.0, abs=1.5)
    # the curves on screen hold those points (minutes since the first point)
    plot.redraw()
    x, y = plot.probe_curve.getData()
    assert len(x) >= min(len(c), 200) and np.isin(y, c).all() and y[-1] == c[-1]
    assert x[-1] - x[0] == pytest.approx((t[-1] - t[0]) / 60.0)  # minutes
    assert len(plot.air_curve.getData()[0]) >= min(len(air_c), 200)
    assert plot.soak_state == "soaked"
    assert "T36 soaked" in plot.soak_label.text()
    # the run made the heater safe at its end: the poller shows mode off
    qtbot.waitUntil(lambda: box.mode.text() == "off", timeout=30_000)

    # the stored soaks agree with what the window showed
    store = w.services.store
    sid = out["session_id"]
    kinds = [kind for _, kind, _, _ in store.events(sid)]
    assert kinds.count("soaked") == 2 and "soak_timeout" not in kinds
    # recorded as `magbench run --sim` records a thermal run: its chamber and soak scale
    info = store.session(sid)
    assert info.bench["chamber"]["max_c"] == 180.0
    assert info.sim["chamber"] is True and info.sim["soak_time_scale"] == 100.0

    # Results: parameters against temperature for this thermal result
    qtbot.waitUntil(lambda: w.tabs.currentWidget() is w.results, timeout=30_000)
    tp = w.results.temperature_plot
    assert len(tp.curves) == 24 and tp.isVisible()
    curve = tp.select("magnetometer offset_x")
    lo, hi = curve.temps_c[0], curve.temps_c[-1]
    assert 24.0 < lo < 27.0 and 35.0 < hi < 37.0
    assert len(curve.plateau_c) == 2
    assert curve.plateau_c == pytest.approx([26.0, 36.0], abs=1.0)
    mx, my = tp.model_curve.getData()
    assert np.allclose(mx, curve.temps_c) and np.allclose(my, curve.value)
    assert all(u > 0 for u in curve.u_k2)
    px, _ = tp.points.getData()
    assert np.allclose(px, curve.plateau_c)
    # the curve is the stored result's model, evaluated where the plot says
    fits = store.fits(sid)
    result = CalibrationResult.from_json(fits[-1].result_json)
    at_hi = result.triad_at("magnetometer", hi).parameter("offset_x")
    assert curve.value[-1] == pytest.approx(at_hi.value, rel=1e-9, abs=1e-9)
    assert curve.u_k2[-1] == pytest.approx(at_hi.expanded, rel=1e-9)


def connect(qtbot: Any, w: MainWindow) -> None:
    qtbot.keyClicks(w.unit, UNIT)
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=60_000)
    assert w.devices is not None, w.errors_shown


def start(qtbot: Any, w: MainWindow) -> None:
    qtbot.waitUntil(w.start_button.isEnabled, timeout=30_000)
    qtbot.mouseClick(w.start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.running() or bool(w.errors_shown), timeout=60_000)
    assert w.running(), w.errors_shown


def test_practice_mode_starts_the_chamber_for_a_thermal_procedure_then_resumes_it(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    connect(qtbot, w)  # on the default procedure, a room-temperature calibration
    assert w.devices is not None and w.devices.chamber is None and not w.thermal.isVisible()
    w.procedure.setCurrentIndex(w.procedure.findData(str(THERMAL)))
    start(qtbot, w)  # the simulators restart with the chamber's, the unit kept
    assert w.devices.chamber is not None and w.thermal.isVisible()
    assert UNIT in w.lights.identity.text()
    qtbot.waitUntil(lambda: w.thermal.plot.soak_state == "soaking", timeout=60_000)
    qtbot.waitUntil(lambda: w.thermal.box.mode.text() == "auto", timeout=30_000)
    qtbot.mouseClick(w.abort_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.last_outcome is not None and not w.running(), timeout=30_000)
    assert w.last_outcome["status"] == "aborted", w.last_outcome
    # the heater is made safe on the abort
    qtbot.waitUntil(lambda: w.thermal.box.mode.text() == "off", timeout=30_000)
    # resumed from the Sessions tab: the plateau is soaked again, the run completes
    sid = int(w.last_outcome["session_id"])
    w.last_outcome = None
    w.sessions.resume_requested.emit(sid)
    qtbot.waitUntil(lambda: w.last_outcome is not None and not w.running(), timeout=RUN_TIMEOUT_MS)
    assert w.last_outcome["status"] == "completed", (w.last_outcome, w.errors_shown)
    store = w.services.store
    assert len(store.done(sid)) == len(store.plan(sid)) == 28
    kinds = [kind for _, kind, _, _ in store.events(sid)]
    assert kinds.count("soak_start") == 3 and kinds.count("soaked") == 2


def test_a_long_run_is_drawn_decimated_to_the_plot_width_with_its_newest_point(
    qtbot: Any,
) -> None:
    from app.gui.thermal_panel import ThermalPlot

    plot = ThermalPlot()
    qtbot.addWidget(plot)
    plot.resize(600, 300)
    plot.show()
    t = np.arange(57_601) * 0.5  # 8 hours, one probe temperature per half second
    temps = 23.0 + 127.0 * (1 - np.exp(-t / 3600.0))
    plot.add_probe(list(zip(t, temps, strict=True)))
    plot.redraw()
    x, y = plot.probe_curve.getData()
    width = plot.plot.getPlotItem().getViewBox().width()
    assert 100 <= len(x) <= 3 * max(width, 100)  # about two per pixel column
    assert x[0] == 0.0 and x[-1] == pytest.approx(480.0)  # minutes
    assert y[-1] == temps[-1] and np.all(np.diff(y) > 0)
    plot.stop()


def _thermal_result() -> tuple[Any, CalibrationResult]:
    rng = np.random.default_rng(4)
    truth = random_thermal_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002, 0.05), rng=rng,
                           reference=FieldReference(50_000.0, 65.0), alpha0_deg=2.0)
    r = concatenate([probe.readings(standard_36(), 6, temp_c=t) for t in (25.0, 70.0, 150.0)])
    return truth, fit(r, FieldReference(50_000.0, 65.2))


def test_results_plot_parameters_against_temperature_with_band_and_plateaus(qtbot: Any) -> None:
    truth, result = _thermal_result()
    curves = {c.label: c for c in parameter_curves(result)}
    assert len(curves) == 24
    off = curves["magnetometer offset_y"]
    assert off.unit == "nT"
    assert off.temps_c[0] == pytest.approx(25.0, abs=0.5)
    assert off.temps_c[-1] == pytest.approx(150.0, abs=0.5)
    assert off.plateau_c == pytest.approx([25.0, 70.0, 150.0], abs=0.5)
    # the curve follows the true polynomial within its k=2 band at most temperatures
    i = 10  # offset_y in PARAM_NAMES order (3 sensitivities, 6 misalignments, 3 offsets)
    true = np.array([truth.mag.params_at([t])[0][i] for t in off.temps_c])
    inside = np.abs(np.array(off.value) - true) <= np.array(off.u_k2)
    assert inside.mean() >= 0.8
    # the truth moves far more over 125 deg C than the band is wide: a real curve
    assert np.ptp(true) > 5 * max(off.u_k2)
    # misalignments are shown in degrees
    mis = curves["accelerometer misalignment_xy"]
    assert mis.unit == "°"
    est = result.triad_at("accelerometer", 70.0).parameter("misalignment_xy")
    k = int(np.argmin(np.abs(np.array(mis.temps_c) - 70.0)))
    at = result.triad_at("accelerometer", mis.temps_c[k]).parameter("misalignment_xy")
    assert mis.value[k] == pytest.approx(math.degrees(at.value), rel=1e-9)
    assert est.unit == "rad"

    panel = ResultsPanel()
    qtbot.addWidget(panel)
    panel.show()
    panel.show_result(ResultSummary("7", 1, True, "PASS", curves=list(curves.values())))
    tp = panel.temperature_plot
    assert tp.isVisible() and tp.choice.count() == 24
    drawn = tp.select("magnetometer offset_y")
    assert drawn is off
    px, py = tp.points.getData()
    assert np.allclose(px, off.plateau_c) and np.allclose(py, off.plateau_value)
    up = tp.band.curves[0].getData()[1]  # FillBetweenItem's two bounding curves
    lo = tp.band.curves[1].getData()[1]
    assert np.allclose(np.asarray(up) - np.asarray(lo), 2 * np.array(off.u_k2))
    # a room-temperature result: no curves, the plot hidden
    panel.show_result(ResultSummary("8", 1, True, "PASS"))
    assert not tp.isVisible()


def test_a_result_at_one_temperature_has_no_curves() -> None:
    rng = np.random.default_rng(5)
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002, 0.05), rng=rng,
                           reference=FieldReference(50_000.0, 65.0))
    result = fit(probe.readings(standard_36(), 5, temp_c=25.0), FieldReference(50_000.0, 65.0))
    assert result.temperature is not None  # the degree-0 case of the same model
    assert parameter_curves(result) == []


def test_a_bench_file_with_a_chamber_connects_it_where_its_overrides_say(
    tmp_path: Path,
) -> None:
    """Hardware mode: [chamber] host/port override the chamber profile's address; the GUI
    connects the chamber for any procedure (its status is shown between runs too)."""
    from drivers.sim import start_simulated_bench
    from tests.test_cli_store import bench_on

    with start_simulated_bench(chamber=True) as sim:
        assert sim.chamber_profile is not None
        chamber = (f'[chamber]\nprofile = "chamber-tcp"\nhost = "127.0.0.1"\n'
                   f"port = {sim.chamber_profile.port}\nmin_c = -40\nmax_c = 180\n")
        bench_file = tmp_path / "bench.toml"
        bench_file.write_text(bench_on(sim, "B-CHAMBER", tail=chamber))
        services = GuiServices(db_path=tmp_path / "gui.sqlite", bench_path=bench_file,
                               open_files=False)
        try:
            devices = services.connect(sim=False)  # not a thermal procedure: still connected
            try:
                assert devices.chamber is not None
                assert devices.chamber.profile.port == sim.chamber_profile.port
                assert devices.run_listeners == []  # real hardware: no simulated clock
                st = devices.chamber.status()
                assert st.air_c == pytest.approx(ROOM_C, abs=2.0)
                view = devices.chamber_view()
                # heard through on_status (this read or the poller's since)
                assert view is not None and view.status is not None
                assert view.status.air_c == pytest.approx(st.air_c, abs=0.5)
            finally:
                devices.close()
        finally:
            services.close()
