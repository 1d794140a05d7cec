"""Calibrate while the temperature ramps (issue 13): bench hours and held-out accuracy of
the plateau-and-soak procedure and of a continuous ramp, side by side on the same probes.

Each probe: `random_thermal_truth` (issue 10's set-up, bench/bench_thermal_common.py:
10 nT, 0.002 m/s^2, 0.05 deg C noise, the dip told 0.3 deg off); its temperature channel
lags the sensors' true temperature by a first-order ``CHANNEL_LAG_S`` (drawn per probe).

- Plateau-and-soak: plateaus 25/60/110/150 deg C, `standard_36` x 50 readings per plateau
  (bench_thermal_common.plateau); bench time from procedures.estimate (soaks at the
  chamber's ramp rate and the probe's 600 s core lag, moves by `Kinematics`, 50 readings at
  50 Hz per attitude).
- Ramp: the chamber's setpoint 25 -> 150 deg C at ``RAMP_C_PER_MIN``, held ``HOLD_MIN``,
  down to ``DOWN_TO_C``; the air follows with 120 s, the probe's core with 600 s (as
  drivers/sim/chamber_sim.py). Meanwhile the turntable tumbles through `standard_36`
  over and over (move, 0.3 s dwell, 10-reading window, ``PER_VISIT`` readings at 50 Hz).
  Bench time: the chamber's schedule. Fitted by `calibration.thermal_lag.fit_with_lag`
  (the lag estimated) and with the lag ignored (tau 0).

Both judged on the same held-out readings: `heldout_36` x 50 at soaked plateaus 85 and
130 deg C, azimuth RMS / the noise floor (the same readings corrected with the TRUE
parameters at the sensors' true temperature, referenced to the true alpha0).
Targets: ramp (lag modelled) worst ratio <= 1.05, hours ratio <= 0.5.

Usage: python bench/bench_ramp.py [probes, default 10] [ramp deg C/min, default 2]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_thermal_common import (  # noqa: E402
    ACC_NOISE,
    FITTED_C,
    HELD_C,
    MAG_NOISE_NT,
    TEMP_NOISE_C,
    TRUE_FIELD,
    plateau,
)

from calibration.azimuth import azimuth, wrap_pi, zenith_toolface  # noqa: E402
from calibration.correct import correct  # noqa: E402
from calibration.designs import heldout_36, standard_36  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.readings import Readings, concatenate  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe, random_thermal_truth  # noqa: E402
from calibration.thermal_lag import fit_with_lag, lagged  # noqa: E402
from procedures.bench import DEFAULT_PROBE_LAG_S, Kinematics  # noqa: E402
from procedures.estimate import per_attitude_s, soaks_s  # noqa: E402
from procedures.ordering import move_time, optimise, tour_time  # noqa: E402
from procedures.procedure import Acquisition, Plateau, SettleRule, SoakRule  # noqa: E402

ROOM_C, TOP_C = 25.0, 150.0
HOLD_MIN = 10.0
DOWN_TO_C = 100.0
AIR_TAU_S = 120.0  # drivers/sim/chamber_sim.py ChamberSimConfig
PROBE_TAU_S = DEFAULT_PROBE_LAG_S
CHANNEL_LAG_S = (60.0, 300.0)  # uniform per probe
MAX_LAG_S = 600.0  # the search's range
PER_PLATEAU = 50  # readings per attitude on a plateau (bench_thermal_accuracy)
PER_VISIT = 5  # readings per attitude visit during the ramp
RATE_HZ = 50.0
SETTLE = SettleRule()
KIN = Kinematics()


def plateau_hours(ramp_c_per_min: float) -> float:
    """procedures.estimate's model of the plateau-and-soak procedure (fitted plateaus)."""
    plateaus = [Plateau(f"p{t:.0f}", t, "fit", (), SoakRule()) for t in FITTED_C]
    design = [tuple(map(float, a)) for a in standard_36()]
    start = (0.0, 0.0, 0.0)
    moves = 0.0
    for _ in plateaus:
        pts = [design[i] for i in optimise(start, design, KIN)]
        moves += tour_time(start, pts, KIN)
        start = pts[-1]
    acq = per_attitude_s(SETTLE, Acquisition(RATE_HZ, PER_PLATEAU)) * len(design) * len(plateaus)
    return (soaks_s(plateaus, ramp_c_per_min, PROBE_TAU_S) + moves + acq) / 3600.0


def setpoint(t: np.ndarray, ramp_c_per_min: float) -> tuple[np.ndarray, float]:
    """The chamber's setpoint (deg C) at times t and the schedule's end (s)."""
    up = (TOP_C - ROOM_C) / ramp_c_per_min * 60.0
    hold = up + HOLD_MIN * 60.0
    end = hold + (TOP_C - DOWN_TO_C) / ramp_c_per_min * 60.0
    return np.interp(t, [0.0, up, hold, end], [ROOM_C, TOP_C, TOP_C, DOWN_TO_C]), end


def ramp_visits(ramp_c_per_min: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(attitude per reading (n,3) deg, visit id per reading, time per reading s)."""
    design = [tuple(map(float, a)) for a in standard_36()]
    order = [design[i] for i in optimise((0.0, 0.0, 0.0), design, KIN)]
    _, end = setpoint(np.zeros(1), ramp_c_per_min)
    before = SETTLE.dwell_s + SETTLE.window / RATE_HZ
    att, vis, ts = [], [], []
    here, now, k = (0.0, 0.0, 0.0), 0.0, 0
    while True:
        nxt = order[k % len(order)]
        now += move_time(here, nxt, KIN) + before
        if now + PER_VISIT / RATE_HZ > end:
            break
        ts.append(now + np.arange(PER_VISIT) / RATE_HZ)
        att.append(np.tile(nxt, (PER_VISIT, 1)))
        vis.append(np.full(PER_VISIT, k))
        now += PER_VISIT / RATE_HZ
        here, k = nxt, k + 1
    return np.vstack(att), np.concatenate(vis), np.concatenate(ts)


def ramp_readings(probe: SyntheticProbe, ramp_c_per_min: float) -> tuple[Readings, np.ndarray]:
    """Readings during the ramp and their times: the sensors follow the air, the air the
    setpoint (first-order lags, sampled every 1 s)."""
    att, vis, t = ramp_visits(ramp_c_per_min)
    grid = np.arange(0.0, t[-1] + 1.0, 1.0)
    sp, _ = setpoint(grid, ramp_c_per_min)
    core = lagged(grid, lagged(grid, sp, AIR_TAU_S), PROBE_TAU_S)
    true_c = np.interp(t, grid, core)
    mag, acc, temp = probe.sample_many(att[:, 0], att[:, 1], att[:, 2], t, true_c)
    return Readings.from_degrees(att[:, 0], att[:, 1], att[:, 2], mag, acc, temp,
                                 attitude_id=vis), t


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def floor_errors(r: Readings, true_c: np.ndarray, truth: ProbeTruth, alpha0_deg: float):
    assert r.acc is not None
    Km, om = truth.mag.at(true_c)
    Ka, oa = truth.acc.at(true_c)
    b = np.linalg.solve(Km, (r.mag - om)[:, :, None])[:, :, 0]
    a = np.linalg.solve(Ka, (r.acc - oa)[:, :, None])[:, :, 0]
    th, ph = zenith_toolface(a)
    return wrap_pi(azimuth(b, th, ph) - (r.alpha + np.radians(alpha0_deg)))


def errors(result, r: Readings) -> np.ndarray:
    out = correct(result, r)
    return wrap_pi(out.azimuth - (r.alpha + result.alpha0))


def held_out(probe: SyntheticProbe, rng: np.random.Generator):
    """Soaked held-out plateaus: (readings, the sensors' true temperature) per setpoint."""
    out = {}
    for t in HELD_C:
        n = heldout_36().shape[0] * PER_PLATEAU
        true_c = t + rng.normal(0.0, 0.3) + rng.uniform(-0.2, 0.2) * np.linspace(-1, 1, n)
        out[t] = (probe.readings(heldout_36(), PER_PLATEAU, temp_c=true_c), true_c)
    return out


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    rate = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
    rng = np.random.default_rng(20261216)
    t0 = time.perf_counter()
    ratios: dict[str, list[float]] = {"plateaus": [], "ramp, lag fitted": [],
                                      "ramp, lag ignored": []}
    taus: list[tuple[float, float, float]] = []
    spans: list[tuple[float, float]] = []
    for _ in range(n):
        truth = random_thermal_truth(rng)
        alpha0 = float(rng.uniform(-20.0, 20.0))
        given = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
        lag = float(rng.uniform(*CHANNEL_LAG_S))
        probe = SyntheticProbe(truth, Noise(MAG_NOISE_NT, ACC_NOISE, TEMP_NOISE_C), rng=rng,
                               reference=TRUE_FIELD, alpha0_deg=alpha0, channel_lag_s=lag)
        held = held_out(probe, rng)
        plat = concatenate([plateau(probe, rng, standard_36(), PER_PLATEAU, t) for t in FITTED_C])
        ramp, t = ramp_readings(probe, rate)
        assert ramp.temp_c is not None
        spans.append((float(ramp.temp_c.min()), float(ramp.temp_c.max())))
        fits = {
            "plateaus": fit(plat, given, diagnose=False),
            "ramp, lag fitted": fit_with_lag(ramp, t, fit, given, degrees="auto",
                                             max_lag_s=MAX_LAG_S, diagnose=False)[0],
            "ramp, lag ignored": fit_with_lag(ramp, t, fit, given, degrees="auto", tau_s=0.0,
                                              diagnose=False)[0],
        }
        cl = fits["ramp, lag fitted"].temperature
        assert cl is not None and cl.channel_lag is not None
        taus.append((lag, cl.channel_lag.tau_s, cl.channel_lag.u1_s))
        for name, res in fits.items():
            worst = max(rms(errors(res, r)) / rms(floor_errors(r, c, truth, alpha0))
                        for r, c in held.values())
            ratios[name].append(worst)
    elapsed = time.perf_counter() - t0
    hp, hr = plateau_hours(rate), setpoint(np.zeros(1), rate)[1] / 3600.0
    print(f"{n} probes, chamber ramp {rate:g} deg C/min, channel lag U{CHANNEL_LAG_S} s, "
          f"held out {HELD_C} deg C ({elapsed:.0f} s)")
    print(f"bench hours: plateaus {hp:.2f} h, ramp {hr:.2f} h, ratio {hr / hp:.3f} "
          f"(target <= 0.5: {'met' if hr / hp <= 0.5 else 'MISSED'})")
    lo, hi = min(s[0] for s in spans), min(s[1] for s in spans)
    print(f"ramp: {len(ramp)} readings per probe, probe temperature reported {lo:.1f} to at "
          f"least {hi:.1f} deg C; plateaus: {len(plat)} readings")
    print("held-out azimuth RMS / floor, worst of the two held-out temperatures per probe:")
    print(f"{'method':>20} {'median':>8} {'worst':>8}")
    for name, v in ratios.items():
        a = np.array(v)
        print(f"{name:>20} {np.median(a):8.4f} {a.max():8.4f}")
    ok = max(ratios["ramp, lag fitted"]) <= 1.05
    print(f"target (ramp, lag fitted, worst <= 1.05): {'met' if ok else 'MISSED'}")
    z = np.array([(e - s) / u for s, e, u in taus])
    print("channel lag true / fitted +- 1 sigma (s): "
          + "; ".join(f"{s:.0f} / {e:.1f} +- {u:.1f}" for s, e, u in taus))
    print(f"(fitted - true) / sigma: RMS {rms(z):.2f}, max |.| {np.abs(z).max():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
