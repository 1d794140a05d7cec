"""`magbench run` / `resume` on a bench file with [reference], in a subprocess, against a
`magbench sim` process (turntable, probe) and a simulated reference on a pty: a reference
whose field disagrees with the bench's is refused before the table moves (one line, exit
2), and a SIGKILL mid-run keeps every reference frame committed, the resume recording
more."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from drivers.sim.refmag_sim import RefmagSimConfig, RefmagSimulator
from procedures.store import SessionStore
from tests.sim_process import bench_file, events, magbench_sim, table
from tests.store_helpers import fast_procedure_text

ROOT = Path(__file__).resolve().parents[1]
UNIT = "SIM0001"  # the serial `magbench sim`'s probe reports
TOTAL_NT, DIP_DEG = 50000.0, 70.0


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def reference_config(extra_down_nt: float = 0.0) -> RefmagSimConfig:
    dip = math.radians(DIP_DEG)
    return RefmagSimConfig(main_ned_nt=(TOTAL_NT * math.cos(dip), 0.0,
                                        TOTAL_NT * math.sin(dip) + extra_down_nt))


def with_reference(bench: Path, port: str) -> Path:
    bench.write_text(bench.read_text() + f'[reference]\nprofile = "refmag"\nport = "{port}"\n')
    return bench


def test_a_reference_field_off_the_bench_is_refused_in_one_line(tmp_path):
    with magbench_sim() as sim, RefmagSimulator(reference_config(3000.0)) as ref:
        bench = with_reference(bench_file(tmp_path, sim.port, sim.probe, dip_deg=DIP_DEG),
                               ref.path)
        db = tmp_path / "s.sqlite"
        done = subprocess.run(cli("run", "--procedure", "quick-12", "--unit", UNIT,
                                  "--bench", str(bench), "--db", str(db), "--quiet"),
                              cwd=ROOT, env=os.environ, capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 2, done.stdout + done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert "reference field agrees" in lines[0] and "50000 nT" in lines[0]
        assert "field_limit_nt" in lines[0] and "nothing was moved" in lines[0]
        with table(sim) as t:
            st = t.status()
        assert not st.homed and not st.moving  # the table was never touched
    assert not db.exists() or SessionStore(db).session_ids() == []


def test_a_sigkill_mid_run_keeps_the_reference_frames_and_resume_records_more(tmp_path):
    proc_file = tmp_path / "fast.toml"
    proc_file.write_text(fast_procedure_text(readings=30))
    with magbench_sim() as sim, RefmagSimulator(reference_config()) as ref:
        bench = with_reference(bench_file(tmp_path, sim.port, sim.probe, dip_deg=DIP_DEG),
                               ref.path)
        db, log = tmp_path / "s.sqlite", tmp_path / "ev.jsonl"
        child = subprocess.Popen(cli("run", "--procedure", str(proc_file), "--unit", UNIT,
                                     "--bench", str(bench), "--db", str(db), "--quiet",
                                     "--events", str(log)),
                                 cwd=ROOT, env=os.environ, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while sum(e["kind"] == "recorded" for e in events(log)) < 3:
            assert child.poll() is None and time.monotonic() < deadline, child.communicate()
            time.sleep(0.05)
        seen = SessionStore(db, create=False)
        sid = next(e["id"] for e in events(log) if e["kind"] == "session")
        before = seen.reference_samples(sid)
        seen.close()
        child.send_signal(signal.SIGKILL)
        child.communicate(timeout=30)
        assert child.returncode == -signal.SIGKILL
        store = SessionStore(db, create=False)
        kept = store.reference_samples(sid)
        store.close()
        # every frame committed before the kill is still there, unchanged, none twice
        assert len(before) > 0 and kept[:len(before)] == before
        assert len({f.seq for f in kept}) == len(kept)
        done = subprocess.run(cli("resume", str(sid), "--db", str(db), "--quiet"),
                              cwd=ROOT, env=os.environ, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode in (0, 1), done.stdout + done.stderr
    store = SessionStore(db, create=False)
    try:
        assert store.status(sid) == "complete"
        frames = store.reference_samples(sid)
        assert frames[:len(kept)] == kept and len(frames) > len(kept)
        # the resumed segment's frames cover its readings
        last_reading = max(row.host_time for _, _, rows in store.acquisition(sid)
                           for row in rows)
        assert frames[-1].host_time >= last_reading - 0.2
        kinds = [k for _, k, _, _ in store.events(sid)]
        assert kinds.count("reference") == 2  # the run and the resume each name it
        assert store.reference_status(sid)
    finally:
        store.close()
