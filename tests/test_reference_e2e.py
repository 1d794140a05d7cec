"""Issue 12 end to end, in subprocesses: `magbench run --sim --reference --variation steps`
records a simulated reference beside the probe; killed mid-run, `magbench resume` goes on
with the stored sim options (the same variation, the reference again); `magbench
certificate` then names the reference and states the variation range it saw, in the JSON
and the PDF, and `magbench verify` finds the certificate intact."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pypdf import PdfReader

from procedures.bench import Bench
from procedures.store import SessionStore
from tests.cert_sessions import write_lab
from tests.sim_process import events

ROOT = Path(__file__).resolve().parents[1]
UNIT = "SN-E2EREF"


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cli(*args), cwd=ROOT, env=os.environ, capture_output=True,
                          text=True, timeout=timeout)


def _pdf_text(path: Path) -> str:
    # one space for any run of whitespace: typst breaks lines where it likes
    return " ".join(" ".join(p.extract_text() for p in PdfReader(path).pages).split())


def _frames_range_ned(store: SessionStore, sid: int) -> np.ndarray:
    """Per NED axis, the peak-to-peak of the reference's stored frames over the readings'
    span (rotated with the bench's stated axes): what the certificate should state."""
    bench = Bench.from_dict(store.session(sid).bench)
    assert bench.reference is not None
    times = [r.host_time for _, _, rows in store.acquisition(sid) for r in rows]
    frames = [f for f in store.reference_samples(sid) if min(times) <= f.host_time <= max(times)]
    ned = np.array([f.field_nt for f in frames]) @ bench.reference.to_ned().T
    return np.ptp(ned, axis=0)


def test_a_simulated_run_with_a_reference_resumes_and_is_certified_with_it(tmp_path):
    db, log = tmp_path / "s.sqlite", tmp_path / "ev.jsonl"
    write_lab(tmp_path)
    child = subprocess.Popen(cli("run", "--sim", "--reference", "--variation", "steps",
                                 "--procedure", "quick-12", "--unit", UNIT, "--db", str(db),
                                 "--quiet", "--events", str(log)),
                             cwd=ROOT, env=os.environ, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while sum(e["kind"] == "recorded" for e in events(log)) < 3:
        assert child.poll() is None and time.monotonic() < deadline, child.communicate()
        time.sleep(0.05)
    child.send_signal(signal.SIGKILL)
    child.communicate(timeout=30)
    sid = next(e["id"] for e in events(log) if e["kind"] == "session")
    store = SessionStore(db, create=False)
    kept = store.reference_samples(sid)
    store.close()
    assert kept  # the reference recorded beside the probe before the kill

    done = run_cli("resume", str(sid), "--db", str(db), "--quiet")
    assert done.returncode in (0, 1), done.stdout + done.stderr
    store = SessionStore(db, create=False)
    try:
        assert store.status(sid) == "complete"
        info = store.session(sid)
        assert info.sim["variation"] == "steps" and info.sim["reference"] is True
        frames = store.reference_samples(sid)
        assert frames[:len(kept)] == kept and len(frames) > len(kept)
        kinds = [k for _, k, _, _ in store.events(sid)]
        assert kinds.count("reference") == 2  # the run and the resume each name it
        want = _frames_range_ned(store, sid)
    finally:
        store.close()

    out = tmp_path / "out"
    done = run_cli("certificate", str(sid), "--db", str(db), "--out", str(out))
    assert done.returncode in (0, 1), done.stdout + done.stderr
    (cert_json,) = out.glob("*.json")
    (cert_pdf,) = out.glob("*.pdf")
    cert = json.loads(cert_json.read_text(encoding="utf-8"))
    fv = cert["field_variation"]
    assert fv["reference_magnetometer"]["axes"] == ["east", "north", "up"]
    assert fv["reference_magnetometer"]["serial"]
    got = np.array([fv["range_nt"][k] for k in ("north", "east", "down")])
    # the frames' own noise (0.1 nT) and the alignment's interpolation at the span's ends
    np.testing.assert_allclose(got, want, atol=1.0)
    text = _pdf_text(cert_pdf)
    for words in ("Reference magnetometer", "Field variation", "Clock offset",
                  f"east {fv['range_nt']['east']!r} nT"):
        assert words in text, words

    done = run_cli("verify", str(cert_json), "--db", str(db))
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[0].endswith(": intact")
