"""The ramp method against plateau-and-soak, end to end on the simulated bench (issue 13).

For one unit serial, `magbench run --sim --procedure thermal-4` and `... thermal-ramp`
(same unit, same --channel-lag, each on its own fresh SQLite store, --quiet --events FILE)
run IN PARALLEL as two subprocesses. Printed per session: the simulated bench hours (the
run's "simulated: X bench hours" line), wall time, exit code, and on each session's held-out
readings (thermal-4: its soaked plateau T090, attitudes A, V1, V2; a ramp: the readings of
its `[ramp] holdout_c` band, on the way up and on the way down, and T090 if it has one):

- the held-out azimuth RMS and max |error| of the session's stored fit (revision 1's result
  JSON; every held-out reading corrected through calibration.correct at the temperature the
  product verifies it at: a band's readings at the sensors' temperature the fit's own lag
  gives, procedures.analysis.held_out_at_sensors; referenced to commanded alpha + the fit's
  alpha0, as calibration.verify does);
- the noise floor: the same readings corrected with the unit's TRUE parameters (`magbench
  export SID --truth T`, ProbeTruth) at the temperature the TRUE lag gives (the channel plus
  the session's simulated channel_lag_s times its slope; a soaked plateau's as read),
  referenced to the true alpha0 (the session's stored sim options), as bench_ramp.floor_errors;
- ratio = held-out azimuth RMS / floor; target (issue 13) <= 1.05, and hours ramp/plateau
  <= 0.5.

For the ramp session also the same figure with the channel lag ignored: the stored
readings refitted through procedures.analysis.prepare_fit (nothing stored) with the
session's procedure text plus `[model] lag = "ignore"`. When the run stored no fit (on
main at 19c8c83 the simulated ramp's fit is refused: the lag search runs on host seconds
while the simulated world runs 12x faster during the ramp, so at the trial lag of 450 host
seconds the sensors' temperature is extrapolated to -88..298 deg C and fit.unidentified
judges the offsets dead), the ramp is also refitted through procedures.analysis.fit_lagged
on the probe's own clock (t_ms: simulated seconds), the lag estimated ("probe clock") and
0 ("clock, lag 0").
Timing is printed, never asserted.

Usage: python bench/bench_ramp_run.py [unit serial, default SN-RAMP1] [channel lag s,
default 120] [--workdir DIR: keep the stores there] [--reuse: analyse DIR's stores of an
earlier run of this script instead of running again]
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_ramp import floor_errors, rms  # noqa: E402

from calibration.azimuth import wrap_pi  # noqa: E402
from calibration.correct import correct  # noqa: E402
from calibration.result import CalibrationResult  # noqa: E402
from calibration.synthetic import ProbeTruth  # noqa: E402
from calibration.thermal_lag import SMOOTH_S, ChannelLag  # noqa: E402
from procedures import field_choice, ramp_holdout  # noqa: E402
from procedures.analysis import (  # noqa: E402
    DEFAULT_FREE,
    fit_lagged,
    held_out_at_sensors,
    model_of,
    prepare_fit,
    readings_and_plateaus,
    reference_of,
    session_acquisition,
)
from procedures.bench import Bench  # noqa: E402
from procedures.procedure import RAMP_KEY  # noqa: E402
from procedures.store import SessionStore  # noqa: E402

PROCEDURES = ("thermal-4", "thermal-ramp")
HELD_KEY = "T090"  # the held-out plateau both procedures share
TARGET_RATIO = 1.05
TARGET_HOURS = 0.5


@dataclass
class Run:
    procedure: str
    rc: int
    wall_s: float
    bench_h: float
    stdout: str


def start(proc: str, unit: str, lag: float, work: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "app.cli", "run", "--procedure", proc, "--unit", unit,
           "--sim", "--channel-lag", f"{lag:g}", "--db", str(work / f"{proc}.sqlite"),
           "--quiet", "--events", str(work / f"{proc}.events.jsonl")]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=open(work / f"{proc}.stdout", "w"),
                            stderr=open(work / f"{proc}.stderr", "w"))


def run_both(unit: str, lag: float, work: Path) -> None:
    """Both runs in parallel; each one's exit code and wall time to PROC.rc."""
    t0 = time.time()
    procs = {p: start(p, unit, lag, work) for p in PROCEDURES}
    pending = dict(procs)
    while pending:
        for p, h in list(pending.items()):
            if h.poll() is not None:
                (work / f"{p}.rc").write_text(f"rc={h.returncode} start={t0} end={time.time()}\n")
                del pending[p]
        time.sleep(1.0)


def load_run(proc: str, work: Path) -> Run:
    fields = dict(kv.split("=") for kv in (work / f"{proc}.rc").read_text().split())
    out = (work / f"{proc}.stdout").read_text()
    hours = next((float(ln.split()[1]) for ln in out.splitlines()
                  if ln.startswith("simulated:")), math.nan)
    return Run(proc, int(fields["rc"]), float(fields["end"]) - float(fields["start"]), hours, out)


class _LagIgnored:
    """A store whose sessions' procedure texts say `[model] lag = "ignore"` (read-only use
    by prepare_fit: the fit of the same stored readings with the channel lag not modelled)."""

    def __init__(self, store: Any) -> None:
        self._store = store

    def session(self, sid: int) -> Any:
        info = self._store.session(sid)
        return replace(info, procedure_text=info.procedure_text + '\n[model]\nlag = "ignore"\n')

    def __getattr__(self, name: str) -> Any:
        return getattr(self._store, name)


def probe_clock_fit(store: Any, lag_s: float | None) -> CalibrationResult:
    """The ramp session's fit as prepare_fit makes it (procedures.analysis.fit_lagged, the
    constant site field, the session's [model]) but in time order of the probe's clock
    (t_ms, the simulated seconds) instead of the host's: with --sim a ramp runs
    simbench.ramp_time_scale (12x at 10 Hz) faster than the host clock, so host seconds
    are not the seconds the lag is stated in (see the report of this bench)."""
    info = store.session(1)
    acq = store.acquisition(1)
    fit_r, fit_p = readings_and_plateaus(store, 1, "fit")
    t = np.array([r.t_ms / 1000.0 for p, _, rs in acq if p.role == "fit" for r in rs])
    fp = field_choice.plan(field_choice.FIXED, None, t, fit_p)
    model = model_of(info.procedure_text, 1)
    opts: dict[str, Any] = dict(free=list(DEFAULT_FREE), robust=None, source="session 1",
                                degrees=model.degrees, t_ref_c=model.t_ref_c)
    result, _ = fit_lagged(fp, fit_r, t, reference_of(Bench.from_dict(info.bench)), lag_s,
                           opts)
    return result


@dataclass
class Held:
    n: int
    temp_c: float
    az_rms: float
    az_max: float
    floor: float
    tau_s: float | None
    stored_max: float | None = None  # the stored plateau verdict's azimuth max |e|
    n_band: int = 0  # of the n, readings of the ramp's held-out band


def held_figures(result: CalibrationResult, r: Any, floor_r: Any, truth: ProbeTruth,
                 alpha0: float) -> Held:
    """The fit's held-out azimuth errors on `r` and the floor's on `floor_r` (the same
    readings, each at the temperature its correction uses)."""
    err = np.degrees(wrap_pi(correct(result, r).azimuth - (r.alpha + result.alpha0)))
    fl = np.degrees(floor_errors(floor_r, floor_r.temp_c, truth, alpha0))
    tm = result.temperature
    tau = None if tm is None or tm.channel_lag is None else tm.channel_lag.tau_s
    return Held(len(r), float(np.mean(r.temp_c)), rms(err), float(np.max(np.abs(err))),
                rms(fl), tau)


def analyse(run: Run, work: Path) -> dict[str, Held]:
    db = work / f"{run.procedure}.sqlite"
    truth_file = work / f"{run.procedure}.truth.json"
    x = subprocess.run([sys.executable, "-m", "app.cli", "export", "1", "--truth",
                        str(truth_file), "--db", str(db)], cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                       text=True)
    if x.returncode != 0:
        raise SystemExit(f"export of {db} failed: {x.stderr.strip()}")
    truth = ProbeTruth.from_json(truth_file.read_text(), str(truth_file))
    store = SessionStore(db, create=False)
    try:
        info = store.session(1)
        alpha0 = float((info.sim or {})["alpha0_deg"])
        plateaus = store.plateaus(1)
        held = {q.idx for q in plateaus if q.key in (HELD_KEY, RAMP_KEY)}
        ver, plat = readings_and_plateaus(store, 1, "verify")
        rows = np.flatnonzero(np.isin(plat, list(held)))
        acq = session_acquisition(store, 1)
        band = ramp_holdout.band_mask(acq, ramp_holdout.ramp_plateau(plateaus), "verify")
        true_lag = float((info.sim or {}).get("channel_lag_s") or 0.0)
        fits: dict[str, CalibrationResult] = {}
        stored = store.fits(1)
        if stored:
            fits["stored fit"] = CalibrationResult.from_json(stored[0].result_json)
        if run.procedure == "thermal-ramp":
            if not stored:
                print(f"{run.procedure}: no stored fit; refitting on the probe's clock")
                fits["probe clock"] = probe_clock_fit(store, None)
                fits["clock, lag 0"] = probe_clock_fit(store, 0.0)
            # the product's own path with the lag ignored (no clock involved at lag 0)
            pending = prepare_fit(_LagIgnored(store), 1, reason="bench: lag ignored")
            fits["lag ignored"] = CalibrationResult.from_json(pending.result_json)
        # a ramp's held-out band is corrected at its sensors' temperature, as the product
        # verifies it: each fit's own lag; the floor at the true lag's (the channel plus
        # the true tau times its slope); a soaked plateau's readings are left as read
        def at(lag: Any) -> Any:
            return held_out_at_sensors(acq, ver, lag, plateaus).subset(rows)

        floor_r = at(ChannelLag(true_lag, 0.0, SMOOTH_S) if true_lag else None)
        out = {name: held_figures(res, at(None if res.temperature is None
                                          else res.temperature.channel_lag),
                                  floor_r, truth, alpha0) for name, res in fits.items()}
        for h in out.values():
            h.n_band = int(band[rows].sum())
        # cross-check: the run's own verdict of the plateau (per attitude's mean reading)
        verdicts = [q for q in (stored[0].summary.get("plateaus", []) if stored else [])
                    if q.get("role") == "verify"]
        maxes = [q.get("checks", {}).get("azimuth", {}).get("max_abs") for q in verdicts]
        az = max((m for m in maxes if m is not None), default=None)
        if "stored fit" in out:
            out["stored fit"].stored_max = None if az is None else float(az)
        return out
    finally:
        store.close()


def main() -> int:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    unit = args[0] if args else "SN-RAMP1"
    lag = float(args[1]) if len(args) > 1 else 120.0
    reuse = "--reuse" in sys.argv
    wd = next((a.split("=", 1)[1] for a in sys.argv if a.startswith("--workdir=")), None)
    with tempfile.TemporaryDirectory(prefix="magbench-ramp-run-") as tmp:
        work = Path(wd or tmp)
        work.mkdir(parents=True, exist_ok=True)
        if not reuse:
            run_both(unit, lag, work)
        runs = {p: load_run(p, work) for p in PROCEDURES}
        print(f"unit {unit}, channel lag {lag:g} s, both runs in parallel; held out: "
              f"plateau {HELD_KEY} (soaked) and a ramp's held-out band, azimuth errors in deg")
        figures: dict[str, dict[str, Held]] = {}
        for p, run in runs.items():
            print(f"{p}: exit code {run.rc}, wall {run.wall_s:.0f} s ({run.wall_s / 60:.1f} min),"
                  f" simulated {run.bench_h:.2f} bench hours")
            for ln in run.stdout.splitlines():
                if not ln.startswith("simulated:"):
                    print(f"    | {ln}")
            err = (work / f"{p}.stderr").read_text().strip()
            if err:
                print(f"    stderr: {err[-300:]}")
            if (work / f"{p}.sqlite").exists():
                figures[p] = analyse(run, work)
        print(f"{'session':>13} {'fit':>12} {'n':>4} {'T mean':>7} {'az RMS':>8} {'max|e|':>8} "
              f"{'floor':>8} {'ratio':>6} {'tau s':>6} {'band':>5} "
              f"{'stored max|e| (att. means)':>27}")
        for p, per in figures.items():
            for name, h in per.items():
                tau = "-" if h.tau_s is None else f"{h.tau_s:.0f}"
                sm = "-" if h.stored_max is None else f"{h.stored_max:.4f}"
                print(f"{p:>13} {name:>12} {h.n:4d} {h.temp_c:7.2f} {h.az_rms:8.4f} "
                      f"{h.az_max:8.4f} {h.floor:8.4f} {h.az_rms / h.floor:6.3f} {tau:>6} "
                      f"{h.n_band:5d} {sm:>27}")
        hp, hr = runs["thermal-4"].bench_h, runs["thermal-ramp"].bench_h
        print(f"bench hours ramp / plateau: {hr:.2f} / {hp:.2f} = {hr / hp:.3f} "
              f"(target <= {TARGET_HOURS}: {'met' if hr / hp <= TARGET_HOURS else 'MISSED'})")
        for name, h in figures.get("thermal-ramp", {}).items():
            ok = h.az_rms / h.floor <= TARGET_RATIO
            print(f"ramp ({name}) held-out az RMS / floor {h.az_rms / h.floor:.3f} (target <= "
                  f"{TARGET_RATIO}: {'met' if ok else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
