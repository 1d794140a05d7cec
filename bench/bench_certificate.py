"""How long a certificate takes: build the content, render the PDF (typst), verify.

Sessions are recorded into a temporary store the way the tests do (tests/cert_sessions.py:
synthetic probe readings written through SessionStore, fitted by procedures.analysis), 36 fit
attitudes and 12 or 36 held-out ones, 25 readings each. Prints seconds per step and the
PDF render's share of an issue, measured in one run.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from cert_sessions import record_session, write_lab  # noqa: E402

from procedures.certify import check, issue  # noqa: E402


def main() -> int:
    print(f"{'held-out':>8} {'issue s':>8} {'verify s':>9} {'PDF kB':>7} {'JSON kB':>8}")
    for n_verify in (12, 36):
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            write_lab(d)
            sid = record_session(d / "s.sqlite", per_attitude=25, n_verify=n_verify)
            issue(d / "s.sqlite", sid, d / "warm")  # first typst call loads its fonts
            t0 = time.perf_counter()
            files = issue(d / "s.sqlite", sid, d / "out")
            t1 = time.perf_counter()
            issue_s = t1 - t0
            rep = check(files.json, d / "s.sqlite")
            t2 = time.perf_counter()
            assert rep.intact
            cert_text = files.json.read_text()
            print(f"{n_verify:>8} {t1 - t0:>8.3f} {t2 - t1:>9.3f} "
                  f"{files.pdf.stat().st_size / 1e3:>7.1f} {files.json.stat().st_size / 1e3:>8.1f}")
    # The render alone, on the last certificate, against building its content.
    import json

    from reports import pdf

    cert = json.loads(cert_text)
    t0 = time.perf_counter()
    for k in range(3):  # a different number each time: typst caches identical inputs
        cert["certificate"]["number"] = f"TCL-9{k:05d}"
        pdf.render(cert)
    render = (time.perf_counter() - t0) / 3
    print(f"PDF render alone: {render:.3f} s, {render / issue_s:.0%} of one issue")
    return 0


if __name__ == "__main__":
    sys.exit(main())
