"""The demo's final step (issue 5): a certificate for a simulated bench session.

`certificate_step(db, session, out_dir)` issues the certificate of a recorded session and
checks it with `verify`; `main` first records one (the quick-12 procedure on the built-in
simulated bench) when the demo has not.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from procedures.certify import check, issue

EXAMPLE_LAB = Path(__file__).resolve().parents[1] / "reports" / "example-lab.toml"


def certificate_step(db: Path, session: int | str, out_dir: Path) -> int:
    """Issue and verify the certificate of `session`; print where its files are."""
    lab = db.parent / "lab.toml"
    if not lab.is_file():  # a demo store has no lab of its own: use the example lab
        shutil.copyfile(EXAMPLE_LAB, lab)
    files = issue(db, session, out_dir)
    print(f"certificate {files.number}: {files.verdict}")
    for p in (files.pdf, files.json, files.header, files.coefficients):
        print(f"  {p}")
    rep = check(files.json, db)
    print(f"magbench verify {files.json.name}: {rep.verdict}")
    return rep.exit_code


def main(out_dir: Path = Path("demo-out")) -> int:
    """Record a quick simulated bench session into out_dir, then certify it."""
    from procedures.api import run_calibration

    db = out_dir / "sessions.sqlite"
    print("magbench demo: quick-12 on the simulated bench (turntable and probe simulators)")
    outcome = run_calibration("quick-12", "SN-DEMO-1", sim=True, db=db, operator="demo",
                              seed=2026)
    print(f"session {outcome.session_id}: {outcome.status}, fit revision {outcome.revision}, "
          f"{'PASS' if outcome.passed else 'FAIL'} by the bench's rule")
    return certificate_step(db, outcome.session_id, out_dir / "certificates")


if __name__ == "__main__":
    sys.exit(main())
