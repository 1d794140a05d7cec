"""The run tab's plot of the stop rule: predicted U against time, the targets, and what
the rule says, fed with the events a run publishes (from another thread, as the engine's)."""

from __future__ import annotations

import math
import os
import threading
from typing import Any

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

from app.gui.run_bridge import RunBridge  # noqa: E402
from app.gui.uncertainty_plot import UncertaintyPlot  # noqa: E402
from procedures.events import (  # noqa: E402
    TargetNotReached,
    TargetReached,
    UncertaintyPredicted,
)

TARGETS = {"az": 0.05}


def predicted(n: int, u: float | None, t: float, reason: str = "") -> UncertaintyPredicted:
    return UncertaintyPredicted(after_attitudes=n, u_az_deg=u,
                                u_zen_deg=None if u is None else u / 4,
                                u_tf_deg=None if u is None else u / 2, elapsed_s=t,
                                reason=reason, targets=TARGETS)


def test_the_plot_shows_u_against_time_and_the_target(qtbot: Any) -> None:
    w = UncertaintyPlot()
    qtbot.addWidget(w)
    w.show_event(predicted(4, None, 4.0, "not yet identifiable: 4 attitudes, at least 5 "
                           "needed"))
    assert "not yet identifiable" in w.state.text()
    assert len(w.curves["az"].getData()[0] or []) == 0
    for n, (u, t) in enumerate([(0.2, 5.0), (0.09, 6.1), (0.04, 7.3)], start=5):
        w.show_event(predicted(n, u, t))
    xs, ys = w.curves["az"].getData()
    assert list(xs) == [5.0, 6.1, 7.3]
    # the y axis is logarithmic: what is drawn is log10 of each U
    assert [round(10 ** y, 6) for y in ys] == [0.2, 0.09, 0.04]
    assert len(w.curves["zen"].getData()[0]) == 3
    assert "U(azimuth) 0.0400°" in w.state.text()
    assert set(w.target_lines) == {"az"}
    assert math.isclose(10 ** w.target_lines["az"].value(), 0.05)
    w.show_event(TargetReached(after_attitudes=7, u_az_deg=0.04, u_zen_deg=0.01,
                               u_tf_deg=0.02, targets=TARGETS, skipped=[9, 10],
                               reason="U(azimuth) 0.0400 deg (target 0.05) after 7 fit "
                                      "attitudes; the 8 held-out attitudes pass"))
    assert w.state.text().startswith("target reached: U(azimuth) 0.0400 deg")
    w.clear()
    assert len(w.curves["az"].getData()[0] or []) == 0 and not w.target_lines


def test_a_target_not_reached_is_said(qtbot: Any) -> None:
    w = UncertaintyPlot()
    qtbot.addWidget(w)
    w.show_event(TargetNotReached(after_attitudes=12, u_az_deg=0.02, u_zen_deg=0.005,
                                  u_tf_deg=0.01, targets={"az": 0.0001},
                                  reason="the target was not reached: U(azimuth) 0.0200 deg "
                                         "(target 0.0001) after all 12 fit attitudes"))
    assert "the target was not reached" in w.state.text()
    assert "az" in w.target_lines


def test_the_bridge_hands_the_rules_events_to_the_gui_thread(qtbot: Any) -> None:
    bridge = RunBridge()
    plot = UncertaintyPlot()
    qtbot.addWidget(plot)
    bridge.uncertainty.connect(plot.show_event)
    worker = threading.Thread(target=bridge.listener, args=(predicted(5, 0.1, 3.0),))
    with qtbot.waitSignal(bridge.uncertainty, timeout=5000):
        worker.start()
        worker.join()
    qtbot.waitUntil(lambda: len(plot.curves["az"].getData()[0] or []) == 1, timeout=5000)
