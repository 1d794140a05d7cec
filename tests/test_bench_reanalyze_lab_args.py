"""bench/bench_reanalyze_lab.py's own options: a --budget that is not a positive number of
seconds, or fewer than one --fill-procs, is one line and exit 2 before the store is filled
(a --budget 0 filled the store, then interrupted the CLI as it started: "reanalyze failed";
nan ended in a traceback; --fill-procs 0 ran as 1)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("args", "named"), [
    (["--budget", "0"], "--budget"),
    (["--budget", "-5"], "--budget"),
    (["--budget", "nan"], "--budget"),
    (["--fill-procs", "0"], "--fill-procs"),
])
def test_a_wrong_option_is_one_line_before_the_store_is_filled(args: list[str], named: str
                                                               ) -> None:
    r = subprocess.run([sys.executable, "bench/bench_reanalyze_lab.py", "--backends", "sqlite",
                        "--sessions", "1", "--jobs", "1,1", *args],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], r.stderr
    assert "synthesised" not in r.stdout  # nothing was filled


def test_a_pass_that_refits_nothing_in_its_budget_is_reported_not_divided_by() -> None:
    # 0.3 s: the CLI is interrupted before it has refitted a session (the first pass
    # printed none, and the second's ratio to it divided by zero)
    r = subprocess.run([sys.executable, "bench/bench_reanalyze_lab.py", "--backends", "sqlite",
                        "--sessions", "1", "--jobs", "1,2", "--budget", "0.3"],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.startswith("SQLite ")]
    assert [row[1] for row in rows] == ["1", "2"]  # both passes, side by side
    for row in rows:
        assert float(row[2]) == 0.0 and row[3] == "n/a" and row[4] == "0/1", row
