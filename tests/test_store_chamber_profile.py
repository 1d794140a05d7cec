"""A thermal run on a bench described by files stores the chamber profile with the session
(as it stores the turntable's and the probe's), and `resume` builds the chamber from that
stored copy, saying when the file on disk changed. Through the CLI in subprocesses, on
simulators started by the test (a real bench's path: nothing is simulated in the CLI)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from drivers.profiles import reference_profile
from drivers.sim import (
    ChamberSimConfig,
    ProbeIdentityData,
    TurntableSimConfig,
    start_simulated_bench,
)
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]

# One plateau just above the simulated room, soaked in seconds by a fast chamber (below).
PROCEDURE = """\
[procedure]
name = "thermal-profile-test"
[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0
[acquisition]
rate_hz = 10
readings = 10
[soak]
band_c = 1.0
max_slope_c_per_min = 6.0
window_s = 2
timeout_s = 120
[[attitudes]]
key = "A"
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]
[[attitudes]]
key = "B"
alpha = 60
theta = 90
phi = 120
[[plateau]]
key = "T25"
setpoint_c = 25
"""

# a chamber whose air and probe core follow in seconds, so a real-time soak is short
FAST_CHAMBER = ChamberSimConfig(air_tau_s=2.0, probe_tau_s=3.0, heat_max_c_s=2.0,
                                cool_max_c_s=2.0, step_s=0.1)


def bench_text(sim: object, chamber: str) -> str:
    return f"""
[bench]
id = "B-CHPROF"
lab = "test lab"
[location]
latitude_deg = 55.7
longitude_deg = 37.6
[field]
source = "measured"
total_nt = 50000
dip_deg = 65
[turntable]
profile = "turntable-tcp"
axis_accuracy_deg = 0.01
host = "127.0.0.1"
port = {sim.server.port}
speed_deg_s = 400
accel_deg_s2 = 24000
[probe]
profile = "probe-ascii"
port = "{sim.probe_path}"
min_c = -20
max_c = 175
[chamber]
profile = "{chamber}"
host = "127.0.0.1"
port = {sim.chamber_server.port}
min_c = -40
max_c = 180
"""  # type: ignore[attr-defined]


def recorded(events: Path) -> int:
    if not events.exists():
        return 0
    n = 0
    for line in events.read_text().splitlines():
        try:
            n += json.loads(line).get("kind") == "recorded"
        except json.JSONDecodeError:
            break  # the line being written
    return n


def test_chamber_profile_is_stored_and_resume_uses_the_stored_copy(tmp_path):
    a, b = tmp_path / "A", tmp_path / "B"
    a.mkdir()
    b.mkdir()
    db = tmp_path / "store.sqlite"
    ch_text = Path(reference_profile("chamber-tcp")).read_text()
    (a / "ch.toml").write_text(ch_text)
    (a / "thermal.toml").write_text(PROCEDURE)
    # folder B holds another file of the same name: reading it would fail loudly
    (b / "ch.toml").write_text("this is [[[ not a profile\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    events = tmp_path / "events.jsonl"
    with start_simulated_bench(identity=ProbeIdentityData(serial="SN-CP"),
                               config=TurntableSimConfig(speed_scale=20.0), chamber=True,
                               chamber_config=FAST_CHAMBER) as sim:
        (a / "bench.toml").write_text(bench_text(sim, "ch.toml"))
        run = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "run", "--procedure", "thermal.toml", "--unit",
             "SN-CP", "--bench", "bench.toml", "--db", str(db), "--quiet",
             "--events", str(events)],
            cwd=a, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.time() + 120
            while recorded(events) < 1 and time.time() < deadline and run.poll() is None:
                time.sleep(0.05)
        finally:
            run.send_signal(signal.SIGKILL)
            out, err = run.communicate(timeout=30)
        assert run.returncode == -signal.SIGKILL, (out, err)  # killed mid-plateau

        store = SessionStore(db, create=False)
        files = {f.kind: f for f in store.session_files(1)}
        assert set(files) == {"turntable-profile", "probe-profile", "chamber-profile"}
        ch = files["chamber-profile"]
        assert ch.source == str((a / "ch.toml").resolve())
        assert ch.text == ch_text
        assert ch.sha256 == hashlib.sha256(ch_text.encode()).hexdigest()
        assert 1 <= len(store.done(1)) < len(store.plan(1))
        store.close()

        (a / "ch.toml").write_text(ch_text + "# edited after the run\n")
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "resume", "1", "--db", str(db), "--quiet"],
            cwd=b, env=env, capture_output=True, text=True, timeout=180)
    # a one-plateau session is recorded in full; its fit may refuse it (exit 2, said so)
    assert r.returncode in (0, 1) or "recorded but not fitted" in r.stdout, (r.stdout, r.stderr)
    assert (f"chamber profile {ch.source} has changed on disk since the run" in r.stderr
            and "using the copy stored with the session" in r.stderr), r.stderr
    store = SessionStore(db, create=False)
    assert store.next_plan_index(1) is None  # the resumed run reached the chamber and ended
    notices = [e[3]["message"] for e in store.events(1) if e[1] == "notice"]
    assert len(notices) == 1 and notices[0].startswith("chamber profile "), notices
