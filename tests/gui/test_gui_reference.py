"""The reference magnetometer in the GUI: its field variation on the live plot, the disturbed
spells shaded over every pane, and its status light.

Events go in through `RunBridge.listener` called from a worker thread, as the engine calls
it; what is checked is what the technician sees: the points of the trace, where the
shading lies on the time axis, the light's colour and text.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PySide6.QtCore import QPointF, Qt

from app.gui.live_plot import LivePlot
from app.gui.main_window import MainWindow
from app.gui.reference_trace import DisturbedSpans, VariationRing
from app.gui.run_bridge import RunBridge
from app.gui.services import GuiServices
from procedures.events import (
    Event,
    Fault,
    FieldDisturbed,
    Reading,
    ReferenceConnected,
    ReferenceLost,
    ReferenceReading,
)
from procedures.simbench import SimOptions

T0 = 1.7e9  # host times as time.time() gives them
REF_HZ = 5.0


def publish(bridge: RunBridge, events: list[Event]) -> None:
    """Hand `events` to the bridge from a worker thread, as the engine does."""
    worker = threading.Thread(target=lambda: [bridge.listener(e) for e in events])
    worker.start()
    worker.join()


def probe_readings(seconds: float, rate: float = 100.0) -> list[Event]:
    n = int(seconds * rate)
    return [
        Reading(id=i, attempt=0, phase="acquire", seq=i, t_ms=i * 10, host_time=T0 + i / rate,
                mag=[20000.0, 1000.0, 45000.0], acc=[0.0, 0.0, 9.80665], temp_c=25.0)
        for i in range(n)
    ]


def variation(t: float) -> list[float]:
    """North drifts 1 nT/s, east steps 30 nT from 8 s to 12 s, down sits at -2 nT."""
    return [t, 30.0 if 8.0 <= t < 12.0 else 0.0, -2.0]


def reference_readings(seconds: float, disturbed: Callable[[float], bool]) -> list[Event]:
    out: list[Event] = []
    for k in range(int(seconds * REF_HZ)):
        t = k / REF_HZ
        out.append(ReferenceReading(host_time=T0 + t, variation_nt=variation(t),
                                    rate_nt_per_s=10.0 if disturbed(t) else 1.0,
                                    disturbed=disturbed(t)))
    return out


@pytest.fixture
def plot(qtbot: Any) -> tuple[LivePlot, RunBridge]:
    bridge = RunBridge()
    p = LivePlot(window_s=60.0)
    p.feed = bridge.take_readings
    p.reference_feed = bridge.take_reference_readings
    bridge.disturbed.connect(p.add_disturbed)
    qtbot.addWidget(p)
    p.resize(900, 700)
    p.show()
    p.show_reference(True)
    return p, bridge


def _wait_drawn(qtbot: Any, p: LivePlot, n_ref: int) -> None:
    """The widget's own timer has drained and drawn `n_ref` reference readings."""
    def drawn() -> int:
        x = p.ref_curves[0].getData()[0]
        return 0 if x is None else len(x)

    qtbot.waitUntil(lambda: drawn() == n_ref, timeout=5000)


def _close(spans: list[tuple[float, float]], expect: list[tuple[float, float]]) -> bool:
    return len(spans) == len(expect) and all(
        abs(a - c) < 1e-6 and abs(b - d) < 1e-6
        for (a, b), (c, d) in zip(sorted(spans), expect, strict=True)
    )


def _blue_at(plot: Any, x: float, y: float) -> int:
    """The blue of the pixel the plot paints at data point (x, y): white is 255, the amber
    shading much less."""
    image = plot.grab().toImage()
    scene = plot.getPlotItem().getViewBox().mapViewToScene(QPointF(x, y))
    pt = plot.mapFromScene(scene)
    ratio = image.devicePixelRatio()
    return int(image.pixelColor(int(pt.x() * ratio), int(pt.y() * ratio)).blue())


def test_the_trace_has_every_reference_point_on_the_probe_time_axis(qtbot: Any, plot: Any) -> None:
    p, bridge = plot
    publish(bridge, probe_readings(20.0) + reference_readings(20.0, lambda t: False))
    _wait_drawn(qtbot, p, 100)
    x, north = p.ref_curves[0].getData()
    t = np.arange(100) / REF_HZ
    np.testing.assert_allclose(x, t, atol=1e-6)  # s since the first probe reading
    np.testing.assert_allclose(north, t, atol=1e-9)
    _, east = p.ref_curves[1].getData()
    assert east.max() == pytest.approx(30.0) and east[0] == 0.0
    _, down = p.ref_curves[2].getData()
    np.testing.assert_allclose(down, -2.0)
    _, mag = p.ref_curves[3].getData()
    np.testing.assert_allclose(mag, np.sqrt(north**2 + east**2 + 4.0), rtol=1e-9)
    # the reference pane follows the probe's time axis and holds every component
    assert p.ref_plot.getPlotItem().getViewBox().viewRange()[0] == pytest.approx(
        p.mag_plot.getPlotItem().getViewBox().viewRange()[0])
    lo, hi = p.ref_plot.getPlotItem().getViewBox().viewRange()[1]
    assert lo <= -mag.max() and hi >= mag.max()
    assert p.shaded_spans() == {"magnetometer": [], "accelerometer": [], "reference": []}


def test_disturbed_spells_are_shaded_on_every_pane_where_they_happened(
    qtbot: Any, plot: Any
) -> None:
    p, bridge = plot
    live = reference_readings(20.0, lambda t: 8.0 <= t < 12.0)
    publish(bridge, probe_readings(20.0) + live)
    _wait_drawn(qtbot, p, 100)
    shaded = p.shaded_spans()
    for pane in ("magnetometer", "accelerometer", "reference"):
        # from the first disturbed reading to the first quiet one after it
        assert _close(shaded[pane], [(8.0, 12.0)]), (pane, shaded[pane])
    # and painted there, on white where no curve runs
    assert _blue_at(p.mag_plot, 9.7, -31000.0) < 230
    assert _blue_at(p.mag_plot, 5.7, -31000.0) > 245
    assert _blue_at(p.acc_plot, 11.7, -6.3) < 230
    assert _blue_at(p.acc_plot, 13.3, -6.3) > 245
    # the engine's record of a later spell: shaded too, beside the live one
    publish(bridge, [FieldDisturbed(start_host_time=T0 + 15.0, end_host_time=T0 + 16.5,
                                    max_rate_nt_per_s=7.5, limit_nt_per_s=2.0)])
    qtbot.waitUntil(lambda: len(p.shaded_spans()["magnetometer"]) == 2, timeout=5000)
    for spans in p.shaded_spans().values():
        assert _close(spans, [(8.0, 12.0), (15.0, 16.5)]), spans


def test_a_spell_still_open_reaches_the_newest_reading(qtbot: Any, plot: Any) -> None:
    p, bridge = plot
    publish(bridge, probe_readings(10.0) + reference_readings(10.0, lambda t: t >= 6.0))
    _wait_drawn(qtbot, p, 50)
    assert _close(p.shaded_spans()["accelerometer"], [(6.0, 9.8)])
    publish(bridge, [FieldDisturbed(start_host_time=T0 + 6.0, end_host_time=None,
                                    max_rate_nt_per_s=10.0, limit_nt_per_s=2.0)])
    publish(bridge, reference_readings(12.0, lambda t: t >= 6.0)[50:])
    _wait_drawn(qtbot, p, 60)
    assert _close(p.shaded_spans()["magnetometer"], [(6.0, 11.8)])


def test_a_new_run_forgets_the_trace_and_the_shading(qtbot: Any, plot: Any) -> None:
    p, bridge = plot
    publish(bridge, probe_readings(5.0) + reference_readings(5.0, lambda t: t > 2.0))
    _wait_drawn(qtbot, p, 25)
    assert p.shaded_spans()["reference"]
    p.clear()
    p.redraw()
    assert len(p.variation) == 0
    assert p.shaded_spans() == {"magnetometer": [], "accelerometer": [], "reference": []}


def test_the_pane_is_not_shown_without_a_reference(qtbot: Any) -> None:
    p = LivePlot()
    qtbot.addWidget(p)
    p.show()
    assert not p.ref_plot.isVisible() and not p.ref_legend.isVisible()
    assert p.mag_plot.isVisible() and p.acc_plot.isVisible()
    p.show_reference(True)
    assert p.ref_plot.isVisible() and "disturbed" in p.ref_legend.text()


# --- the status light, in the main window -------------------------------------------------


@pytest.fixture
def window(qtbot: Any, tmp_path: Any) -> Any:
    services = GuiServices(
        db_path=tmp_path / "sessions.sqlite",
        certificate_dir=tmp_path / "certificates",
        sim_options=SimOptions(speed_scale=30.0),
        open_files=False,
    )
    w = MainWindow(services, sim=True)
    qtbot.addWidget(w, before_close_func=lambda w: w.shutdown())
    w.show()
    yield w


def test_the_panel_follows_the_bench_and_the_light_the_reference(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    qtbot.keyClicks(w.unit, "SN-REF-1")
    qtbot.keyClicks(w.operator, "A. Trainee")
    qtbot.mouseClick(w.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.devices is not None or bool(w.errors_shown), timeout=20_000)
    assert w.devices is not None, w.errors_shown
    has_reference = w.services.bench().reference is not None
    assert w.plot.ref_plot.isVisible() == has_reference
    assert w.lights.reference_box.isVisible() == has_reference

    publish(w.bridge, [ReferenceConnected(model="FLX-3", serial="R-0042", firmware="1.2",
                                          port="/dev/ttyUSB1", axes=["north", "east", "down"],
                                          optional=True)])
    qtbot.waitUntil(lambda: w.lights.reference_link.state == "on", timeout=5000)
    assert w.lights.reference_box.isVisible() and w.plot.ref_plot.isVisible()
    assert "R-0042" in w.lights.reference_identity.text()
    assert "/dev/ttyUSB1" in w.lights.reference_link.label.text()

    # a probe fault is not the reference's
    publish(w.bridge, [Fault(error="probe: no data on /dev/pts/3 for 0.50 s", type="ProbeSilent")])
    qtbot.waitUntil(lambda: bool(w.errors_shown), timeout=5000)
    assert w.lights.reference_link.state == "on"

    # an optional reference lost: amber, the run goes on
    publish(w.bridge, [ReferenceLost(error="refmag: no valid frame on /dev/ttyUSB1 for 2.0 s")])
    qtbot.waitUntil(lambda: w.lights.reference_link.state == "busy", timeout=5000)
    assert "goes on" in w.lights.reference_link.label.text()
    assert "no valid frame" in w.lights.reference_text.text()

    # a required one: its fault stops the run, red
    publish(w.bridge, [Fault(error="refmag: line /dev/ttyUSB1 lost (device reports readiness)",
                             type="RefmagDisconnected")])
    qtbot.waitUntil(lambda: w.lights.reference_link.state == "bad", timeout=5000)
    assert "stopped" in w.lights.reference_link.label.text()
    # the banner names the reference and what to do, not "something unexpected"
    assert w.errors_shown[-1].startswith("The reference magnetometer's serial line"), w.errors_shown
    assert "Resume" in w.errors_shown[-1]


def test_every_reference_fault_is_explained_in_plain_words() -> None:
    import drivers.refmag as refmag
    from app.gui.messages import explain_name

    names = [n for n, c in vars(refmag).items()
             if isinstance(c, type) and issubclass(c, refmag.RefmagError)]
    assert len(names) >= 8
    for name in names + ["RefmagSomethingNew"]:
        title, action = explain_name(name)
        assert "reference magnetometer" in title.lower(), (name, title)


def test_the_field_line_shows_the_rate_and_says_disturbed(qtbot: Any) -> None:
    from app.gui.status_lights import StatusLights

    lights = StatusLights()
    qtbot.addWidget(lights)
    lights.show_reference_field(ReferenceReading(host_time=T0, variation_nt=[0.0, 0.0, 0.0],
                                                 rate_nt_per_s=0.4, disturbed=False))
    assert "0.4 nT/s" in lights.reference_field.text() and "quiet" in lights.reference_field.text()
    lights.show_reference_field(ReferenceReading(host_time=T0, variation_nt=[5.0, 0.0, 0.0],
                                                 rate_nt_per_s=12.5, disturbed=True))
    assert "12.5 nT/s" in lights.reference_field.text()
    assert "DISTURBED" in lights.reference_field.text()


# --- the pure parts -----------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    flags=st.lists(st.booleans(), max_size=60),
    reported=st.lists(
        st.tuples(st.floats(0, 60), st.floats(0, 10), st.booleans()), max_size=8
    ),
)
def test_spans_are_sorted_disjoint_and_cover_every_disturbed_moment(
    flags: list[bool], reported: list[tuple[float, float, bool]]
) -> None:
    spans = DisturbedSpans()
    for k, flag in enumerate(flags):
        spans.live(float(k), flag)
    for start, length, still_open in reported:
        spans.report(start, None if still_open else start + length)
    drawn = spans.spans()
    for (a, b), (c, _) in zip(drawn, drawn[1:], strict=False):
        assert a <= b < c  # sorted, apart
    def covered(t: float) -> bool:
        return any(a <= t <= b for a, b in drawn)
    for k, flag in enumerate(flags):
        if flag:
            assert covered(float(k))
    for start, length, still_open in reported:
        end = max(start, spans.latest) if still_open else start + length
        assert covered(start) and covered(end)


@settings(max_examples=60, deadline=None)
@given(capacity=st.integers(2, 40), chunks=st.lists(st.integers(0, 50), max_size=10))
def test_variation_ring_keeps_the_newest_with_their_magnitude(
    capacity: int, chunks: list[int]
) -> None:
    ring = VariationRing(capacity)
    ts: list[float] = []
    start = 0
    for n in chunks:
        t = np.arange(start, start + n, dtype=float)
        ring.extend(t, np.c_[t, 2 * t, -2 * t])
        ts += list(t)
        start += n
    t_all, v = ring.window(-math.inf)
    np.testing.assert_allclose(t_all, ts[-capacity:] if ts else [])
    np.testing.assert_allclose(v[3], 3 * np.abs(t_all))
    if ts:
        assert ring.latest_time() == ts[-1]
        cut = ts[-1] - 3.0
        tw, _ = ring.window(cut)
        assert all(x >= cut for x in tw) and len(tw) == min(len(ring), 4)
