"""A session started from the GUI is set up exactly as `magbench run` sets one up.

Both go through procedures.api.prepare_session: the same serial check, fault reset,
homing, plan order (from the attitude after homing) and stored metadata, including the
simulated unit's `truth` that procedures.simcheck and `magbench export --truth` read.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from app.gui.main_window import MainWindow
from procedures.api import run_calibration
from procedures.simbench import SimOptions, unit_truth
from procedures.store import SessionStore
from tests.gui.test_gui_window import FAST, UNIT, connect, start, wait_finished, window

__all__ = ["window"]  # the fixture, shared with the window tests

IDENTITY = ("id", "uid", "created_at")  # differ between any two sessions


def _metadata(store: SessionStore, sid: int) -> dict[str, Any]:
    info = dataclasses.asdict(store.session(sid))
    return {k: v for k, v in info.items() if k not in IDENTITY}


def test_gui_and_cli_simulated_sessions_store_the_same_metadata(
    qtbot: Any, window: MainWindow, tmp_path: Path
) -> None:
    w = window
    connect(qtbot, w)
    start(qtbot, w)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    gui_store = w.services.store
    (gui_sid,) = gui_store.session_ids()

    cli = run_calibration(FAST, UNIT, sim=SimOptions(speed_scale=30.0),
                          db=tmp_path / "cli.sqlite", operator="A. Trainee")
    assert cli.status == "completed", cli.error
    with SessionStore(tmp_path / "cli.sqlite") as cli_store:
        cli_meta = _metadata(cli_store, cli.session_id)
        cli_plan = cli_store.plan(cli.session_id)
    gui_meta = _metadata(gui_store, gui_sid)

    assert gui_meta["sim"] is not None
    assert gui_meta["sim"]["truth"] == unit_truth(UNIT).to_dict()
    assert gui_meta == cli_meta
    # the same attitudes; the order may differ, as it may between two CLI runs: the
    # table's attitude after homing carries a few millidegrees of encoder noise and
    # 0 vs 359.995 deg can break a near-tie in the optimiser differently
    def attitudes(plan: Any) -> list[tuple[Any, ...]]:
        return sorted((e.key, e.role, e.alpha_deg, e.theta_deg, e.phi_deg) for e in plan)

    assert attitudes(gui_store.plan(gui_sid)) == attitudes(cli_plan)


def test_gui_clears_a_latched_fault_before_the_run_as_the_cli_does(
    qtbot: Any, window: MainWindow
) -> None:
    w = window
    connect(qtbot, w)
    assert w.devices is not None and w.devices.sim is not None
    w.devices.sim.turntable.inject("limit")  # latched (not an e-stop): refuses motion
    qtbot.waitUntil(lambda: w.devices.turntable.status().fault, timeout=5000)
    start(qtbot, w)
    out = wait_finished(qtbot, w)
    assert out["status"] == "completed", out
    sid = out["session_id"]
    assert len(w.services.store.done(sid)) == len(w.services.store.plan(sid))
