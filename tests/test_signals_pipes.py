"""Faults named as what they are, through the CLI in a subprocess: output into a pipe its
reader has closed (`magbench sessions | head -1`), an `--events` file that cannot be
written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]


def closed_pipe_run(*args: str) -> subprocess.CompletedProcess[str]:
    """Run magbench with stdout into a pipe whose reader is already gone, as `| head -1`
    is once it has its line (deterministic: every write meets EPIPE)."""
    r, w = os.pipe()
    os.close(r)
    try:
        return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, stdout=w,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(w)


def a_store_with_sessions(path: Path, n: int) -> Path:
    with SessionStore(path) as store:
        for i in range(n):
            store.create_session(
                operator="t", unit_serial=f"SN-{i}", probe_model="M", probe_serial=f"SN-{i}",
                probe_firmware="1", bench_id="B", bench={"field": {"source": "measured"}},
                procedure_name="quick-12", procedure_text="[procedure]\nname='quick-12'\n",
                plan=[("a", "fit", 0.0, 45.0, 0.0)])
    return path


@pytest.mark.parametrize("args", [("procedures",), ("sessions",), ("--help",)],
                         ids=["procedures", "sessions", "help"])
def test_output_into_a_closed_pipe_ends_quietly(tmp_path, args):
    extra: tuple[str, ...] = ()
    if args == ("sessions",):
        extra = ("--db", str(a_store_with_sessions(tmp_path / "s.sqlite", 30)))
    out = closed_pipe_run(*args, *extra)
    assert "BrokenPipe" not in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert out.stderr == ""
    assert out.returncode != 1  # 1 means "out of tolerance" to a script


@pytest.mark.parametrize("where", ["no-such-dir/ev.jsonl", "."], ids=["missing-dir", "a-dir"])
def test_events_to_a_bad_path_is_one_line_before_anything_runs(tmp_path, where):
    target = tmp_path / where
    out = subprocess.run([sys.executable, "-m", "app.cli", "run", "--sim", "--procedure",
                          "quick-12", "--unit", "SIM-0001", "--db", str(tmp_path / "s.sqlite"),
                          "--events", str(target), "--quiet"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("magbench: error: --events") and str(target) in lines[0]
    assert not (tmp_path / "s.sqlite").exists()  # refused before the store was touched
