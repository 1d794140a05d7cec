"""`magbench sim --chamber` as a user runs it: the chamber's address is printed in the form
a bench file's [chamber] takes, and the real chamber driver, configured from a bench file
holding exactly those lines, sets a setpoint and reads the process value move."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.chamber import open_chamber
from procedures.api import chamber_profile
from procedures.bench import load_bench
from tests.chamber_helpers import wait_for

ROOT = Path(__file__).resolve().parents[1]

BENCH = """
[bench]
id = "B-CHSIM"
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
[probe]
profile = "probe-ascii"
[chamber]
{chamber}
"""


def start_sim(*extra: str) -> tuple[subprocess.Popen[str], dict[str, str]]:
    """`magbench sim` in a subprocess; its printed lines by what they name."""
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--port", "0", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    lines: dict[str, str] = {}
    assert proc.stdout is not None
    for line in proc.stdout:
        name = line.split(":", 1)[0]
        lines[name] = line.strip()
        if line.startswith("Ctrl+C"):
            break
    return proc, lines


def stop_sim(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err


@pytest.mark.parametrize("transport", ["tcp", "rtu"])
def test_chamber_driver_reaches_the_printed_address_sets_and_reads_back(tmp_path: Path,
                                                                        transport: str):
    proc, lines = start_sim("--transport", transport, "--chamber", "--chamber-port", "0")
    try:
        assert "chamber" in lines, (lines, proc.poll())
        line = lines["chamber"]
        kind = "Modbus TCP" if transport == "tcp" else "Modbus RTU"
        assert line.startswith(f"chamber: {kind} ") and " device id 2; " in line, line
        # what follows "[chamber] " pasted, one key a line, into a bench file's [chamber]
        override = line.split("[chamber] ", 1)[1].split(", ")
        bench_path = tmp_path / "bench.toml"
        bench_path.write_text(BENCH.format(chamber="\n".join(override)))
        bench = load_bench(bench_path)
        prof = chamber_profile(bench)
        assert prof.transport == transport
        address = line.split()[3]
        if transport == "tcp":
            assert f"{prof.host}:{prof.port}" == address
        else:
            assert prof.serial_port == address
        chamber = open_chamber(prof)
        chamber.connect()
        try:
            before = chamber.status()
            assert before.air_c is not None and abs(before.air_c - 23.0) < 2.0  # the room
            chamber.set_ramp(0.0)  # no ramp limit: the working setpoint jumps
            chamber.set_setpoint(60.0)
            chamber.set_mode("auto")
            got = chamber.settings()
            assert abs(got.setpoint_c - 60.0) < 0.11 and got.mode == "auto", got
            st = wait_for("the working setpoint at 60",
                          lambda: (s := chamber.status()).working_setpoint_c > 59.9 and s)
            assert st.heater_pct > 0  # heating towards it
            # the process value (the air) rises from the room towards the setpoint
            wait_for("the air warming", lambda: ((a := chamber.status().air_c) is not None
                                                 and a > before.air_c + 0.3), timeout=20.0)
        finally:
            chamber.safe()
            chamber.close()
    finally:
        stop_sim(proc)


def test_chamber_profile_file_is_served_and_printed_by_its_path(tmp_path: Path):
    src = (ROOT / "drivers" / "profiles" / "chamber-tcp.toml").read_text()
    own = tmp_path / "my-chamber.toml"
    own.write_text(src.replace("device_id = 2", "device_id = 7"))
    proc, lines = start_sim("--chamber-profile", str(own), "--chamber-port", "0")
    try:
        line = lines["chamber"]
        assert " device id 7; " in line and f'profile = "{own.resolve()}"' in line, line
    finally:
        stop_sim(proc)


@pytest.mark.parametrize("args, message", [
    (["--chamber-port", "5021"], "--chamber-port: given without --chamber"),
    (["--chamber", "--chamber-port", "70000"], "--chamber-port: expected 0..65535"),
    (["--chamber-profile", "nowhere.toml"], "nowhere.toml"),
])
def test_bad_chamber_option_is_one_line_exit_2(args: list[str], message: str):
    r = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--port", "0", *args],
                       cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and r.stdout == "", (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr


def test_a_soak_time_scale_the_probe_line_cannot_carry_is_refused_before_anything_runs(tmp_path):
    db = tmp_path / "s.sqlite"
    r = subprocess.run([sys.executable, "-m", "app.cli", "run", "--procedure", "thermal-4",
                        "--unit", "SN-FAST", "--sim", "--soak-time-scale", "300",
                        "--db", str(db)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "magbench: error: --soak-time-scale: expected a number above 0 and at most 120, "
        "got 300"]
    assert not db.exists()
