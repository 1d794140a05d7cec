"""Order attitudes to shorten the total move time of a run.

A move is trapezoidal on each axis (accelerate, cruise at the speed limit, decelerate;
triangular when short); the three axes move together, so a move takes the longest of
the three. alpha and phi are continuous and take the short way round; theta does not
wrap. The tour starts at the table's current attitude and is open (no return).
Nearest neighbour, then 2-opt; the lower bound is the larger of the minimum spanning
tree and the sum of each attitude's cheapest way in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from procedures.bench import Kinematics

Angles = tuple[float, float, float]


def axis_time(distance_deg: float | np.ndarray, speed: float, accel: float) -> np.ndarray:
    """Trapezoidal move time of one axis over a distance (degrees)."""
    d = np.abs(np.asarray(distance_deg, dtype=float))
    d_ramp = speed * speed / accel  # distance to reach full speed and stop again
    return np.where(d >= d_ramp, d / speed + speed / accel, 2.0 * np.sqrt(d / accel))


def _wrap(d: np.ndarray) -> np.ndarray:
    d = np.abs(d) % 360.0
    return np.minimum(d, 360.0 - d)


def move_time(a: Angles, b: Angles, kin: Kinematics) -> float:
    """Time of one move between two attitudes, all axes at once."""
    return float(move_matrix([a], [b], kin)[0, 0])


def move_matrix(src: Sequence[Angles], dst: Sequence[Angles], kin: Kinematics) -> np.ndarray:
    """Move times from every attitude in `src` to every attitude in `dst` (seconds)."""
    s = np.asarray(src, dtype=float).reshape(-1, 1, 3)
    d = np.asarray(dst, dtype=float).reshape(1, -1, 3)
    diff = d - s
    dist = np.stack([_wrap(diff[..., 0]), np.abs(diff[..., 1]), _wrap(diff[..., 2])], axis=-1)
    t = axis_time(dist, kin.speed_deg_s, kin.accel_deg_s2).max(axis=-1)
    return np.where(dist.max(axis=-1) > 0, t + kin.overhead_s, 0.0)


def tour_time(start: Angles, order: Sequence[Angles], kin: Kinematics) -> float:
    """Total move time visiting `order` from `start`."""
    pts = [start, *order]
    return float(sum(move_time(pts[i], pts[i + 1], kin) for i in range(len(order))))


def optimise(start: Angles, attitudes: Sequence[Angles], kin: Kinematics) -> list[int]:
    """Indices of `attitudes` in a short visiting order from `start`."""
    n = len(attitudes)
    if n <= 1:
        return list(range(n))
    pts = [start, *attitudes]
    cost = move_matrix(pts, pts, kin)  # node 0 is the start
    # nearest neighbour
    left = set(range(1, n + 1))
    path = [0]
    while left:
        here = path[-1]
        nxt = min(left, key=lambda j: (cost[here, j], j))
        path.append(nxt)
        left.remove(nxt)
    # 2-opt on the open path (node 0 fixed first): reverse path[i..j]
    improved = True
    while improved:
        improved = False
        for i in range(1, n):
            for j in range(i + 1, n + 1):
                a, b = path[i - 1], path[i]
                c = path[j]
                d = path[j + 1] if j < n else None
                before = cost[a, b] + (cost[c, d] if d is not None else 0.0)
                after = cost[a, c] + (cost[b, d] if d is not None else 0.0)
                if after < before - 1e-9:
                    path[i : j + 1] = path[i : j + 1][::-1]
                    improved = True
    return [k - 1 for k in path[1:]]


def lower_bound(start: Angles, attitudes: Sequence[Angles], kin: Kinematics) -> float:
    """A lower bound on any visiting order's total move time from `start`."""
    n = len(attitudes)
    if n == 0:
        return 0.0
    pts = [start, *attitudes]
    cost = move_matrix(pts, pts, kin)
    # every attitude is entered exactly once, from the start or another attitude
    c_in = cost.copy()
    np.fill_diagonal(c_in, math.inf)
    incoming = float(c_in[:, 1:].min(axis=0).sum())
    # an open path from the start is a spanning tree: at least the MST (Prim)
    in_tree = np.zeros(n + 1, dtype=bool)
    in_tree[0] = True
    best = cost[0].copy()
    total = 0.0
    for _ in range(n):
        best_masked = np.where(in_tree, math.inf, best)
        k = int(np.argmin(best_masked))
        total += float(best_masked[k])
        in_tree[k] = True
        best = np.minimum(best, cost[k])
    return max(incoming, total)
