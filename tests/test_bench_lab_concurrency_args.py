"""bench/bench_lab_concurrency.py's own options: a wrong --variants or --pairs is one line
and exit 2 before any bench starts (the recorders run in a process pool, where a wrong
variant used to hang the pool or end in a worker's traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("args", "named"), [
    (["--variants", "bogus"], "bogus"),
    (["--variants", "engine:soon"], "engine:soon"),
    (["--variants", "engine:-1"], "engine:-1"),
    (["--variants", "engine,"], "''"),
    (["--pairs", "0"], "--pairs"),
])
def test_a_wrong_option_is_one_line_before_any_bench_starts(args: list[str], named: str
                                                            ) -> None:
    r = subprocess.run([sys.executable, "bench/bench_lab_concurrency.py", "--backends",
                        "sqlite", "--seconds", "1", "--benches", "1", *args],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert "SQLite" not in r.stdout  # no bench ran
