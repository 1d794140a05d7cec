"""The time base of a ramp's temperature slope (procedures.analysis.probe_clock_times): the
probe's own clock, bridged by the host's gap where that clock went back. A simulated ramp
runs 12 times faster than the host: fitted on host times its 120 s lag came out 12 times
too long and the fit was refused (bench/bench_ramp_run.py, "not fitted")."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from procedures.analysis import probe_clock_times

gaps = st.lists(st.floats(0.0, 50.0), min_size=1, max_size=40)


@given(gaps, st.floats(0.1, 100.0), st.floats(1e3, 2e9), st.integers(0, 10**6))
def test_a_steady_probe_clock_is_used_as_it_ran(steps, scale, host0, seed):
    """However fast the probe's clock runs against the host's, the times step as it did."""
    probe_s = np.concatenate([[0.0], np.cumsum(steps)])
    host = host0 + probe_s / scale
    perm = np.random.default_rng(seed).permutation(probe_s.size)  # any stored order
    t = probe_clock_times(host[perm], 1000.0 * probe_s[perm])
    back = np.empty_like(t)
    back[perm] = t
    np.testing.assert_allclose(np.diff(back), steps, atol=1e-6)
    assert back[0] == host[0]


@given(gaps, gaps, st.floats(1.0, 1e4))
def test_a_probe_clock_that_restarts_is_bridged_by_the_host_gap(first, second, pause):
    """Two run segments, the probe restarted between them (its clock from 0 again): each
    segment keeps its own clock's steps, the gap between them is the host's, and time never
    goes back."""
    a = np.concatenate([[5.0], 5.0 + np.cumsum(first)])
    b = np.concatenate([[0.0], np.cumsum(second)])
    host = np.concatenate([100.0 + a, 100.0 + a[-1] + pause + b])
    t = probe_clock_times(host, 1000.0 * np.concatenate([a, b]))
    assert np.all(np.diff(t) >= 0.0)
    np.testing.assert_allclose(np.diff(t[:a.size]), np.diff(a), atol=1e-6)
    np.testing.assert_allclose(np.diff(t[a.size:]), np.diff(b), atol=1e-6)
    assert abs((t[a.size] - t[a.size - 1]) - pause) < 1e-6
