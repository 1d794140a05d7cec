"""Probe driver throughput: 1000 frames/s at 921600 baud over a pty for 60 s.

The probe simulator runs in a separate process, so the CPU figures are the driver's own:
the reader thread (from /proc, utime+stime) and the whole driver process (reader thread
plus the consumer draining `probe.samples`). Prints frames/s, frames lost, CPU shares.

    python bench/bench_probe_throughput.py [--seconds 60] [--framing ascii|binary]
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import queue
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.probe import Probe  # noqa: E402
from drivers.profiles import load_probe_profile, reference_profile  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def _simulator(framing: str, baud: int, out: mp.Queue, stop: mp.Event) -> None:  # type: ignore[type-arg]
    from drivers.sim.probe_sim import ProbeSimulator, ideal_source

    prof = dataclasses.replace(load_probe_profile(reference_profile(f"probe-{framing}")),
                               baud=baud)
    with ProbeSimulator(ideal_source(), prof) as sim:
        out.put(sim.path)
        stop.wait()
        out.put((sim.frames_sent, sim.frames_overrun, sim.bytes_sent))


def _thread_cpu(tid: int) -> float:
    fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK   # utime + stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--baud", type=int, default=921600)
    ap.add_argument("--framing", choices=("ascii", "binary"), default="ascii")
    args = ap.parse_args()

    ctx = mp.get_context("spawn")
    out: mp.Queue = ctx.Queue()  # type: ignore[type-arg]
    stop = ctx.Event()
    sim = ctx.Process(target=_simulator, args=(args.framing, args.baud, out, stop))
    sim.start()
    path = out.get(timeout=20)
    prof = dataclasses.replace(load_probe_profile(reference_profile(f"probe-{args.framing}")),
                               baud=args.baud, port=path)
    probe = Probe(prof).open()
    received = 0
    try:
        probe.set_rate(args.rate)
        assert probe._thread is not None and probe._thread.native_id is not None
        tid = probe._thread.native_id
        probe.start()
        probe.collect(n=args.rate // 10)            # warm up: stream is flowing
        stats0 = dataclasses.replace(probe.stats)
        cpu_thread0 = _thread_cpu(tid)
        ru0 = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.monotonic()
        while time.monotonic() - t0 < args.seconds:   # the consumer: drain the queue
            try:
                probe.samples.get(timeout=0.1)
                received += 1
            except queue.Empty:
                pass
            probe.check()
        elapsed = time.monotonic() - t0
        cpu_thread = _thread_cpu(tid) - cpu_thread0
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        st = probe.stats
        probe.stop()
    finally:
        probe.close()
        stop.set()
    sent, overrun, nbytes = out.get(timeout=20)
    sim.join(timeout=10)
    frames = st.frames - stats0.frames
    lost = st.lost_frames - stats0.lost_frames
    bad = st.checksum_errors - stats0.checksum_errors
    cpu_proc = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
    line = nbytes / max(sent, 1) * args.rate * 10 / args.baud
    print(f"probe throughput, {args.framing} frames, {args.rate} Hz requested, "
          f"{args.baud} baud, pty, {elapsed:.1f} s")
    print(f"  frames received      {frames}  ({frames / elapsed:.1f} frames/s)")
    print(f"  frames lost          {lost}  (seq gaps); checksum errors {bad}; "
          f"simulator overruns {overrun}")
    print(f"  line load            {line * 100:.1f} % of {args.baud} baud "
          f"({nbytes / max(sent, 1):.1f} bytes/frame)")
    print(f"  reader thread CPU    {cpu_thread / elapsed * 100:.1f} % of one core")
    print(f"  driver process CPU   {cpu_proc / elapsed * 100:.1f} % of one core "
          f"(reader + consumer)")
    ok = lost == 0 and bad == 0 and frames / elapsed >= 0.99 * args.rate \
        and cpu_proc / elapsed < 0.25
    print(f"  target (0 lost, >= {0.99 * args.rate:.0f} frames/s, < 25 % CPU): "
          f"{'met' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
