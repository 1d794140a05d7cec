"""How the calibration core writes numbers into the messages a person reads."""

from __future__ import annotations


def fixed(x: float, decimals: int = 2) -> str:
    """``x`` with ``decimals`` decimals and no rounding minus sign: -0.0001 reads "0.00".

    A fitted value that is zero up to rounding comes out a hair below zero on some BLAS
    kernels and not on others; "-0.00" means nothing to a person, and the text must not
    depend on the machine.
    """
    s = f"{x:.{decimals}f}"
    if s.startswith("-") and s.strip("-0.") == "":
        return s[1:]
    return s
