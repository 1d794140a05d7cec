"""The probe driver against the probe simulator over a real pty: samples, counters and
every fault (each its own exception, within twice the profile's timeout, no sample lost)."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import pytest

from drivers.errors import ProbeDisconnected, ProbeNak, ProbeNoReply, ProbeSilent
from drivers.guard import stop_on_fault
from drivers.probe import Probe
from drivers.profiles import load_probe_profile, reference_profile
from drivers.sim import TurntableSimConfig, start_simulated_bench
from drivers.turntable import Turntable


@pytest.fixture(params=["probe-ascii", "probe-binary"])
def bench(request):
    # The simulator paces the line at the profile's baud rate; 921600 carries 500 Hz.
    prof = dataclasses.replace(load_probe_profile(reference_profile(request.param)),
                               baud=921600)
    b = start_simulated_bench(probe_profile=prof, config=TurntableSimConfig(speed_scale=20.0))
    yield b
    b.stop()


@pytest.fixture
def probe(bench):
    p = Probe(bench.probe_profile).open()
    yield p
    p.close()


def test_identify_and_stream_at_the_turntables_attitude(bench, probe):
    assert probe.identify().model == "MB-3"
    with Turntable(bench.turntable_profile) as t:
        t.home()
        t.move_to(90.0, 90.0, 0.0)
        probe.set_rate(200)
        probe.start()
        samples = probe.collect(n=40)
    # ideal source, T = 50000 nT, dip 65 deg; at alpha=90, theta=90, phi=0 the case frame
    # sees gravity along -X3 and the field's horizontal part along -Y3.
    s = samples[-1]
    assert math.hypot(*s.mag) == pytest.approx(50000.0, abs=0.5)
    assert s.acc[0] == pytest.approx(-9.80665, abs=1e-3)
    assert s.mag[1] == pytest.approx(-50000.0 * math.cos(math.radians(65)), abs=20)
    seqs = [x.seq for x in samples]
    assert seqs == list(range(seqs[0], seqs[0] + 40))
    assert probe.stats.lost_frames == 0 and probe.stats.checksum_errors == 0
    rate = (samples[-1].t_ms - samples[0].t_ms) / 39
    assert rate == pytest.approx(5.0, abs=1)   # 200 Hz: 5 ms per frame on the probe clock


def test_bad_checksums_are_counted_and_skipped(bench, probe):
    probe.set_rate(500)
    bench.probe.inject("bad_checksum", 0.2)
    probe.start()
    got = probe.collect(n=300)
    bench.probe.clear("bad_checksum")
    probe.collect(n=20)
    probe.stop()        # the ACK comes after every frame sent: the counts are final
    assert bench.probe.frames_corrupted > 20
    assert probe.stats.checksum_errors == bench.probe.frames_corrupted
    assert probe.stats.lost_frames == bench.probe.frames_corrupted   # each is a seq gap
    assert all(math.hypot(*s.mag) == pytest.approx(50000.0, abs=1) for s in got)


def test_garbage_between_frames_resyncs_without_losing_frames(bench, probe):
    probe.set_rate(500)
    bench.probe.inject("garbage", 0.3)
    probe.start()
    got = probe.collect(n=300)
    assert probe.stats.garbage_bytes > 0
    seqs = [s.seq for s in got]
    assert seqs == list(range(seqs[0], seqs[0] + 300))


def test_dropped_frames_are_counted_exactly(bench, probe):
    probe.set_rate(500)
    probe.start()
    probe.collect(n=20)
    bench.probe.inject("drop", 0.1)
    probe.collect(n=300)
    bench.probe.clear("drop")
    probe.collect(n=20)   # a frame after the last drop reveals its gap
    probe.stop()
    assert bench.probe.frames_dropped > 10
    assert probe.stats.lost_frames == bench.probe.frames_dropped
    assert probe.stats.checksum_errors == 0


def _fault_during_collect(bench, probe, fault, exc_type):
    probe.set_rate(200)
    probe.start()
    before = probe.collect(n=50)
    result: dict[str, object] = {}

    def worker() -> None:
        try:
            probe.collect(duration=10)
        except Exception as exc:  # noqa: BLE001 - inspected below
            result["exc"], result["t"] = exc, time.monotonic()

    th = threading.Thread(target=worker)
    th.start()
    time.sleep(0.3)
    received = probe.stats.frames
    t0 = time.monotonic()
    bench.probe.inject(fault)
    th.join(timeout=10)
    exc = result.get("exc")
    assert isinstance(exc, exc_type), result
    assert float(result["t"]) - t0 <= 2 * bench.probe_profile.silence_timeout_s  # type: ignore[arg-type]
    # nothing already received is dropped: what collect() had is in the exception
    assert probe.stats.frames >= received
    assert len(before) + len(exc.samples) + probe.samples.qsize() == probe.stats.frames
    assert [s.seq for s in exc.samples] == list(range(before[-1].seq + 1,
                                                      before[-1].seq + 1 + len(exc.samples)))
    return exc


def test_silent_probe_raises_and_reconnects(bench, probe):
    exc = _fault_during_collect(bench, probe, "silence", ProbeSilent)
    assert "no data" in str(exc)
    bench.probe.clear("silence")
    more = probe.collect(n=20, timeout=3)
    assert len(more) == 20 and probe.stats.reconnects >= 1


def test_unplugged_probe_raises_and_reconnects_after_replug(bench, probe):
    heard: list[Exception] = []
    probe.fault_callbacks.append(heard.append)
    exc = _fault_during_collect(bench, probe, "unplug", ProbeDisconnected)
    assert heard and heard[0] is exc      # a queue reader hears of it at the same moment
    assert "lost" in str(exc)
    bench.probe.clear("unplug")
    more = probe.collect(n=20, timeout=3)
    assert len(more) == 20 and probe.stats.reconnects >= 1


def test_no_reply_and_nak(bench, probe):
    bench.probe.inject("silence")
    t0 = time.monotonic()
    with pytest.raises(ProbeNoReply, match=r"no reply to \$CMD,ID within 0.5 s"):
        probe.identify()
    assert time.monotonic() - t0 <= 2 * bench.probe_profile.timeout_s
    bench.probe.clear("silence")
    with pytest.raises(ProbeNak, match="rejected: UNKNOWN"):
        probe.command("CMD,SELFDESTRUCT", "ACK")
    with pytest.raises(ProbeNak, match="outside 1..1000"):
        probe.set_rate(5000)


@pytest.mark.parametrize("fault, exc_type", [("unplug", ProbeDisconnected),
                                             ("silence", ProbeSilent)])
def test_probe_fault_during_a_move_stops_the_turntable(bench, probe, fault, exc_type):
    """The guard a run engine uses: a probe fault while the table moves sends stop, the
    error comes within twice the silence timeout, and the samples taken are kept."""
    with Turntable(bench.turntable_profile) as t:
        t.home()
        probe.start()
        with pytest.raises(exc_type) as err, stop_on_fault(t):
            bench.turntable.log.entries.clear()
            t.start_move(180, 100, 180)
            # samples taken before the fault (on a loaded machine 0.2 s may bring none)
            wait_until = time.monotonic() + 10
            while probe.stats.frames < 5 and time.monotonic() < wait_until:
                time.sleep(0.02)
            t0 = time.monotonic()
            bench.probe.inject(fault)
            probe.collect(duration=5)
        assert time.monotonic() - t0 <= 2 * bench.probe_profile.silence_timeout_s
        assert bench.turntable.log.names()[-2:] == ["move", "stop"]
        kept = err.value.samples
        assert kept and len(kept) + probe.samples.qsize() == probe.stats.frames


def test_opening_a_missing_port_is_a_clear_error():
    prof = load_probe_profile(reference_profile("probe-ascii"))
    with pytest.raises(ProbeDisconnected, match="cannot open /nonexistent/tty"):
        Probe(prof, port="/nonexistent/tty").open()


def test_probe_over_a_pyserial_url(tmp_path):
    """Any pyserial URL works as the port: here a probe behind a TCP serial server."""
    import socket

    def xor_frame(body: bytes) -> bytes:
        x = 0
        for b in body:
            x ^= b
        return b"$" + body + b"*" + f"{x:02X}".encode() + b"\r\n"

    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    seen: list[bytes] = []

    def device() -> None:
        conn, _ = srv.accept()
        with conn:
            buf = b""
            while b"\r\n" not in buf:
                buf += conn.recv(100)
            seen.append(buf)
            conn.sendall(xor_frame(b"ACK,START") + xor_frame(b"MAG,9,90,1,2,3,4,5,6,7")
                         + xor_frame(b"MAG,10,100,1,2,3,4,5,6,7"))
            time.sleep(0.5)

    th = threading.Thread(target=device)
    th.start()
    prof = load_probe_profile(reference_profile("probe-ascii"))
    with Probe(prof, port=f"socket://127.0.0.1:{port}") as probe:
        probe.start()
        got = probe.collect(n=2)
    th.join()
    srv.close()
    assert seen == [xor_frame(b"CMD,START")]
    assert [s.seq for s in got] == [9, 10] and got[1].mag == (1.0, 2.0, 3.0)


def test_world_faster_than_real_time_speeds_up_the_probe_clock():
    prof = dataclasses.replace(load_probe_profile(reference_profile("probe-ascii")),
                               baud=921600)   # 400 frames per real second need the line
    with start_simulated_bench(time_scale=4.0, probe_profile=prof) as b, \
            Probe(b.probe_profile) as probe:
        probe.start()
        got = probe.collect(n=200)
    host = got[-1].host_time - got[0].host_time
    probe_s = (got[-1].t_ms - got[0].t_ms) / 1000.0
    assert probe_s == pytest.approx(199 / 100)           # 100 Hz on the probe's clock
    assert probe_s / host == pytest.approx(4.0, rel=0.25)


KILLED_CLIENT = """
import sys, time
from drivers.probe import Probe
from drivers.profiles import load_probe_profile, reference_profile
p = Probe(load_probe_profile(reference_profile("probe-ascii")), sys.argv[1]).open()
p.set_rate(500)   # more than 115200 baud carries: the probe's send buffer fills
p.start()
print("streaming", flush=True)
time.sleep(60)
"""


def test_identify_after_a_client_was_killed_mid_stream():
    """A client killed while streaming (no STOP sent) leaves the probe streaming with its
    send buffer full of frames; the next client's first command must still get through."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    with start_simulated_bench() as b:   # the reference 115200 baud line
        killed = subprocess.Popen([sys.executable, "-c", KILLED_CLIENT, b.probe_path],
                                  cwd=root, stdout=subprocess.PIPE, text=True)
        try:
            assert killed.stdout is not None and killed.stdout.readline() == "streaming\n"
            time.sleep(0.5)
        finally:
            killed.send_signal(signal.SIGKILL)
            killed.wait(timeout=10)
        with Probe(b.probe_profile) as probe:
            assert probe.identify().serial == "SIM0001"
            probe.set_rate(100)
            probe.start()
            got = probe.collect(n=20)
            probe.stop()
    assert len(got) == 20
