"""Recorded sessions with a reference magnetometer, for the issue-12 analysis and
certificate tests: a real SQLite store filled as the run engine fills it (plan, attempts,
raw readings of calibration.synthetic's probe in a varying field), plus the same field
variation as the reference's raw frames (its own axes and clock, with a clock offset and
a line latency), its line status and its identification event."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calibration.azimuth import wrap_pi
from calibration.correct import correct
from calibration.designs import heldout_36, standard_36
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe, random_truth
from procedures.bench import sim_bench
from procedures.reference_setup import ReferenceSetup
from procedures.store import ReadingRow
from procedures.store.rows import ReferenceRow, ReferenceStatusRow
from procedures.store.select import open_store

HOST0 = 1_800_000_000.0  # the run's start on the host clock (2027)
ATTITUDE_S = 8.0  # move + settle + acquire, per attitude: a 48-attitude run takes 6.4 min
READING_S = 0.1  # 10 Hz probe
FRAME_S = 0.5  # 2 Hz reference
REF_AXES = ("east", "north", "up")
REF_EVENT = {"model": "FGM-3D", "serial": "RM-4711", "firmware": "1.7.2",
             "port": "/dev/ttyREF0", "axes": list(REF_AXES), "optional": False}


@dataclass(frozen=True)
class Variation:
    """A storm ramp of `ramp_nt` over the run along a mostly horizontal direction, plus a
    `step_nt` step from `step_at_s` for `step_s` seconds (run time, s: 0 at the first
    reading, where the bench's stated field holds)."""

    ramp_nt: float = 200.0
    span_s: float = 400.0
    step_nt: float = 30.0
    step_at_s: float = 8.0 * 40 + 0.42  # during the readings of attitude 40 (held out)
    step_s: float = 40.0
    seed: int = 5

    def __call__(self, t: np.ndarray) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        d = rng.standard_normal(3)
        d[2] *= 0.3
        d /= np.linalg.norm(d)
        s = rng.standard_normal(3)
        s /= np.linalg.norm(s)
        t = np.asarray(t, float).reshape(-1)
        out = (np.clip(t, 0.0, None) / self.span_s)[:, None] * (self.ramp_nt * d)
        on = (t >= self.step_at_s) & (t < self.step_at_s + self.step_s)
        return np.asarray(out + on[:, None] * (self.step_nt * s))


@dataclass(frozen=True)
class Recorded:
    """A recorded session and what the test knows of its truth."""

    session_id: int
    truth: ProbeTruth
    alpha0_deg: float
    reference: FieldReference


def record(db: Path | str, *, seed: int = 3, per_attitude: int = 10, mag_noise_nt: float = 5.0,
           variation: Variation | None = Variation(), frames: bool = True,
           clock_offset_s: float = 3.2, gap_s: tuple[float, float] | None = None,
           status: bool = True) -> Recorded:
    """Record a 36 + 12 attitude session in a varying field (none: a constant one), with
    the reference's frames (unless `frames` False; `gap_s`: run times with none), and fit
    it once (the run's fit revision)."""
    from procedures.analysis import analyse

    rng = np.random.default_rng(seed)
    bench = sim_bench()
    if frames:
        bench = replace(bench, reference=ReferenceSetup("refmag", axes=REF_AXES))
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    truth = random_truth(rng)
    alpha0 = 3.0
    probe = SyntheticProbe(truth, Noise(mag_nt=mag_noise_nt, acc_ms2=0.002, temp_c=0.05),
                           rng=rng, reference=ref, alpha0_deg=alpha0,
                           variation=None if variation is None else
                           (lambda t: variation(np.asarray(t) - HOST0)))
    plan = [(f"fit-{i}", "fit", *map(float, row)) for i, row in enumerate(standard_36())]
    plan += [(f"verify-{i}", "verify", *map(float, row))
             for i, row in enumerate(heldout_36()[:12])]
    store = open_store(db)
    try:
        sid = store.create_session(
            operator="A. Operator", unit_serial="SN-REF-1", probe_model="MB-SIM-1",
            probe_serial="SN-REF-1", probe_firmware="2.4.1", bench_id=bench.id,
            bench=bench.to_dict(), procedure_name="standard-36 + 12 held out",
            procedure_text="# test procedure\n" + json.dumps(plan), plan=plan,
            simulated=True, sim={"seed": seed}, software_version="0.1.0")
        store.add_event(sid, "start", {})
        if frames:
            store.add_event(sid, "reference", dict(REF_EVENT))
        for idx, (_key, _role, a, th, p) in enumerate(plan):
            att = store.start_attempt(sid, idx)
            rows = []
            t0 = HOST0 + idx * ATTITUDE_S  # then the turntable moves and settles
            for k in range(per_attitude):
                t = t0 + k * READING_S
                mag, acc, temp = probe.sample(a, th, p, t=t)
                rows.append(("acquire", ReadingRow(t, idx * 100 + k, int(t * 1000),
                                                    tuple(map(float, mag)),  # type: ignore[arg-type]
                                                    tuple(map(float, acc)),  # type: ignore[arg-type]
                                                    float(temp))))
            ids = store.add_readings(att, rows)
            store.finish_attempt(att, (a, th, p), {"stable": True}, ids[0], ids[-1])
        end = HOST0 + len(plan) * ATTITUDE_S
        if frames:
            setup = bench.reference
            assert setup is not None
            host = np.arange(HOST0 - 2.0, end + 2.0, FRAME_S)
            if gap_s is not None:
                host = host[(host - HOST0 < gap_s[0]) | (host - HOST0 > gap_s[1])]
            site = ref.field_vector(np.radians(ref.dip_deg))
            ned = site + (np.zeros((host.size, 3)) if variation is None
                          else variation(host - HOST0))
            ned = ned + rng.normal(0.0, 0.1, ned.shape)  # the reference's own noise
            own = ned @ setup.to_ned()  # NED -> its axes
            latency = 0.003 + 0.02 * rng.random(host.size)
            stamps = np.round((host - clock_offset_s) * 1000.0).astype(np.int64)
            store.add_reference_samples(sid, [
                ReferenceRow(float(h + lt), k, int(s), (float(v[0]), float(v[1]), float(v[2])),
                             21.5)
                for k, (h, lt, s, v) in enumerate(zip(host, latency, stamps, own, strict=True))])
            if status:
                store.add_reference_status(sid, ReferenceStatusRow(
                    end, clock_offset_s + 0.003, 0.01, int(host.size), 0, 0, 0, 0, 0, 0))
        store.add_event(sid, "stop", {"status": "complete"})
        analyse(store, sid)
    finally:
        store.close()
    return Recorded(sid, truth, alpha0, ref)


def systematic_azimuth_error(res: CalibrationResult, rec: Recorded) -> np.ndarray:
    """The calibration's corrections applied to noise-free held-out readings in the
    constant site field: azimuth minus commanded (+ the fitted alpha0), degrees."""
    clean = SyntheticProbe(rec.truth, Noise(0.0, 0.0, 0.0), rng=np.random.default_rng(0),
                           reference=rec.reference, alpha0_deg=rec.alpha0_deg)
    held = clean.readings(heldout_36(), 1)
    out = correct(res, held)
    return np.degrees(np.asarray(wrap_pi(out.azimuth - (held.alpha + res.alpha0))))
