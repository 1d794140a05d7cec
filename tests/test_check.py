"""`magbench check` (a technician's pre-flight) and the same pre-flight in `run`, through
the CLI in a subprocess against the simulators: every check one line, nothing moved, and
a plan outside the turntable profile's limits refused before anything moves or records."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sim_process import (
    Sim,
    bench_file,
    magbench_sim,
    table,
)

from drivers.profiles import reference_profile
from drivers.sim import start_simulated_bench
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]


def magbench(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def lines(out: str) -> dict[str, str]:
    """{check name: 'ok ...' or 'FAIL ...'} from check's output."""
    got = {}
    for line in out.splitlines():
        verdict, _, rest = line.partition("  ")
        name, _, detail = rest.strip().partition(": ")
        assert verdict.strip() in ("ok", "FAIL"), line
        got[name] = f"{verdict.strip()} {detail}"
    return got


def narrow_profile(tmp_path: Path, theta_max: float) -> Path:
    """The reference turntable profile with theta limited to 0..theta_max."""
    text = Path(reference_profile("turntable-tcp")).read_text()
    head, _, tail = text.partition("[axes.theta]\nmin_deg = 0.0\nmax_deg = 180.0")
    assert tail, "reference profile layout changed"
    path = tmp_path / "narrow.toml"
    path.write_text(f"{head}[axes.theta]\nmin_deg = 0.0\nmax_deg = {theta_max}{tail}")
    return path


@pytest.fixture
def bench():
    with start_simulated_bench() as b:
        yield b


def command_writes(b) -> int:
    prof = b.turntable_profile
    return sum(len(b.server.writes(prof.holding[k])) for k in ("command", "speed",
                                                                 "target_alpha"))


def test_check_on_a_good_bench_is_all_ok_and_moves_nothing(tmp_path, bench):
    path = bench_file(tmp_path, bench.server.port, bench.probe_path)
    before = bench.world.attitude()
    db = tmp_path / "s.sqlite"
    out = magbench("check", "--bench", str(path), "--procedure", "quick-12", "--db", str(db),
                   "--unit", "SIM0001")
    assert out.returncode == 0, out.stdout + out.stderr
    got = lines(out.stdout)
    for name in ("bench file", "reference field (measured)", "plan within the turntable's "
                 "limits", "attitudes distinct", "session store writable",
                 "turntable answers", "turntable state", "turntable heartbeat",
                 "probe identity", "probe streams at 100 Hz"):
        assert got[name].startswith("ok"), (name, out.stdout)
    assert "not homed" in got["turntable state"]
    assert "SIM0001" in got["probe identity"]
    assert bench.world.attitude() == before
    assert command_writes(bench) == 0  # no command, no speed, no target written
    assert not db.exists()             # checked, not created


def test_check_names_every_failure_in_one_line_each(tmp_path, bench):
    narrow = narrow_profile(tmp_path, 120.0)
    path = bench_file(tmp_path, bench.server.port, bench.probe_path,
                      turntable_profile=narrow.name)
    out = magbench("check", "--bench", str(path), "--procedure", "quick-12", "--db",
                   str(tmp_path / "no" / "such" / "s.sqlite"), "--unit", "SN-OTHER")
    assert out.returncode == 2, out.stdout + out.stderr
    assert "Traceback" not in out.stderr
    failed = [ln for ln in out.stdout.splitlines() if ln.startswith("FAIL")]
    text = "\n".join(failed)
    assert "theta=135" in text and "0..120" in text  # the plan outside the limits
    assert "not --unit 'SN-OTHER'" in text
    assert len(failed) == 2, out.stdout
    assert command_writes(bench) == 0


def test_check_of_a_bench_file_that_cannot_be_fitted_against_is_one_line(tmp_path, bench):
    path = bench_file(tmp_path, bench.server.port, bench.probe_path, dip_deg=90.0)
    out = magbench("check", "--bench", str(path), "--procedure", "quick-12", "--db",
                   str(tmp_path / "s.sqlite"))
    assert out.returncode == 2, out.stdout + out.stderr
    failed = [ln for ln in out.stdout.splitlines() if ln.startswith("FAIL")]
    assert len(failed) == 1 and "field.dip_deg" in failed[0] and "got 90" in failed[0]
    assert command_writes(bench) == 0


def test_check_without_a_turntable_says_so_and_goes_on(tmp_path, bench):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    path = bench_file(tmp_path, dead, bench.probe_path)
    out = magbench("check", "--bench", str(path), "--db", str(tmp_path / "s.sqlite"))
    assert out.returncode == 2
    got = lines(out.stdout)
    assert got["turntable answers"].startswith("FAIL")
    assert f"127.0.0.1:{dead}" in got["turntable answers"]
    assert got["probe identity"].startswith("ok")  # the probe is still checked


@pytest.fixture
def sim() -> Iterator[Sim]:
    with magbench_sim() as s:
        yield s


def test_run_with_a_plan_outside_the_limits_is_refused_before_anything_moves(tmp_path, sim):
    narrow = narrow_profile(tmp_path, 120.0)
    path = bench_file(tmp_path, sim.port, sim.probe, turntable_profile=narrow.name)
    db = tmp_path / "s.sqlite"
    with table(sim) as t:
        before = t.status()
    out = magbench("run", "--procedure", "quick-12", "--unit", "SIM0001", "--bench",
                   str(path), "--db", str(db), "--quiet")
    assert out.returncode == 2, out.stdout + out.stderr
    err = out.stderr.strip().splitlines()
    assert len(err) == 1, out.stderr
    assert err[0].startswith("magbench: error: pre-flight: plan within the turntable's "
                             "limits:")
    assert "theta=135" in err[0] and "nothing was moved or recorded" in err[0]
    time.sleep(0.2)
    with table(sim) as t:
        after = t.status()
    assert not after.homed and not after.moving  # not even homed
    assert after.attitude.as_tuple() == pytest.approx(before.attitude.as_tuple(), abs=1e-9)
    with SessionStore(db, create=False) as store:
        assert store.session_ids() == []


def test_resume_with_the_rest_of_the_plan_outside_the_limits_is_refused_before_moving(
        tmp_path, sim):
    """A session whose remaining attitudes the table (the profile stored with it) cannot
    reach, as a magbench without the pre-flight could record: resume refuses at once
    instead of failing at the first such attitude, again and again."""
    import hashlib

    from procedures.bench import load_bench
    from procedures.procedure import load_procedure
    from procedures.store import SessionFile

    profile = narrow_profile(tmp_path, 120.0)  # theta 0..120; quick-12 goes beyond
    path = bench_file(tmp_path, sim.port, sim.probe, turntable_profile=profile.name)
    db = tmp_path / "s.sqlite"
    proc = load_procedure("quick-12")
    assert any(a.angles[1] > 120.0 for a in proc.attitudes)
    files = [SessionFile(f"{kind}-profile", str(f), hashlib.sha256(f.read_bytes()).hexdigest(),
                         f.read_text()) for kind, f in
             (("turntable", profile), ("probe", Path(reference_profile("probe-ascii"))))]
    with SessionStore(db) as store:
        sid = store.create_session(
            operator="test", unit_serial="SIM0001", probe_model="SIM", probe_serial="SIM0001",
            probe_firmware="1", bench_id="sim", bench=load_bench(path).to_dict(),
            procedure_name=proc.name, procedure_text=proc.text,
            plan=[(a.key, a.role, *a.angles) for a in proc.attitudes], files=files)
        n_readings, n_attempts = store.count_readings(sid), len(store.attempts(sid))
        status = store.status(sid)
    with table(sim) as t:
        before = t.status().attitude.as_tuple()
    for _ in range(2):  # the same answer each time, and nothing recorded
        out = magbench("resume", str(sid), "--db", str(db), "--quiet")
        assert out.returncode == 2, out.stdout + out.stderr
        err = out.stderr.strip().splitlines()
        assert len(err) == 1 and "pre-flight: plan within the turntable's limits" in err[0]
    with table(sim) as t:
        after = t.status()
    assert not after.moving
    assert after.attitude.as_tuple() == pytest.approx(before, abs=1e-9)
    with SessionStore(db, create=False) as store:
        assert store.count_readings(sid) == n_readings
        assert len(store.attempts(sid)) == n_attempts
        assert store.status(sid) == status
