"""The small pieces on their own: error advice, attitude table, lights, attitude panel."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from PySide6.QtCore import Qt

from app.cli import main as cli_main
from app.gui.attitude_panel import AttitudePanel, angle_diff_deg
from app.gui.attitude_table import AttitudeTableModel
from app.gui.messages import explain, user_message, user_message_for
from app.gui.run_bridge import RunBridge
from app.gui.status_lights import StatusLights
from drivers import errors as de
from drivers.types import Attitude, ProbeStats, TurntableStatus
from procedures import errors as pe


def test_emergency_stop_message_says_what_to_do() -> None:
    text = user_message(de.EmergencyStop("turntable: emergency stop at alpha=10", 5))
    assert text.startswith("Turntable emergency stop is active: release it, then press Reset.")
    assert "alpha=10" in text  # the driver's own detail is kept


@pytest.mark.parametrize("cls", [
    c for c in vars(de).values()
    if isinstance(c, type) and issubclass(c, de.DriverError) and c is not de.ProfileError
])
def test_every_driver_error_has_its_own_or_family_advice(cls: type) -> None:
    exc = cls.__new__(cls)  # constructors differ; only the class matters here
    title, action = explain(exc)
    assert title != "Something unexpected went wrong"
    assert action


def test_engine_fault_events_are_explained_by_class_name() -> None:
    # the engine reports faults as {"type": name, "error": text}, not the exception
    text = user_message_for("FollowingError", "axis theta lagged 2.1 deg")
    assert "following error" in text and "Reset" in text and "2.1 deg" in text
    assert "Resume" in user_message_for("RunFailed", "the probe sent no readings for 3 s")
    assert user_message_for("TotallyNew", "x").startswith("Something unexpected")
    assert "serial number" in user_message(pe.SerialMismatchError("probe reports SN2"))


def plan(n: int) -> list[Any]:
    from procedures.store import PlanEntry

    return [PlanEntry(i, f"A{i}", "fit" if i % 4 else "verify", 10.0 * i, 45.0, 359.9996)
            for i in range(n)]


def test_attitude_table_fills_as_attitudes_are_recorded(qtbot: Any) -> None:
    model = AttitudeTableModel()
    changed: list[int] = []
    model.dataChanged.connect(lambda a, b: changed.append(a.row()))
    model.set_plan(plan(5))
    assert model.rowCount() == 5 and model.count("pending") == 5
    model.update(2, state="moving")
    model.update(2, state="done", actual=(20.0004, 45.001, 359.9996), n_readings=25,
                 settle="stable in 0.4 s")
    assert changed == [2, 2]  # only that row repaints
    shown = [model.data(model.index(2, c)) for c in range(model.columnCount())]
    assert shown[:5] == ["3", "fit", "20.0", "45.0", "360.0"]
    assert shown[5:8] == ["20.000", "45.001", "0.000"]  # toolface wraps: not 360.000
    assert shown[8:] == ["done", "stable in 0.4 s", "25"]
    assert model.data(model.index(2, 0), Qt.ItemDataRole.BackgroundRole) is not None
    assert model.count("done") == 1
    with pytest.raises(ValueError):
        model.update(1, state="exploded")
    model.update(99, state="done")  # an index not in the plan changes nothing
    assert model.count("done") == 1


@given(a=st.floats(-720, 720), c=st.floats(0, 360))
def test_attitude_difference_is_the_short_way_round(a: float, c: float) -> None:
    d = angle_diff_deg(a, c)
    assert -180.0 < d <= 180.0
    assert abs(((a - c) - d) / 360.0 - round((a - c - d) / 360.0)) < 1e-9


def test_status_lights_show_turntable_and_probe(qtbot: Any) -> None:
    lights = StatusLights()
    qtbot.addWidget(lights)
    lights.show_turntable(TurntableStatus(True, False, True, True, True, False, 5, 17,
                                          Attitude(1.0, 2.0, 3.0)))
    assert (lights.homed.state, lights.moving.state, lights.fault.state,
            lights.estop.state) == ("on", "off", "bad", "bad")
    assert "5" in lights.fault_text.text()
    lights.show_probe(ProbeStats(frames=1000, checksum_errors=3, lost_frames=2), 99.6)
    assert lights.rate.text() == "100 readings/s"
    assert lights.lost.text() == "2" and lights.checksum.text() == "3"
    assert "d01b1b" in lights.lost.styleSheet()  # counts above zero stand out
    lights.show_disconnected()
    assert lights.connected.state == "off" and lights.estop.state == "unknown"


def test_attitude_panel(qtbot: Any) -> None:
    p = AttitudePanel()
    qtbot.addWidget(p)
    p.set_commanded(0.0, 90.0, 180.0)
    p.set_actual(359.9, 90.02, 180.0)
    assert p.actual["alpha"].text() == "359.900°"
    assert p.diff["alpha"].text() == "-0.100°" and p.diff["theta"].text() == "+0.020°"
    assert p.diff["phi"].text() == "+0.000°"


def test_bridge_delivers_engine_events_as_queued_signals(qtbot: Any) -> None:
    import threading

    from procedures import events as ev

    bridge = RunBridge()
    got: list[tuple[str, Any, bool]] = []
    gui = threading.get_ident()
    bridge.progress.connect(lambda d, n, eta: got.append(("progress", (d, n),
                                                          threading.get_ident() == gui)))
    bridge.attitude.connect(lambda i, s, info: got.append((s, i, threading.get_ident() == gui)))

    def engine() -> None:  # as the engine's worker thread would
        bridge.listener(ev.Progress(done=3, total=16, eta_s=12.0))
        bridge.listener(ev.AttitudeStarted(idx=3, key="A3", role="fit", commanded=[1, 2, 3],
                                           attempt=1, estimated_move_s=None))
        for k in range(500):
            bridge.listener(ev.Reading(id=k, attempt=1, phase="acquire", seq=k, t_ms=k,
                                       host_time=float(k), mag=[1, 2, 3], acc=[0, 0, 9.8],
                                       temp_c=20.0))
        bridge.listener(ev.Recorded(idx=3, key="A3", readings=500, actual=[1, 2, 3],
                                    settle={}))

    t = threading.Thread(target=engine)
    t.start()
    t.join()
    qtbot.waitUntil(lambda: len(got) == 3, timeout=2000)
    assert got == [("progress", (3, 16), True), ("moving", 3, True), ("done", 3, True)]
    rows = bridge.take_readings()  # the readings: one batch, not 500 signals
    assert len(rows) == 500 and rows[-1][0] == 499.0 and bridge.take_readings() == []


def test_gui_command_refuses_a_broken_bench_file_in_one_line(tmp_path: Path,
                                                             capsys: Any) -> None:
    bench = tmp_path / "bench.toml"
    bench.write_text("[bench]\nid = \"B1\"\n[field]\nsource = \"measured\"\ntotal_nt = -5\n")
    code = cli_main(["gui", "--bench", str(bench), "--db", str(tmp_path / "s.sqlite")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("magbench: error: ") and "bench.toml" in err[0]
