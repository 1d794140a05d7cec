"""The store commands end to end: run on the simulators, sessions, export, reanalyze,
and one clear line with exit code 2 for every kind of bad input."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli import main
from calibration.readings_csv import parse_readings_csv
from procedures.store import SessionStore
from tests.store_helpers import fast_procedure_text

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """One simulated run of the fast procedure through the CLI (a real subprocess)."""
    d = tmp_path_factory.mktemp("cli")
    proc = d / "fast.toml"
    proc.write_text(fast_procedure_text(readings=20))
    db = d / "s.sqlite"
    r = subprocess.run([sys.executable, "-m", "app.cli", "run", "--procedure", str(proc),
                        "--unit", "SN-CLI", "--sim", "--db", str(db)],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)
    return d, db, r


def test_run_sim_passes_and_stores_the_session(ran):
    d, db, r = ran
    assert r.returncode == 0, r.stderr
    assert "PASS" in r.stdout and "ETA" in r.stderr
    store = SessionStore(db)
    info = store.session(1)
    # the simulated probe reports the --unit serial; identity as read from the probe
    assert (info.unit_serial, info.probe_serial, info.probe_model) == ("SN-CLI", "SN-CLI", "MB-3")
    assert info.procedure_text == (d / "fast.toml").read_text()
    assert store.status(1) == "complete"
    assert [f.revision for f in store.fits(1)] == [1]


def test_sessions_lists_and_filters(ran, capsys):
    _, db, _ = ran
    assert main(["sessions", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "SN-CLI" in out and "complete" in out and "r1 PASS" in out
    assert main(["sessions", "--db", str(db), "--unit", "NOPE"]) == 0
    assert "SN-CLI" not in capsys.readouterr().out
    assert main(["sessions", "1", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "probe MB-3 serial SN-CLI" in out and "raw data sha256" in out


def test_export_is_readings_csv_the_fitter_reads(ran, tmp_path, capsys):
    _, db, _ = ran
    out = tmp_path / "r.csv"
    assert main(["export", "1", "--csv", str(out), "--db", str(db), "--role", "fit"]) == 0
    readings = parse_readings_csv(out.read_text(), str(out))
    store = SessionStore(db)
    fit_rows = [r for p, _, rs in store.acquisition(1) if p.role == "fit" for r in rs]
    assert len(readings) == len(fit_rows) == 12 * 20
    assert readings.n_attitudes == 12
    # exact round trip of the stored values
    assert readings.mag[0].tolist() == list(fit_rows[0].mag)


def test_exported_truth_is_what_magbench_sim_loads(ran, tmp_path, capsys):
    from app.commands.sim import load_truth
    from procedures.simbench import unit_truth

    _, db, _ = ran
    out = tmp_path / "truth.json"
    assert main(["export", "1", "--truth", str(out), "--db", str(db)]) == 0
    probe = load_truth(out, seed=0)
    assert (probe.truth.mag.matrix == unit_truth("SN-CLI").mag.matrix).all()
    assert probe.alpha0_deg == 1.5 and probe.noise.mag_nt == 10.0


def test_reanalyze_adds_a_revision_and_shows_changes(ran, capsys):
    _, db, _ = ran
    store = SessionStore(db)
    first = store.fits(1)[0]
    assert main(["reanalyze", "1", "--db", str(db), "--free", "dip"]) in (0, 1)
    out = capsys.readouterr().out
    assert "fit revision 2" in out and "changes from revision 1" in out
    fits = store.fits(1)
    assert [f.revision for f in fits] == [1, 2]
    assert fits[0] == first  # the earlier revision is untouched
    assert fits[1].options["free"] == ["dip"] and fits[1].options["reason"] == "reanalyze"
    assert main(["reanalyze", "--all", "--db", str(db)]) in (0, 1)
    assert [f.revision for f in store.fits(1)][-1] == 3


def test_resume_of_a_complete_session_is_refused(ran, capsys):
    _, db, _ = ran
    assert main(["resume", "1", "--db", str(db)]) == 2
    assert "session 1 is complete; nothing to resume" in capsys.readouterr().err


def bench_on(sim, bench_id: str, turntable_extra: str = "", tail: str = "") -> str:
    """A bench file pointing at a running simulated bench (real TCP port and pty)."""
    return (f"""
[bench]
id = "{bench_id}"
lab = "test lab"
[location]
latitude_deg = 55.7
longitude_deg = 37.6
[field]
source = "measured"
total_nt = 50000
dip_deg = 65
[turntable]
profile = "turntable-tcp"
axis_accuracy_deg = 0.01
host = "127.0.0.1"
port = {sim.server.port}
""" + turntable_extra + f"""[probe]
profile = "probe-ascii"
port = "{sim.probe_path}"
""" + tail)


def test_serial_mismatch_stops_before_anything_is_recorded(tmp_path, capsys):
    """A bench file pointing at a running bench whose probe is another unit."""
    from drivers.sim import ProbeIdentityData, start_simulated_bench

    with start_simulated_bench(identity=ProbeIdentityData(serial="OTHER-7")) as sim:
        bench = tmp_path / "bench.toml"
        bench.write_text(bench_on(sim, "B-T"))
        db = tmp_path / "s.sqlite"
        before = sim.world.attitude()
        rc = main(["run", "--procedure", "quick-12", "--unit", "SN-1", "--bench", str(bench),
                   "--db", str(db), "--quiet"])
        assert sim.world.attitude() == before  # the table was not even homed
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err == ("magbench: error: the probe on the bench reports serial 'OTHER-7', "
                   "not --unit 'SN-1'; nothing was recorded")
    assert SessionStore(db).session_ids() == []


BROKEN_PROC = "[procedure]\nname = 'x'\n[[attitudes]]\nalpha = 0\ntheta = 190\nphi = 0\n"
BROKEN_BENCH = "[bench]\nid = 'b'\nlab = 'l'\n[location]\nlatitude_deg = 95\nlongitude_deg = 0\n"


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["run", "--procedure", "{d}/p.toml", "--unit", "S", "--sim", "--db", "{d}/s.sqlite"],
         "{d}/p.toml:5: attitudes[0].theta: expected an angle in degrees from 0 to 180, got 190"),
        (["run", "--procedure", "quick-12", "--unit", "S", "--bench", "{d}/b.toml",
          "--db", "{d}/s.sqlite"],
         "{d}/b.toml:5: location.latitude_deg: expected a latitude in degrees from -90 to 90, "
         "got 95"),
        (["run", "--procedure", "nonesuch", "--unit", "S", "--sim", "--db", "{d}/s.sqlite"],
         "procedure 'nonesuch': no such file and no built-in of that name"),
        (["resume", "42", "--db", "{d}/s.sqlite"], "no session '42' in {d}/s.sqlite"),
        (["export", "42", "--csv", "{d}/x.csv", "--db", "{d}/s.sqlite"],
         "no session '42' in {d}/s.sqlite"),
        (["reanalyze", "42", "--db", "{d}/s.sqlite"], "no session '42' in {d}/s.sqlite"),
        (["sessions", "--db", "{d}/junk.sqlite"],
         "session store {d}/junk.sqlite is corrupted or not a magbench database"),
        (["resume", "1", "--db", "{d}/missing.sqlite"],
         "session store {d}/missing.sqlite does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, expected):
    d = str(tmp_path)
    (tmp_path / "p.toml").write_text(BROKEN_PROC)
    (tmp_path / "b.toml").write_text(BROKEN_BENCH)
    (tmp_path / "junk.sqlite").write_bytes(b"\x00garbage" * 512)
    SessionStore(tmp_path / "s.sqlite").close()
    r = subprocess.run([sys.executable, "-m", "app.cli", *[a.format(d=d) for a in argv]],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("magbench: error: " + expected.format(d=d)), lines[0]


def test_locked_store_is_one_line_and_exit_2(ran, tmp_path):
    _, db, _ = ran
    holder = sqlite3.connect(db, isolation_level=None, timeout=0)
    holder.execute("BEGIN IMMEDIATE")  # another process would hold the write lock like this
    try:
        r = subprocess.run([sys.executable, "-m", "app.cli", "reanalyze", "1", "--db", str(db)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"magbench: error: session store {db} is locked by another process (waited 5 s); "
        "close the other magbench and retry"]


def test_a_session_being_recorded_cannot_be_resumed_twice(tmp_path, capsys):
    from procedures.api import session_lock
    from procedures.bench import sim_bench
    from tests.store_helpers import fast_procedure

    store = SessionStore(tmp_path / "s.sqlite")
    proc = fast_procedure()
    sid = store.create_session(
        operator="t", unit_serial="SN", probe_model="MB-3", probe_serial="SN",
        probe_firmware="1", bench_id="SIM-1", bench=sim_bench().to_dict(),
        procedure_name=proc.name,
        procedure_text=proc.text, plan=[(a.key, a.role, *a.angles) for a in proc.attitudes])
    with session_lock(store, sid):  # as a running `magbench run` holds it
        rc = main(["resume", str(sid), "--db", str(store.path)])
    assert rc == 2
    assert f"session {sid} is being recorded by another magbench process" in \
        capsys.readouterr().err


def test_procedures_lists_builtins_with_durations(capsys):
    assert main(["procedures", "--sim"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:]
            if not line.split()[0].endswith(":")}  # "NAME: ramp ..." says what a ramp does
    assert set(rows) == {"quick-12", "standard-36", "full-72", "thermal-4", "thermal-ramp",
                         "verification"}
    assert rows["standard-36"][1:3] == ["36", "8"]
    minutes, seconds = rows["standard-36"][3].split(":")
    assert 30 < int(minutes) * 60 + int(seconds) < 180  # a simulated standard run


def test_run_with_a_bench_file_on_devices_it_does_not_start(tmp_path, capsys):
    """The production path: devices named by a bench file (here, simulators we started)."""
    import numpy as np

    from calibration.reference import FieldReference
    from calibration.synthetic import Noise, SyntheticProbe
    from drivers.sim import ProbeIdentityData, TurntableSimConfig, start_simulated_bench
    from procedures.simbench import unit_truth

    probe = SyntheticProbe(unit_truth("SN-BENCH"), Noise(10.0, 0.002),
                           rng=np.random.default_rng(5), reference=FieldReference(50000, 65))
    proc = tmp_path / "fast.toml"
    proc.write_text(fast_procedure_text(readings=20))
    with start_simulated_bench(probe.sample, identity=ProbeIdentityData(serial="SN-BENCH"),
                               config=TurntableSimConfig(speed_scale=20.0)) as sim:
        bench = tmp_path / "bench.toml"
        bench.write_text(bench_on(sim, "B-REAL", turntable_extra="speed_deg_s = 400\n"
                                    "accel_deg_s2 = 24000\n",
                                    tail='[tolerances."MB-3"]\nazimuth_deg = 0.2\n'))
        db = tmp_path / "s.sqlite"
        rc = main(["run", "--procedure", str(proc), "--unit", "SN-BENCH", "--bench", str(bench),
                   "--db", str(db), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0, out
    store = SessionStore(db)
    info = store.session(1)
    assert not info.simulated and info.sim is None and info.bench_id == "B-REAL"
    summary = store.fits(1)[0].summary
    assert summary["tolerance_model"] == "MB-3" and summary["checks"]["azimuth"]["limit"] == 0.2
