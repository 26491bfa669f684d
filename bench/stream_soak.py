"""Soak: stream the servo quadruped to 12 emulated XL430-W250s over a pty at 100 Hz and report frame
count, lateness percentiles and the CPU of this process while streaming.

The emulated bus runs in a separate process (`python -m poda_hw.sim.bus`), as real servos would be
outside it; the bridge here opens its pty through dynamixel_sdk's own PortHandler. The planned run is
computed before the stream (as `poda walk --rig` does for its pre-flight check), so the CPU quoted is
the stream's: clock, safety, per-bus thread, SDK packets (the port waits in select() for reply bytes,
drivers/sdkbus.py, where the SDK alone would poll in a loop). The emulator's CPU is reported too.

    .venv/bin/python bench/stream_soak.py [--seconds 60] [--rate 100] [--feedback-every 1] [--instant]
                                          [--wire-timing] [--realtime]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import subprocess
import sys
import time

import numpy as np

from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.stream import Stream, StreamOptions
from poda_hw.drivers.registry import load_driver
from poda_hw.locomotion.engine import Engine


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process `pid` so far (Linux /proc; nan elsewhere)."""
    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--feedback-every", type=int, default=1)
    ap.add_argument("--instant", action="store_true", help="emulated servos jump to the goal (a cheaper emulator)")
    ap.add_argument("--wire-timing", action="store_true", help="the emulator holds replies to their wire time")
    ap.add_argument("--realtime", action="store_true",
                    help="the emulator's pty thread and the stream's threads under SCHED_FIFO (where permitted)")
    args = ap.parse_args()
    flags = [f for f, on in (("--instant", args.instant), ("--wire-timing", args.wire_timing),
                             ("--realtime", args.realtime)) if on]
    em = subprocess.Popen([sys.executable, "-m", "poda_hw.sim.bus", "--protocol", "2.0",
                           "--servos", "1-12:XL430-W250"] + flags, stdout=subprocess.PIPE, text=True)
    try:
        pty = em.stdout.readline().strip()
        rig = load_rig("dxl_quadruped")
        t = time.perf_counter()
        engine = Engine(rig.figure, gait="walk", period=2.0, rate_hz=args.rate)
        frames = list(engine.run(args.seconds))
        print(f"planned {len(frames)} frames in {time.perf_counter() - t:.1f} s "
              f"({(time.perf_counter() - t) / len(frames) * 1e3:.2f} ms/frame, engine)")
        drv = load_driver("dynamixel")(dataclasses.replace(rig.buses[0], port=pty))
        with Stream(rig, [drv], StreamOptions(rate_hz=args.rate, soft_start_s=1.0,
                                              feedback_every=args.feedback_every,
                                              realtime_priority=10 if args.realtime else 0)) as s:
            s.open()
            wall, cpu, em_cpu = time.perf_counter(), time.process_time(), _cpu_s(em.pid)
            ru0 = resource.getrusage(resource.RUSAGE_SELF)
            result = s.run(frames)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            em_cpu = _cpu_s(em.pid) - em_cpu
            ru1 = resource.getrusage(resource.RUSAGE_SELF)
        late = result.lateness_s
        print(f"{result.frames} frames sent of {len(frames)} ({result.skipped} skipped), reason {result.reason}")
        print(f"lateness p50 {np.percentile(late, 50) * 1e3:.3f} ms, p99 {np.percentile(late, 99) * 1e3:.3f} ms, "
              f"max {late.max() * 1e3:.3f} ms")
        print(f"CPU while streaming: {cpu / wall * 100:.1f} % of a core ({cpu:.1f} s over {wall:.1f} s; "
              f"user {ru1.ru_utime - ru0.ru_utime:.1f} s, sys {ru1.ru_stime - ru0.ru_stime:.1f} s); "
              f"faults {s.faults.total}")
        print(f"emulator process CPU: {em_cpu / wall * 100:.1f} % of a core")
        print("\n".join(s.summary(result)))
    finally:
        em.terminate()
        em.wait(5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
