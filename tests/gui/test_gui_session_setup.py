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


def test_gui_and_cli_connect_to_the_bench_files_overridden_addresses(tmp_path: Path) -> None:
    """A real bench: [turntable] host/port and [probe] port override the profiles'
    defaults; the GUI must connect where `magbench run` connects."""
    from app.gui.services import GuiServices
    from drivers.sim import start_simulated_bench
    from procedures.api import connect_bench
    from procedures.bench import load_bench
    from tests.test_cli_store import bench_on

    with start_simulated_bench() as sim:
        bench_file = tmp_path / "bench.toml"
        bench_file.write_text(bench_on(sim, "B-OVERRIDE"))
        services = GuiServices(db_path=tmp_path / "gui.sqlite", bench_path=bench_file,
                               open_files=False)
        try:
            gui = services.connect(sim=False)
            try:
                gui_where = (gui.turntable.profile.host, gui.turntable.profile.port,
                             gui.probe.port)
                assert gui.identity.serial == sim.probe.identity.serial
            finally:
                gui.close()
        finally:
            services.close()
        cli = connect_bench(load_bench(bench_file), "unused")
        try:
            cli_where = (cli.turntable.profile.host, cli.turntable.profile.port, cli.probe.port)
        finally:
            cli.close()
    assert gui_where == cli_where == ("127.0.0.1", sim.server.port, sim.probe_path)


VERTICAL = """\
[procedure]
name = "vertical-only"
title = "cannot calibrate: every fit attitude vertical"
[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0
[acquisition]
rate_hz = 100
readings = 10
[[grids]]
alpha = 0
theta = 0
phi = [0, 90, 180, 270]
[[attitudes]]
key = "V1"
alpha = 135
theta = 50
phi = 200
role = "verify"
"""


def _gui_run(tmp_path: Path, procedure: Path, unit: str) -> tuple[Any, Any]:
    """A whole run through GuiServices and a RunBridge (no window): (services, outcome)."""
    from app.gui.run_bridge import RunBridge
    from app.gui.services import GuiServices

    services = GuiServices(db_path=tmp_path / "gui.sqlite", sim_options=SimOptions(
        speed_scale=30.0), open_files=False)
    bridge = RunBridge()
    devices = services.connect(sim=True, unit=unit)
    try:
        job = services.start_run(devices, str(procedure), unit, "A. Trainee", bridge)
        job.join(120)
        assert not job.alive()
    finally:
        devices.close()
    return services, job.outcome


def test_gui_records_a_failed_fit_as_the_cli_does(tmp_path: Path) -> None:
    proc = tmp_path / "vertical.toml"
    proc.write_text(VERTICAL)
    services, out = _gui_run(tmp_path, proc, "SN-VERT")
    try:
        assert out["status"] == "acquired", out
        assert "recorded but not fitted" in out["error"]
        (sid,) = services.store.session_ids()
        kinds = [e[1] for e in services.store.events(sid)]
        assert "fit_failed" in kinds and not services.store.fits(sid)
    finally:
        services.close()
    cli = run_calibration(proc, "SN-VERT", sim=SimOptions(speed_scale=30.0),
                          db=tmp_path / "cli.sqlite")
    assert (cli.status, cli.exit_code) == ("acquired", 2)
    with SessionStore(tmp_path / "cli.sqlite") as store:
        assert "fit_failed" in [e[1] for e in store.events(cli.session_id)]


def test_gui_words_the_verdict_as_the_cli_prints_it(tmp_path: Path) -> None:
    import io

    from app.commands._store_args import print_fit
    from procedures.fit_summary import FitSummary

    services, out = _gui_run(tmp_path, FAST, UNIT)
    try:
        assert out["status"] == "completed", out
        sid = out["session_id"]
        shown = services.summary(sid, None)
        f = services.store.fits(sid)[-1]
        printed = io.StringIO()
        print_fit(sid, f.revision, FitSummary.from_dict(f.summary), printed)
    finally:
        services.close()
    cli_lines = [ln.strip() for ln in printed.getvalue().splitlines()[1:]]
    # every line the CLI prints under its headline, the GUI shows word for word
    assert cli_lines and [ln.strip() for ln in shown.notes] == cli_lines
    assert any(ln.startswith("azimuth") and ln.endswith(" ok") for ln in cli_lines)


def test_gui_names_a_turntable_that_does_not_answer_at_the_overridden_address(
    tmp_path: Path,
) -> None:
    import socket

    from app.gui.messages import user_message
    from app.gui.services import GuiServices
    from drivers.errors import DriverError
    from drivers.sim import start_simulated_bench
    from tests.test_cli_store import bench_on

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    with start_simulated_bench() as sim:
        text = bench_on(sim, "B-DEAD").replace(f"port = {sim.server.port}", f"port = {dead}")
        (tmp_path / "bench.toml").write_text(text)
        services = GuiServices(db_path=tmp_path / "gui.sqlite",
                               bench_path=tmp_path / "bench.toml", open_files=False)
        try:
            try:
                services.connect(sim=False).close()
            except DriverError as exc:
                said = user_message(exc)
            else:
                raise AssertionError("connected to a port nothing listens on")
        finally:
            services.close()
    assert said.startswith("The turntable does not answer") and f":{dead}" in said
