"""`make demo`: a simulated calibration run end to end."""

from __future__ import annotations

import sys


def main() -> int:
    print("magbench demo: nothing to run yet (the calibration core lands with issue 2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
