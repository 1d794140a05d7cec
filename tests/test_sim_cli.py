"""`magbench sim` as a user runs it: an independent Modbus client (Debian's mbpoll) homes
the table, commands a move and reads angles and status, using only docs/protocols.md."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.commands.sim import check_serial, check_speed_scale, load_truth
from app.errors import UserError
from drivers.identifiers import RULE, IdentifierError
from drivers.probe import Probe
from drivers.profiles import load_probe_profile, reference_profile

ROOT = Path(__file__).resolve().parents[1]


def start_sim(*extra: str) -> tuple[subprocess.Popen[str], dict[str, str]]:
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--port", "0", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    info: dict[str, str] = {}
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("turntable:"):
            info["modbus"] = line.split()[3]
        elif line.startswith("probe:"):
            info["probe"] = line.split()[1]
            info["serial"] = line.rsplit("serial ", 1)[-1].strip()
        elif line.startswith("Ctrl+C"):
            break
    return proc, info


def stop_sim(proc: subprocess.Popen[str]) -> str:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return err


def mbpoll(port: str, *args: str) -> str:
    cmd = ["mbpoll", "-m", "tcp", "-p", port, "-a", "1", "-0", "-1", *args]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=10)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def values(text: str) -> dict[int, float]:
    """mbpoll's '[addr]: value' lines."""
    return {int(a): float(v) for a, v in re.findall(r"\[(\d+)\]:\s+(-?[\d.]+)", text)}


@pytest.mark.skipif(shutil.which("mbpoll") is None, reason="mbpoll not installed "
                    "(scripts/system-deps.sh installs it)")
def test_mbpoll_homes_moves_and_reads_the_simulated_table():
    proc, info = start_sim("--speed-scale", "10")
    try:
        port = info["modbus"].rsplit(":", 1)[1]
        host = "127.0.0.1"
        # home: command register 10 := 2
        mbpoll(port, "-r", "10", "-t", "4", host, "2")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            st = values(mbpoll(port, "-r", "6", "-c", "3", "-t", "3", host))
            if int(st[6]) & 0b101 == 0b101:      # homed and in position
                break
            time.sleep(0.2)
        assert int(st[6]) & 1, st
        # targets as float32, high word first (-B), then command 1 = move
        mbpoll(port, "-r", "0", "-t", "4:float", "-B", host, "120.5", "60", "270")
        mbpoll(port, "-r", "10", "-t", "4", host, "1")
        assert values(mbpoll(port, "-r", "10", "-t", "4", host))[10] == 0  # command taken
        while time.monotonic() < deadline:
            st = values(mbpoll(port, "-r", "6", "-c", "3", "-t", "3", host))
            if int(st[6]) & 0b110 == 0b100:      # in position, not moving
                break
            time.sleep(0.2)
        assert int(st[6]) & 0b1111 == 0b0101, st  # homed, in position, no fault
        assert st[7] == 0
        angles = values(mbpoll(port, "-r", "0", "-c", "3", "-t", "3:float", "-B", host))
        assert angles[0] == pytest.approx(120.5, abs=0.01)
        assert angles[2] == pytest.approx(60.0, abs=0.01)
        assert angles[4] == pytest.approx(270.0, abs=0.01)
        hb1 = values(mbpoll(port, "-r", "8", "-t", "3", host))[8]
        time.sleep(0.35)
        hb2 = values(mbpoll(port, "-r", "8", "-t", "3", host))[8]
        assert hb2 - hb1 >= 2                     # +1 every 100 ms
        # a target out of range faults with code 1
        mbpoll(port, "-r", "2", "-t", "4:float", "-B", host, "190")
        mbpoll(port, "-r", "10", "-t", "4", host, "1")
        st = values(mbpoll(port, "-r", "6", "-c", "2", "-t", "3", host))
        assert int(st[6]) & 0b1000 and st[7] == 1
    finally:
        stop_sim(proc)


def test_sim_probe_emits_the_truth_files_model(tmp_path: Path):
    K = np.diag([1.01, 0.99, 1.0])
    truth = {"schema": "magbench.probe-truth", "version": 1,
             "magnetometer": {"matrix": K.tolist(), "offset": [100.0, -200.0, 50.0]},
             "accelerometer": {"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.1]},
             "noise": {"mag_nt": 0.0, "acc_ms2": 0.0},
             "drift": {"temp0_c": 20.0, "ramp_c_per_s": 2.0},
             "field": {"total_nt": 48000.0, "dip_deg": 60.0}}
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(truth))
    proc, info = start_sim("--unit-truth", str(path), "--seed", "3")
    try:
        prof = load_probe_profile(reference_profile("probe-ascii"))
        with Probe(prof, port=info["probe"]) as probe:
            probe.start()
            got = probe.collect(n=40)
            s = got[-1]
    finally:
        stop_sim(proc)
    # the temperature ramps at 2 degC/s on the probe's clock (0.01 degC resolution)
    slope = (got[-1].temp_c - got[0].temp_c) / ((got[-1].t_ms - got[0].t_ms) / 1000.0)
    assert slope == pytest.approx(2.0, abs=0.1)
    # table at its power-up attitude; the field magnitude after undoing K, o is T
    v = np.linalg.solve(K, np.array(s.mag) - [100.0, -200.0, 50.0])
    assert np.linalg.norm(v) == pytest.approx(48000.0, abs=0.5)
    assert np.linalg.norm(np.array(s.acc) - [0, 0, 0.1]) == pytest.approx(9.80665, abs=1e-4)


@pytest.mark.parametrize("content, message", [
    ("{", "line 1: not JSON"),
    ('{"schema": "magbench.probe-truth", "version": 1}', "missing or bad field"),
    (json.dumps({"schema": "magbench.probe-truth", "version": 1,
                 "magnetometer": {"matrix": np.eye(3).tolist(), "offset": [0, 0, 0]},
                 "accelerometer": {"matrix": np.eye(3).tolist(), "offset": [0, 0, 0]},
                 "noise": {"mag_nt": "loud"}}), "noise.mag_nt: expected a number"),
])
def test_bad_truth_file_is_one_line_exit_2(tmp_path: Path, content: str, message: str):
    path = tmp_path / "t.json"
    path.write_text(content)
    out = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--unit-truth", str(path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert out.returncode == 2
    assert out.stderr.startswith(f"magbench: error: {path}")
    assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_bad_profile_is_one_line_exit_2(tmp_path: Path):
    text = reference_profile("turntable-tcp").read_text().replace("retries = 1", "retries = -3")
    path = tmp_path / "tt.toml"
    path.write_text(text)
    out = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--turntable-profile",
                          str(path)], cwd=ROOT, capture_output=True, text=True, timeout=20)
    assert out.returncode == 2
    line = 1 + next(i for i, t in enumerate(text.splitlines()) if t.startswith("retries = -3"))
    assert out.stderr.strip() == (f"magbench: error: {path}: line {line}: timing.retries: "
                                  "expected an integer 0..10, got -3")


def test_sim_over_rtu_prints_a_pty_the_rtu_driver_can_use():
    import dataclasses

    from drivers.profiles import load_turntable_profile
    from drivers.turntable import Turntable

    proc, info = start_sim("--transport", "rtu", "--speed-scale", "20")
    try:
        assert info["modbus"].startswith("/dev/pts/")
        prof = dataclasses.replace(load_turntable_profile(reference_profile("turntable-rtu")),
                                   serial_port=info["modbus"])
        with Turntable(prof) as t:
            t.home()
            att = t.move_to(45.0, 30.0, 0.0)
        assert att.theta_deg == pytest.approx(30.0, abs=0.01)
    finally:
        stop_sim(proc)


def test_serial_option_is_what_the_probe_reports():
    proc, info = start_sim("--serial", "SN-20431.B")
    try:
        prof = load_probe_profile(reference_profile("probe-ascii"))
        with Probe(prof, port=info["probe"]) as probe:
            ident = probe.identify()
    finally:
        stop_sim(proc)
    assert ident.serial == "SN-20431.B"
    assert info["serial"] == "SN-20431.B"  # and the start-up lines say so


def _sim_error(*args: str, cwd: Path = ROOT) -> str:
    """stderr of a `magbench sim` that must refuse its options: one line, exit 2."""
    out = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--port", "0", *args],
                         cwd=cwd, capture_output=True, text=True, timeout=20)
    assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, \
        out.stderr
    assert out.stdout == ""  # refused before anything listens
    return out.stderr.strip()


@pytest.mark.parametrize("serial", ["", "SN\n1", "SN,1", "S" * 65])
def test_bad_serial_is_one_line_exit_2(serial: str):
    err = _sim_error("--serial", serial)
    assert err.startswith(f"magbench: error: --serial: {serial!r} is not an identifier")
    assert RULE in err


@pytest.mark.parametrize("serial", [
    "", "SN 1", "SN\n1", "SN\r", "SN\tX", "SN,1", "SN*1", "$SN", "é-1", "S" * 65, "\x00",
    "\x1b[31m", "SN\u2028", "SN/1", "-SN"])
def test_serial_rule_refuses_what_a_probe_reply_or_a_file_cannot_carry(serial: str):
    with pytest.raises(IdentifierError, match=r"^--serial: .* is not an identifier"):
        check_serial(serial)


@given(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._+~-]{0,63}", fullmatch=True))
def test_serial_rule_accepts_every_identifier(serial: str):
    assert check_serial(serial) == serial


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "-1"])
def test_speed_scale_out_of_range_is_one_line_exit_2(value: str):
    err = _sim_error(f"--speed-scale={value}")  # "=": argparse reads "-inf" as an option
    assert err.startswith("magbench: error: --speed-scale: expected a number > 0 and <= 1000")


@pytest.mark.parametrize("value", [float("inf"), float("nan"), 0.0, -1.0, 1e308, 1000.5])
def test_speed_scale_rule(value: float):
    with pytest.raises(UserError, match=r"^--speed-scale: expected a number > 0 and <= 1000"):
        check_speed_scale(value)
    assert check_speed_scale(1000.0) == 1000.0 and check_speed_scale(1e-3) == 1e-3


def test_negative_seed_is_one_line_exit_2():
    assert _sim_error("--seed", "-1") == "magbench: error: --seed: expected an integer >= 0, got -1"


def _truth(**extra: object) -> dict[str, object]:
    return {"schema": "magbench.probe-truth", "version": 1,
            "magnetometer": {"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0]},
            "accelerometer": {"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0]},
            **extra}


NAN_MATRIX = {"matrix": [[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]], "offset": [0, 0, 0]}


@pytest.mark.parametrize("doc, field", [
    (_truth(magnetometer=NAN_MATRIX), "magnetometer.matrix"),
    (_truth(noise={"acc_ms2": float("inf")}), "noise.acc_ms2"),
    (_truth(alpha0_deg=float("nan")), "alpha0_deg"),
])
def test_non_finite_truth_file_is_one_line_exit_2(tmp_path: Path, doc: dict[str, object],
                                                  field: str):
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(doc))  # json writes NaN / Infinity, which Python reads back
    err = _sim_error("--unit-truth", str(path))
    assert err.startswith(f"magbench: error: {path}: ") and field in err, err


@pytest.mark.parametrize("doc, field", [
    (_truth(magnetometer=NAN_MATRIX), "magnetometer.matrix"),
    (_truth(accelerometer={"matrix": np.eye(3).tolist(), "offset": [0, 0, float("inf")]}),
     "accelerometer.offset"),
    (_truth(noise={"mag_nt": float("nan")}), "noise.mag_nt"),
    (_truth(drift={"mag_offset_per_c": [0, float("nan"), 0]}), "drift.mag_offset_per_c"),
    (_truth(field={"total_nt": float("inf")}), "field.total_nt"),
    (_truth(field={"dip_deg": float("nan")}), "field.dip_deg"),
    (_truth(field={"dip_deg": 90.0}), "dip_deg"),
    (_truth(alpha0_deg=float("-inf")), "alpha0_deg"),
])
def test_non_finite_truth_is_refused_naming_file_and_field(tmp_path: Path,
                                                          doc: dict[str, object], field: str):
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(UserError) as err:
        load_truth(path, seed=0)
    assert str(err.value).startswith(f"{path}: ") and field in str(err.value)
    assert "\n" not in str(err.value)
