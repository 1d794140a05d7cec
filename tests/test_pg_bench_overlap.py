"""bench/bench_lab_concurrency.py's `overlap` prototype (two committer connections, ids
reserved in blocks) stores every reading in arrival order: nothing lost and each session's
digest, recomputed from what the bench sent, equal to the store's, beside the engine's
recorder; and the breakdown of arrival-to-commit is printed for both. On SQLite the
prototype is skipped in one line. Timing is printed by the benchmark, never asserted."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_overlap_loses_nothing_and_keeps_the_digest() -> None:
    r = subprocess.run([sys.executable, "bench/bench_lab_concurrency.py", "--backends",
                        "postgres,sqlite", "--seconds", "3", "--benches", "2", "--rate", "300",
                        "--variants", "engine,overlap"],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    if "PostgreSQL skipped" in r.stdout:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(r.stdout)
        pytest.skip(r.stdout.strip())
    blocks = {m.group(1): m.group(2) for m in re.finditer(
        r"^PostgreSQL, (\w+) recorder:.*?\n(.*?)(?=\n\n)", r.stdout, re.M | re.S)}
    assert set(blocks) == {"engine", "overlap"}, r.stdout
    for variant, text in blocks.items():
        m = re.search(r"readings produced (\d+), stored (\d+) .*lost (-?\d+)", text)
        assert m, text
        produced, stored, lost = map(int, m.groups())
        assert produced > 0 and stored == produced and lost == 0, (variant, text)
        assert "digests recomputed from what each bench sent: 2/2 correct" in text, text
        assert "stopped" not in text, text
        parts = re.search(r"probe thread late p50 ([\d.]+) .*queued p50 ([\d.]+)", text)
        assert parts and all(float(x) >= 0 for x in parts.groups()), text
    assert "SQLite (one file), overlap recorder: skipped" in r.stdout
