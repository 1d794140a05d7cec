"""A `magbench sim` process for CLI tests, and a bench file pointing at it."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from drivers.profiles import load_turntable_profile, reference_profile
from drivers.turntable import Turntable

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass
class Sim:
    proc: subprocess.Popen[str]
    port: int
    probe: str


@contextlib.contextmanager
def magbench_sim() -> Iterator[Sim]:
    """`magbench sim` on a free port, moving fast enough for a short test and slowly
    enough that a move lasts long enough to be interrupted (a second or more)."""
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--port", "0",
                             "--speed-scale", "3"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    port, probe = 0, ""
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("turntable:"):
            port = int(line.split()[3].rsplit(":", 1)[1])
        elif line.startswith("probe:"):
            probe = line.split()[1]
        elif line.startswith("Ctrl+C"):
            break
    try:
        yield Sim(proc, port, probe)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)


def bench_file(tmp_path: Path, port: int, probe: str,
               turntable_profile: str = "turntable-tcp", dip_deg: float = 65.0) -> Path:
    """A bench file pointing at a running turntable (TCP port) and probe (pty)."""
    path = tmp_path / "bench.toml"
    path.write_text(f"""
[bench]
id = "B-SIG"
lab = "test lab"
[location]
latitude_deg = 55.7
longitude_deg = 37.6
[field]
source = "measured"
total_nt = 50000
dip_deg = {dip_deg}
[turntable]
profile = "{turntable_profile}"
axis_accuracy_deg = 0.01
host = "127.0.0.1"
port = {port}
[probe]
profile = "probe-ascii"
port = "{probe}"
""")
    return path


def table(sim: Sim) -> Turntable:
    """A driver for the simulated table (to ask it, after a CLI run, where it is)."""
    prof = load_turntable_profile(reference_profile("turntable-tcp"))
    return Turntable(dataclasses.replace(prof, port=sim.port))




def events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # the line being written
            break
    return out


def start(cmd: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "app.cli", *cmd], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_mid_move(proc: subprocess.Popen[str], log: Path, recorded_before: int,
                  min_estimate_s: float = 3.0) -> dict:
    """Block until the run has recorded more attitudes than `recorded_before` and has just
    commanded a long move (estimated at the bench's speed, which the simulator runs 3x
    faster: 3 s is about 1 s), so a signal sent now lands mid-move; its `attitude` event."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        ev = [e for e in events(log) if e["kind"] != "reading"]  # readings flow throughout
        n_rec = sum(e["kind"] == "recorded" for e in ev)
        if (n_rec > recorded_before and ev[-1]["kind"] == "attitude"
                and (ev[-1]["estimated_move_s"] or 0.0) >= min_estimate_s):
            return ev[-1]
        time.sleep(0.02)
    raise AssertionError("the run never reached a long move")


def interrupt(proc: subprocess.Popen[str], *sigs: signal.Signals) -> tuple[str, str]:
    for s in sigs:
        proc.send_signal(s)
        time.sleep(0.05)
    out, err = proc.communicate(timeout=60)
    return out, err
