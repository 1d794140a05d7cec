"""The GUI's practice path on a bench file with [reference]: GuiServices connects the
simulated reference as `magbench run --sim` does, and the run the window starts records
it (its identity and its frames) through procedures.api, no window needed."""

from __future__ import annotations

from pathlib import Path

from procedures.bench import SIM_BENCH_TOML
from procedures.simbench import SimOptions
from procedures.store import SessionStore
from tests.store_helpers import fast_procedure_text

UNIT = "SN-GUIREF"


def test_a_practice_run_records_the_simulated_reference(tmp_path: Path) -> None:
    from app.gui.run_bridge import RunBridge
    from app.gui.services import GuiServices

    bench = tmp_path / "bench.toml"
    bench.write_text(SIM_BENCH_TOML + '\n[reference]\nprofile = "refmag"\n')
    procedure = tmp_path / "fast.toml"
    procedure.write_text(fast_procedure_text())
    services = GuiServices(db_path=tmp_path / "gui.sqlite", bench_path=bench,
                           sim_options=SimOptions(speed_scale=30.0), open_files=False)
    bridge = RunBridge()
    heard: list[object] = []
    bridge.listener = _tee(bridge.listener, heard)  # type: ignore[method-assign]
    devices = services.connect(sim=True, unit=UNIT)
    try:
        assert devices.reference is not None
        job = services.start_run(devices, str(procedure), UNIT, "A. Trainee", bridge)
        job.join(120)
        assert not job.alive()
    finally:
        devices.close()
    assert job.outcome is not None and job.outcome["status"] == "completed", job.outcome
    store = SessionStore(tmp_path / "gui.sqlite", create=False)
    sid = job.outcome["session_id"]
    kinds = [k for _, k, _, _ in store.events(sid)]
    assert kinds.count("reference") == 1 and "fault" not in kinds
    assert store.reference_samples(sid) and store.reference_status(sid)
    assert any(getattr(e, "kind", "") == "reference_reading" for e in heard)


def _tee(listener, heard):
    def both(event):
        heard.append(event)
        listener(event)
    return both
