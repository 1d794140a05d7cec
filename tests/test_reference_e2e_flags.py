"""`magbench run`'s and `magbench gui`'s --reference and --variation: a mistake is one line,
exit 2, before a simulator starts, a window opens or a session is recorded."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
UNIT = "SN-E2EREF"


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, env=os.environ,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(("flags", "words"), [
    (["--sim", "--variation", "gale"], ["--variation", "gale", "steps", "storm"]),
    (["--reference"], ["--reference", "only with --sim"]),
    (["--variation", "steps"], ["--variation", "only with --sim"]),
    (["--sim", "--reference", "--bench", "b.toml"], ["--reference", "[reference]"]),
])
def test_a_mistake_in_the_reference_flags_is_one_line(tmp_path, flags, words):
    db = tmp_path / "s.sqlite"
    done = run_cli("run", "--procedure", "quick-12", "--unit", UNIT, "--db", str(db),
                   "--quiet", *flags)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not db.exists() or SessionStore(db).session_ids() == []


@pytest.mark.parametrize(("flags", "words"), [
    (["--reference"], ["--reference", "only with --sim"]),
    (["--sim", "--variation", "gale"], ["--variation", "gale", "steps"]),
    (["--sim", "--reference", "--bench", "b.toml"], ["--reference", "[reference]"]),
])
def test_a_mistake_in_the_gui_practice_flags_is_one_line(tmp_path, flags, words):
    done = run_cli("gui", "--db", str(tmp_path / "s.sqlite"), *flags)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
