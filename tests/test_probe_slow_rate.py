"""A probe streaming at 1 Hz (as the engine sets it while soaking, on a real bench in real
time) is not silent between its frames; a probe that stops at that rate still is."""

from __future__ import annotations

import time

import pytest

from drivers.errors import ProbeSilent
from drivers.probe import Probe
from drivers.sim import start_simulated_bench


def test_one_hz_stream_is_not_silent_between_frames_and_silence_is_still_caught():
    with start_simulated_bench() as bench:
        probe = Probe(bench.probe_profile).open()
        try:
            probe.set_rate(1)
            probe.start()
            got = probe.collect(duration=3.5)  # frames 1 s apart, the profile says 0.5 s
            assert 2 <= len(got) <= 5, len(got)
            bench.probe.inject("silence")
            t0 = time.monotonic()
            with pytest.raises(ProbeSilent):
                probe.collect(duration=10.0)
            assert time.monotonic() - t0 < 6.0  # two frame periods and a margin
        finally:
            probe.close()
