"""The run tab during a [ramp]: the engine's ramp events (what `magbench run` records for
thermal-ramp) reach the thermal plot through the RunBridge, and the technician reads the
stage, its target and the visits so far, as a soak's state is shown."""

from __future__ import annotations

from typing import Any

from app.gui.run_bridge import RunBridge
from app.gui.thermal_panel import ThermalPlot
from procedures.events import RampDone, RampStage, RampStarted, SoakStarted

START = RampStarted(plateau=0, key="ramp", from_c=25.0, to_c=150.0, rate_c_per_min=5.0,
                    hold_min=40.0, down_to_c=25.0, readings=10, rate_hz=10.0, stage="up",
                    resumed=False, limit_before_c_per_min=1.0)


def test_the_bridge_hands_each_ramp_event_to_the_plot(qtbot: Any) -> None:
    bridge = RunBridge()
    plot = ThermalPlot()
    qtbot.addWidget(plot)
    bridge.ramp.connect(plot.show_ramp)
    for event in (START, RampStage(plateau=0, stage="hold", working_setpoint_c=150.0,
                                   bench_s=1506.0, visits=201)):
        with qtbot.waitSignal(bridge.ramp, timeout=2000) as got:
            bridge.listener(event)
        assert got.args == [event]
    assert plot.soak_state == "ramp hold"
    plot.stop()


def test_the_plot_says_the_ramps_stage_target_and_visits(qtbot: Any) -> None:
    plot = ThermalPlot()
    qtbot.addWidget(plot)
    plot.show()
    plot.show_soak(SoakStarted(plateau=0, key="ramp", setpoint_c=25.0, attempt=1, band_c=3.0,
                               max_slope_c_per_min=0.5, window_s=60.0, timeout_s=3600.0))
    assert plot.band.isVisible()

    plot.show_ramp(START)
    text = plot.soak_label.text()
    assert "ramp (up)" in text and "25 → 150 °C at 5 °C/min" in text, text
    assert "hold 40 min" in text and "down to 25 °C" in text, text
    assert not plot.band.isVisible()  # the probe trails the air on purpose: no soak band
    assert plot.setpoint_line.isVisible() and plot.setpoint_line.value() == 150.0

    plot.show_ramp(RampStage(plateau=0, stage="hold", working_setpoint_c=150.0,
                             bench_s=1506.0, visits=201))
    text = plot.soak_label.text()
    assert "ramp (hold): at 150 °C for 40 min" in text and "201 visits" in text, text
    assert "25 min of bench time" in text, text

    plot.show_ramp(RampStage(plateau=0, stage="down", working_setpoint_c=150.0,
                             bench_s=3912.0, visits=540))
    assert "ramp (down): to 25 °C" in plot.soak_label.text()
    assert plot.setpoint_line.value() == 25.0

    plot.show_ramp(RampDone(plateau=0, key="ramp", visits=814, bench_s=5417.0, min_c=24.1,
                            max_c=148.9))
    text = plot.soak_label.text()
    assert "ramp done: 814 visits over 90.3 min" in text, text
    assert "probe 24.1 to 148.9 °C" in text, text
    assert not plot.setpoint_line.isVisible()
    plot.stop()


def test_a_resumed_ramp_on_its_way_down_targets_the_end(qtbot: Any) -> None:
    plot = ThermalPlot()
    qtbot.addWidget(plot)
    plot.show()
    resumed = RampStarted(plateau=0, key="ramp", from_c=25.0, to_c=150.0, rate_c_per_min=5.0,
                          hold_min=40.0, down_to_c=25.0, readings=10, rate_hz=10.0,
                          stage="down", resumed=True)
    plot.show_ramp(resumed)
    assert "ramp (resumed, down)" in plot.soak_label.text()
    assert plot.setpoint_line.value() == 25.0
    plot.stop()
