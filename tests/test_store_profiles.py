"""`resume` runs with the device profiles stored at `run`, not with whatever file of the
same name the current directory holds, and says when the disk copy changed or is gone.
Through the CLI in subprocesses, on simulators started by the test (a real bench's path)."""

from __future__ import annotations

import hashlib
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from drivers.profiles import reference_profile
from drivers.sim import ProbeIdentityData, TurntableSimConfig, start_simulated_bench
from procedures.store import SessionStore
from tests.store_helpers import fast_procedure_text

ROOT = Path(__file__).resolve().parents[1]


def bench_text(sim: object, tt: str, pr: str) -> str:
    return f"""
[bench]
id = "B-PROF"
lab = "test lab"
[location]
latitude_deg = 55.7
longitude_deg = 37.6
[field]
source = "measured"
total_nt = 50000
dip_deg = 65
[turntable]
profile = "{tt}"
axis_accuracy_deg = 0.01
host = "127.0.0.1"
port = {sim.server.port}
speed_deg_s = 400
accel_deg_s2 = 24000
[probe]
profile = "{pr}"
port = "{sim.probe_path}"
"""  # type: ignore[attr-defined]


def done_count(db: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return int(con.execute("SELECT COUNT(*) FROM attempt_done").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_resume_from_another_folder_uses_the_profiles_stored_at_run(tmp_path):
    a, b = tmp_path / "A", tmp_path / "B"
    a.mkdir()
    b.mkdir()
    db = tmp_path / "store.sqlite"
    tt_text = Path(reference_profile("turntable-tcp")).read_text()
    pr_text = Path(reference_profile("probe-ascii")).read_text()
    (a / "tt.toml").write_text(tt_text)
    (a / "pr.toml").write_text(pr_text)
    (a / "fast.toml").write_text(fast_procedure_text(readings=30))
    # folder B holds other files of the same names: reading them would fail loudly
    (b / "tt.toml").write_text("this is [[[ not a profile\n")
    (b / "pr.toml").write_text("neither = is this\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with start_simulated_bench(identity=ProbeIdentityData(serial="SN-P"),
                               config=TurntableSimConfig(speed_scale=20.0)) as sim:
        (a / "bench.toml").write_text(bench_text(sim, "tt.toml", "pr.toml"))
        run = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "run", "--procedure", "fast.toml", "--unit",
             "SN-P", "--bench", "bench.toml", "--db", str(db), "--quiet"],
            cwd=a, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.time() + 90
            while done_count(db) < 2 and time.time() < deadline and run.poll() is None:
                time.sleep(0.05)
            sim.turntable.inject("following_error")  # the next move stalls: run stops
            out, err = run.communicate(timeout=120)
        finally:
            if run.poll() is None:
                run.kill()
                run.wait()
        assert run.returncode == 2 and "resume with: magbench resume 1" in out, (out, err)

        store = SessionStore(db, create=False)
        files = {f.kind: f for f in store.session_files(1)}
        assert set(files) == {"turntable-profile", "probe-profile"}
        for kind, name, text in (("turntable-profile", "tt.toml", tt_text),
                                 ("probe-profile", "pr.toml", pr_text)):
            assert files[kind].source == str((a / name).resolve())
            assert files[kind].text == text
            assert files[kind].sha256 == hashlib.sha256(text.encode()).hexdigest()
        done_before = done_count(db)
        assert 2 <= done_before < len(store.plan(1))
        store.close()

        (a / "tt.toml").write_text(tt_text + "# edited after the run\n")
        (a / "pr.toml").unlink()
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "resume", "1", "--db", str(db), "--quiet"],
            cwd=b, env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode in (0, 1), (r.stdout, r.stderr)
    tt_src, pr_src = files["turntable-profile"].source, files["probe-profile"].source
    assert (f"turntable profile {tt_src} has changed on disk since the run" in r.stderr
            and "using the copy stored with the session" in r.stderr), r.stderr
    assert (f"probe profile {pr_src} is gone from disk; using the copy stored with the "
            "session") in r.stderr, r.stderr
    store = SessionStore(db, create=False)
    assert store.status(1) == "complete"
    notices = [e[3]["message"] for e in store.events(1) if e[1] == "notice"]
    assert len(notices) == 2 and any("gone from disk" in n for n in notices)
