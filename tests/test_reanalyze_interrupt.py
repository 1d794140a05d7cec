"""A Ctrl-C in the middle of `magbench reanalyze --all --jobs 2` (the terminal's SIGINT, to
the CLI and its pool processes alike): one line, exit 130, every session it printed stored
as the revision it printed, none stored twice; a second pass then adds exactly one
revision to every session."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

from procedures.store import SessionStore
from tests.bulk_sessions import synthesise

ROOT = Path(__file__).resolve().parents[1]
HEADLINE = re.compile(r"^session (\d+), fit revision (\d+):")
N = 24


def _revisions(db: Path) -> dict[int, list[int]]:
    with SessionStore(db, create=False) as store:
        return {sid: [f.revision for f in store.fits(sid)] for sid in store.session_ids()}


def test_ctrl_c_mid_pass_keeps_every_printed_session_and_a_second_pass_adds_one_each(
        tmp_path):
    db = tmp_path / "s.sqlite"
    with SessionStore(db) as store:
        for i in range(N):  # each with its first revision
            synthesise(store, seed=i, serial=f"SN-{i % 3}", n_fit=12, n_verify=4,
                       per_attitude=6, settle=2)
    p = subprocess.Popen([sys.executable, "-m", "app.cli", "reanalyze", "--all", "--jobs", "2",
                          "--db", str(db)], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    printed: dict[int, int] = {}
    assert p.stdout is not None
    for line in p.stdout:
        m = HEADLINE.match(line)
        if m:
            printed[int(m[1])] = int(m[2])
            if len(printed) == 3:
                break
    os.killpg(p.pid, signal.SIGINT)  # as the terminal sends it: to every process
    out, err = p.communicate(timeout=300)
    printed.update({int(m[1]): int(m[2]) for m in map(HEADLINE.match, out.splitlines()) if m})
    assert p.returncode == 130, (p.returncode, err)
    assert err.strip() == "magbench: interrupted", err
    assert len(printed) < N  # stopped mid-pass
    after = _revisions(db)
    for sid, rev in printed.items():
        assert rev == 2 and after[sid] == [1, 2], (sid, rev, after[sid])
    assert all(revs in ([1], [1, 2]) for revs in after.values()), after

    r = subprocess.run([sys.executable, "-m", "app.cli", "reanalyze", "--all", "--jobs", "2",
                        "--db", str(db)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode in (0, 1), r.stderr
    again = _revisions(db)
    assert {sid: len(revs) for sid, revs in again.items()} == {
        sid: len(revs) + 1 for sid, revs in after.items()}
