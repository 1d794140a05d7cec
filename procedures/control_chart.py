"""Shewhart individuals charts and the Western Electric run rules, on plain numbers.

A unit measured again and again (a bench's check standard) should give the same
parameters within their scatter; a chart of its values over time with the mean and the
1, 2 and 3 sigma limits shows when the bench (or the unit) has changed. Sigma is estimated
from the average moving range of consecutive values divided by d2 = 1.128 (the
individuals chart, which is robust to a slow drift, unlike the plain standard deviation).

A point is flagged by a rule when it ends a run of points that breaks it, and itself lies
in the rule's zone (so a point back inside the limits is never flagged):

    "1"  the point is beyond 3 sigma
    "2"  2 of the last 3 points beyond 2 sigma on the point's side
    "3"  4 of the last 5 points beyond 1 sigma on the point's side
    "4"  the last 8 points all on the point's side of the mean

"Beyond" is strictly beyond; a point on the centre line is on neither side. Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

#: d2 for moving ranges of two points: E[|x1 - x2|] = d2 sigma for normal x
D2 = 1.128
#: fewer points than this and the limits mean nothing (4 moving ranges)
MIN_POINTS = 5
#: the rules in the order they are checked, with what each says (for legends and docs)
RULES: dict[str, str] = {
    "1": "beyond 3 sigma",
    "2": "2 of 3 beyond 2 sigma, same side",
    "3": "4 of 5 beyond 1 sigma, same side",
    "4": "8 in a row on one side",
}
# rule -> (window, how many in it, zone in sigma; 0: on that side of the mean)
_WINDOWS: dict[str, tuple[int, int, float]] = {
    "1": (1, 1, 3.0), "2": (3, 2, 2.0), "3": (5, 4, 1.0), "4": (8, 8, 0.0)}


class TooFewPoints(ValueError):
    """Fewer values than MIN_POINTS (the caller words it for its user)."""


@dataclass(frozen=True)
class Limits:
    """Centre line and sigma of an individuals chart; `line(k)` is mean + k sigma."""

    mean: float
    sigma: float

    def line(self, k: float) -> float:
        """The k-sigma line (k negative: below the mean)."""
        return self.mean + k * self.sigma


@dataclass(frozen=True)
class Chart:
    """An individuals chart of a series: its limits and each point's broken rules."""

    values: tuple[float, ...]
    limits: Limits
    flags: tuple[frozenset[str], ...]

    @property
    def out_of_control(self) -> list[int]:
        """Indices of flagged points."""
        return [i for i, f in enumerate(self.flags) if f]


def limits(values: Sequence[float]) -> Limits:
    """Mean and sigma = average moving range / D2 (TooFewPoints below MIN_POINTS)."""
    x = [float(v) for v in values]
    if len(x) < MIN_POINTS:
        raise TooFewPoints(f"{len(x)} point(s); a control chart needs at least {MIN_POINTS}")
    if not all(math.isfinite(v) for v in x):
        raise ValueError("a control chart needs finite values")
    mr = [abs(b - a) for a, b in zip(x, x[1:], strict=False)]
    return Limits(math.fsum(x) / len(x), math.fsum(mr) / len(mr) / D2)


def _side(v: float, lim: Limits, k: float) -> int:
    """+1 beyond mean + k sigma, -1 beyond mean - k sigma, else 0 (k = 0: which side)."""
    d = v - lim.mean
    if d > k * lim.sigma:
        return 1
    if d < -k * lim.sigma:
        return -1
    return 0


def run_rules(values: Sequence[float], lim: Limits) -> tuple[frozenset[str], ...]:
    """The rules each point breaks under `lim` (none at all when sigma is 0: every
    value the same, nothing to judge)."""
    x = [float(v) for v in values]
    if not lim.sigma > 0:
        return tuple(frozenset() for _ in x)
    out: list[frozenset[str]] = []
    for i, v in enumerate(x):
        broken = set()
        for rule, (window, need, zone) in _WINDOWS.items():
            side = _side(v, lim, zone)
            if side == 0 or i + 1 < window:
                continue
            run = x[i + 1 - window:i + 1]
            if sum(1 for w in run if _side(w, lim, zone) == side) >= need:
                broken.add(rule)
        out.append(frozenset(broken))
    return tuple(out)


def chart(values: Sequence[float]) -> Chart:
    """The individuals chart of `values` with limits from the values themselves."""
    lim = limits(values)
    return Chart(tuple(float(v) for v in values), lim, run_rules(values, lim))
