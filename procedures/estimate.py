"""How long a procedure takes: one estimate for `magbench procedures` and the engine's ETA."""

from __future__ import annotations

from procedures.bench import Kinematics
from procedures.ordering import optimise, tour_time
from procedures.procedure import Acquisition, Procedure, SettleRule


def per_attitude_s(settle: SettleRule, acquisition: Acquisition) -> float:
    """Seconds at one attitude, not counting the move: dwell, one stability window, the
    acquisition (a settle that never becomes stable takes longer, up to its timeout)."""
    return settle.dwell_s + settle.window / acquisition.rate_hz + acquisition.duration_s()


def estimate_s(proc: Procedure, kin: Kinematics) -> tuple[float, float]:
    """(total seconds, move seconds) of a procedure in its run order from (0, 0, 0)."""
    pts = [a.angles for a in proc.attitudes]
    start = (0.0, 0.0, 0.0)
    if proc.ordering == "optimised":
        pts = [pts[i] for i in optimise(start, pts, kin)]
    moves = tour_time(start, pts, kin)
    return moves + per_attitude_s(proc.settle, proc.acquisition) * len(pts), moves
