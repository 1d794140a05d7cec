"""The Python API for production scripts, on the simulators."""

from __future__ import annotations

import json

from app.commands.run import JsonlEvents
from procedures.api import run_calibration
from procedures.engine import EventQueue
from procedures.fit_summary import FitSummary
from procedures.procedure import parse_procedure
from procedures.simbench import SimOptions
from procedures.store import SessionStore
from tests.store_helpers import fast_procedure

VERIFY_ONLY = """\
[procedure]
name = "verify-test"
[settle]
dwell_s = 0.05
window = 5
[acquisition]
rate_hz = 100
readings = 10
[[attitudes]]
alpha = 45
theta = 70
phi = 80
role = "verify"
[[attitudes]]
alpha = 200
theta = 120
phi = 330
role = "verify"
"""

FAST_SIM = SimOptions(speed_scale=20.0)


def test_script_loop_then_verification_only_run(tmp_path):
    db = tmp_path / "lab.sqlite"
    events = EventQueue()
    log = JsonlEvents(str(tmp_path / "events.jsonl"))  # what `magbench run --events` writes
    try:
        out = run_calibration(fast_procedure(), "SN-API", sim=FAST_SIM, db=db,
                              operator="script", listeners=[events, log])
    finally:
        log.close()
    assert (out.status, out.passed, out.exit_code) == ("completed", True, 0)
    kinds = set()
    while not events.queue.empty():
        kinds.add(events.queue.get().kind)
    assert {"session", "start", "attitude", "settle", "reading", "recorded", "progress",
            "stop", "fit"} <= kinds
    # the event log's lines keep the keys old logs have (kind and time, then the data)
    lines = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    first = {x["kind"]: set(x) for x in reversed(lines)}
    assert first["session"] == {"t", "kind", "id", "uid", "unit", "procedure", "attitudes"}
    assert first["progress"] == {"t", "kind", "done", "total", "eta_s"}
    assert first["fit"] == {"t", "kind", "revision", "passed", "summary"}
    fit_line = next(x for x in lines if x["kind"] == "fit")
    assert FitSummary.from_dict(fit_line["summary"]) == out.summary
    # a verification-only procedure checks the unit's stored calibration
    ver = run_calibration(parse_procedure(VERIFY_ONLY, "verify.toml"), "SN-API", sim=FAST_SIM,
                          db=db)
    assert ver.status == "completed" and ver.passed is True
    store = SessionStore(db)
    fit = store.fits(ver.session_id)[0]
    assert fit.options["mode"] == "verify-only"
    assert fit.options["calibration_from"]["session"] == out.session_id
    # the calibration applied is the stored one, character for character
    assert fit.result_json == store.fits(out.session_id)[0].result_json


def test_one_version_everywhere(tmp_path):
    """The version a session records, `magbench --version` and pyproject.toml agree."""
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    declared = tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    out = run_calibration(fast_procedure(), "SN-VER", sim=FAST_SIM, db=tmp_path / "v.sqlite")
    with SessionStore(tmp_path / "v.sqlite") as store:
        recorded = store.session(out.session_id).software_version
        fitted = store.fits(out.session_id)[0].options["software_version"]
    shown = subprocess.run([sys.executable, "-m", "app.cli", "--version"], cwd=root,
                           capture_output=True, text=True, timeout=60).stdout.split()
    assert shown[0] == "magbench"
    for v in (recorded, fitted, " ".join(shown[1:])):
        assert v.split()[0] == declared, v
