"""Must-show: `magbench run --sim` with the standard procedure reaches the noise floor."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from procedures.simcheck import heldout_vs_noise_floor
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_standard_run_heldout_azimuth_within_1_1_of_noise_floor(tmp_path):
    db = tmp_path / "s.sqlite"
    r = subprocess.run([sys.executable, "-m", "app.cli", "run", "--procedure", "standard-36",
                        "--unit", "SN-FLOOR", "--sim", "--db", str(db), "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout + r.stderr
    store = SessionStore(db)
    assert store.summary(1).n_done == 44
    f = heldout_vs_noise_floor(store, 1)
    per_reading = f["per_reading"]["azimuth"]
    per_att = f["per_attitude"]["azimuth"]
    print(f"\nheld-out azimuth RMS ({f['n_attitudes']} attitudes, {f['n_readings']} readings): "
          f"per reading fitted {per_reading['fitted_rms_deg']:.5f} deg, noise floor "
          f"{per_reading['floor_rms_deg']:.5f} deg, ratio {per_reading['ratio']:.3f}; "
          f"per attitude mean fitted {per_att['fitted_rms_deg']:.5f}, floor "
          f"{per_att['floor_rms_deg']:.5f}, ratio {per_att['ratio']:.3f}")
    assert per_reading["ratio"] <= 1.1
