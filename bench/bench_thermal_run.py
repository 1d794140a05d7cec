"""A simulated four-plateau thermal run with soaks, end to end through the CLI:
`magbench run --procedure thermal-4 --sim --soak-time-scale X` (plateaus 25, 70, 110 and
150 deg C fitted, 90 held out; 3 attitudes x 4-way reversal plus 2 held out at each fitted
plateau), in a subprocess on a fresh store. Prints the wall time, the simulated bench hours
it stands for, the soak time scale, the entries recorded, the soaks and the fit's verdict.
Target: under 10 minutes of wall time. Timing is printed, never asserted.

The soak time scale is bounded by the probe's line, not by the engine: while soaking the
probe streams 1 frame per simulated second, so at X the reference ASCII probe (115200 baud,
11 520 bytes a second, about 70 bytes a frame) carries X frames a second; past about 160
its line overruns and a command's reply comes late (at 200 the run fails with
ProbeNoReply to the `$CMD,RATE` after a soak). 100 leaves a margin. The attitudes run in
real time (the simulated table at 10 times its reference speeds), so they, not the soaks,
are most of the wall time at 100 (measured: 376 s wall for 3.51 bench hours, of which the
soaks are 3.44 h, about 124 s of wall time).

Usage: python bench/bench_thermal_run.py [soak time scale, default 100]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.simbench import SimOptions  # noqa: E402
from procedures.store import SessionStore  # noqa: E402

PROCEDURE = "thermal-4"
TARGET_S = 600.0


def main() -> int:
    scale = float(sys.argv[1]) if len(sys.argv) > 1 else 100.0
    with tempfile.TemporaryDirectory(prefix="magbench-thermal-run-") as tmp:
        db, log = Path(tmp) / "run.sqlite", Path(tmp) / "events.jsonl"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "run", "--procedure", PROCEDURE, "--unit",
             "SN-THRUN", "--sim", "--soak-time-scale", f"{scale:g}", "--db", str(db),
             "--quiet", "--events", str(log)],
            cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        store = SessionStore(db, create=False)
        plan, done = store.plan(1), store.done(1)
        events = [json.loads(line) for line in log.read_text().splitlines()]
        store.close()
    outcome = [ln for ln in r.stdout.splitlines() if not ln.startswith("simulated:")]
    bench_h = next((ln.split()[1] for ln in r.stdout.splitlines()
                    if ln.startswith("simulated:")), "?")
    soaks = [e for e in events if e["kind"] in ("soaked", "soak_timeout")]
    soak_bench_s = sum(e["soak_s"] for e in soaks)
    print(f"procedure {PROCEDURE}: {len({e.plateau for e in plan})} plateaus, "
          f"{len(plan)} plan entries; simulated table at "
          f"{SimOptions().speed_scale:g}x its reference speeds")
    print(f"soak time scale: {scale:g}x")
    print(f"wall time: {wall:.0f} s ({wall / 60:.1f} min; target {TARGET_S / 60:.0f} min)")
    print(f"simulated bench time: {bench_h} h, of which soaks "
          f"{soak_bench_s / 3600:.2f} h ({len(soaks)} soaks: "
          + ", ".join(f"{e['key']} {e['soak_s'] / 60:.0f} min"
                      + ("" if e["soaked"] else " TIMEOUT") for e in soaks) + ")")
    print(f"entries recorded: {len(done)}/{len(plan)}")
    print(f"exit code {r.returncode}; fit verdict:")
    for line in outcome:
        print(f"  {line}")
    if r.stderr.strip():
        print("stderr: " + r.stderr.strip().splitlines()[-1])
    return 0 if r.returncode in (0, 1) else 2


if __name__ == "__main__":
    sys.exit(main())
