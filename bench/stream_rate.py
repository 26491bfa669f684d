"""The stream's highest sustainable rate on the emulated bus with wire timing, against the wire limit, for
the dxl_quadruped rig (12 XL430-W250, Protocol 2.0, 1 Mbps, return delay 0), its present positions read
back every frame by Fast Sync Read (0x8A: one status packet for the 12) and by Sync Read (12 status
packets).

Wire limit: one frame is one sync write of the goals, one read instruction and its reply or replies; at
10 bits a byte the frame needs (write + read + replies) bytes × 10 / baud seconds plus the servos'
return delays (one for Fast Sync Read, one per servo for Sync Read). The byte counts are taken from the
emulator's own capture of one frame's packets (what dynamixel_sdk sends), and checked against the
driver's own estimate (`DynamixelDriver.wire_s`): 74 + 26 + 104 B (490 Hz) with Fast Sync Read, 74 + 26
+ 180 B (357 Hz) with Sync Read.

Measured, for each read: (1) the driver's write_goal + read_present round trip, back to back (no clock);
(2) the bridge's `poda_hw.bridge.stream.Stream`, feedback every frame, on a ladder of rates around the
wire limit (`FRACTIONS` of it): a rate is sustained when every frame is sent (none skipped: by the
stream's overrun rule each left less than a period late) and no fault is counted; the 99th-percentile
lateness is reported with it. The "pty" ladder (the target's) runs `REPEATS` times and its median
sustained rate is the one quoted; (3) on the pty, where a frame's time goes beyond the wire
(`turnaround`: medians of the driver's calls in the stream, `REPEATS` runs). Buses: the `null` driver
(no wire: the stream's own ceiling, its threads real-time as in "pty"; once); "pty": the emulator in its
own process on a pty (as a real adapter), its serving thread and the stream's clock and bus threads
real-time (SCHED_FIFO at `PRIORITY`, so that other processes' load on a shared machine cannot hold a
frame up, as it could not hold up servos on a wire); "pty_normal": the same with ordinary scheduling;
"in_process": the emulator in this process (`EmulatedBus.serial`, sharing the CPU and the GIL with the
stream, the SDK polling it). The emulator puts every packet on one half-duplex line (the read waits for
the sync write's bytes), so its bound is the wire limit; what the host, the pty and the emulator's own
CPU add to each frame's turnaround is what keeps a stream under it (a real USB adapter adds its latency
timer on top).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import statistics
import subprocess
import sys
import time

import numpy as np

from poda_hw.bridge.rig import load_rig
from poda_hw.drivers.dynamixel import DynamixelDriver
from poda_hw.drivers.registry import load_driver
from poda_hw.sim.bus import EmulatedBus

#: the ladder of rates, as fractions of the wire limit (a ladder stops after two rates not sustained)
FRACTIONS = (0.5, 0.7, 0.74, 0.77, 0.8, 0.82, 0.84, 0.86, 0.88, 0.9, 0.92, 0.94, 0.96, 0.98, 1.0, 1.05)
#: how the present positions are read back: Fast Sync Read (the rig's default) and Sync Read
READS = {"fast_sync_read": True, "sync_read": False}
#: the null driver's ladder is taken as fractions of this (its top rung at the engine's 1000 Hz cap)
NULL_CEILING_HZ = 950.0
#: runs of the "pty" ladder (the target's); its median sustained rate is the one quoted
REPEATS = 3
#: SCHED_FIFO priority of the emulator's pty thread and of the stream's clock and bus threads in the
#: "pty" mode ("pty_normal": 0, ordinary scheduling)
PRIORITY = 10
SECONDS_PER_RATE = 1.5
#: the rate (of the wire limit) at which a frame's turnaround is taken apart: slack enough that every
#: frame is alone on the bus
TURNAROUND_FRACTION = 0.6


@dataclasses.dataclass
class _Frame:
    index: int
    t: float
    q: np.ndarray


class _Emulator:
    """The rig's bus emulated with wire timing and instant servos (no motion model: the stream, not the
    emulator's physics, is measured): in this process (`EmulatedBus.serial`) or, with pty=True, in a
    child process serving a pty, opened by the driver like a real adapter (`python -m poda_hw.sim.bus`)."""

    def __init__(self, rig, pty: bool | None, capture: int = 0, priority: int = 0):
        b = rig.buses[0]
        self.child, self.bus = None, None
        if pty is None:                       # no bus at all: the stream's own ceiling
            self.driver = load_driver("null")(b)
        elif pty:
            cmd = [sys.executable, "-m", "poda_hw.sim.bus", "--protocol", b.protocol, "--wire-timing",
                   "--instant", "--baud", str(b.baud)] + (["--realtime"] if priority else [])
            for s in b.servos:
                cmd += ["--servos", f"{s.id}:{s.model.name}"]
            self.child = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
            port = self.child.stdout.readline().strip()
            self.driver = load_driver(b.driver)(dataclasses.replace(b, port=port))
        else:
            self.bus = EmulatedBus(b.protocol, {s.id: s.model.name for s in b.servos}, instant=True,
                                   wire_timing=True, capture=capture, baud=b.baud)
            self.driver = load_driver(b.driver)(b, serial_factory=self.bus.serial)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
        if self.child is not None:
            self.child.terminate()
            self.child.wait(timeout=5)


def with_read(rig, fast: bool):
    """`rig` (one bus) reading its present positions by Fast Sync Read (`fast`) or Sync Read."""
    out = copy.copy(rig)
    out.buses = (dataclasses.replace(rig.buses[0], fast_sync_read=fast),)
    return out


def wire_bytes(rig) -> dict:
    """Bytes on the wire for one frame (goal sync write, present positions' read, its replies), from a
    capture."""
    emu = _Emulator(rig, pty=False, capture=1000)
    em, drv = emu.bus, emu.driver
    drv.open()
    ticks = rig.to_ticks(rig.figure.reference_q)[0]
    n0, r0 = len(em.requests()), len(em.replies())
    drv.write_goal(ticks)
    n1 = len(em.requests())
    drv.read_present()
    req, rep = em.requests(), em.replies()
    drv.close()
    emu.close()
    return {"sync_write": sum(len(p) for p in req[n0:n1]), "read": sum(len(p) for p in req[n1:]),
            "replies": sum(len(p) for p in rep[r0:]), "n_replies": len(rep) - r0}


def wire_limit(rig) -> dict:
    """The frame's wire time and rate from the captured bytes, checked against the driver's estimate."""
    b = rig.buses[0]
    wb = wire_bytes(rig)
    n_delays = wb["n_replies"]  # each reply after its (first) servo's return delay
    frame_s = (wb["sync_write"] + wb["read"] + wb["replies"]) * 10.0 / b.baud + n_delays * b.return_delay_us * 1e-6
    write_s, read_s = DynamixelDriver.wire_s(b)
    if abs(write_s + read_s - frame_s) > 1e-9:
        raise AssertionError(f"the driver's wire estimate {write_s + read_s} s is not the capture's {frame_s} s")
    # the emulator charges every packet on one half-duplex line (sim/bus.py): its bound is the wire's
    return {"servos": len(b.servos), "baud": b.baud, "bytes": wb, "return_delay_us": b.return_delay_us,
            "frame_ms": frame_s * 1e3, "wire_limit_hz": 1.0 / frame_s, "emulator_bound_hz": 1.0 / frame_s}


def round_trip_hz(rig, pty: bool | None, seconds: float = 1.0, priority: int = 0) -> float:
    from poda_hw.bridge.scheduling import realtime, restore_scheduling
    emu = _Emulator(rig, pty, priority=priority)
    try:
        drv = emu.driver
        drv.open()
        drv.configure()  # the rig's return delay (0), as the stream's open() sets it
        ticks = rig.to_ticks(rig.figure.reference_q)[0]
        before = realtime(priority)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            drv.write_goal(ticks)
            drv.read_present()
            n += 1
        rate = n / (time.perf_counter() - t0)
        restore_scheduling(before)
        drv.close()
    finally:  # the emulator's process must not outlive a failed run
        emu.close()
    return rate


class _Timed:
    """The driver's calls in a stream, timed on the thread that makes them: (name, start, end) s."""

    def __init__(self, drv):
        self.log: list[tuple[str, float, float]] = []
        for name in ("prepare_goal", "write_goal", "read_present"):
            setattr(drv, name, self._timed(name, getattr(drv, name)))

    def _timed(self, name, fn):
        def call(*a):
            t0 = time.perf_counter()
            try:
                return fn(*a)
            finally:
                self.log.append((name, t0, time.perf_counter()))
        return call

    def p50_us(self, name: str) -> float:
        return float(np.median([b - a for n, a, b in self.log if n == name])) * 1e6


def turnaround(rig, rate_hz: float, q_frames, seconds: float, priority: int) -> dict:
    """Where a frame's time goes beyond the wire, on the pty at `rate_hz` (with slack, so that every
    frame is measured alone): medians of the driver's calls as the stream makes them — `prepare_goal`
    (the goals' sync write built by the SDK, in the clock thread's slack before the slot), `write_goal`
    at the slot (now only the transmit), and `read_present` less the frame's wire time (the read waits
    for the write's bytes, then its own and the reply's: what is left is the host's SDK work on the
    reply, the driver's, and the pty's and emulator's hand-overs)."""
    from poda_hw.bridge.stream import Stream, StreamOptions
    emu = _Emulator(rig, True, priority=priority)
    try:
        drv = emu.driver
        timed = _Timed(drv)
        n = int(round(rate_hz * seconds))
        frames = [_Frame(k, k / rate_hz, q_frames[k % len(q_frames)]) for k in range(n)]
        options = StreamOptions(rate_hz=rate_hz, soft_start_s=0.1, feedback_every=1, realtime_priority=priority)
        with Stream(rig, [drv], options) as s:
            s.open()
            timed.log.clear()
            s.run(frames)
    finally:
        emu.close()
    write_s, read_s = DynamixelDriver.wire_s(rig.buses[0])
    return {"rate_hz": rate_hz, "prepare_goal_us": timed.p50_us("prepare_goal"),
            "write_goal_us": timed.p50_us("write_goal"), "read_present_us": timed.p50_us("read_present"),
            "wire_us": (write_s + read_s) * 1e6,
            "beyond_wire_us": timed.p50_us("write_goal") + timed.p50_us("read_present") - (write_s + read_s) * 1e6}


def stream_at(rig, rate_hz: float, q_frames: np.ndarray, seconds: float, pty: bool | None,
              priority: int = 0) -> dict:
    from poda_hw.bridge.stream import Stream, StreamOptions
    emu = _Emulator(rig, pty, priority=priority)
    try:
        drv = emu.driver
        n = int(round(rate_hz * seconds))
        frames = [_Frame(k, k / rate_hz, q_frames[k % len(q_frames)]) for k in range(n)]
        options = StreamOptions(rate_hz=rate_hz, soft_start_s=0.1, feedback_every=1, realtime_priority=priority)
        with Stream(rig, [drv], options) as s:
            s.open()
            result = s.run(frames)
            status = s.status()
    finally:
        emu.close()
    late = np.asarray(result.lateness_s)
    p99 = float(np.percentile(late, 99)) if late.size else float("inf")
    ok = result.reason == "end" and result.skipped == 0 and status.faults == 0
    return {"rate_hz": rate_hz, "frames": result.frames, "skipped": result.skipped, "faults": status.faults,
            "p99_late_ms": p99 * 1e3, "reason": result.reason, "sustained": bool(ok)}


def ladder(rig, limit_hz: float, q_frames, seconds: float, pty: bool | None, priority: int, log, label: str) -> dict:
    """The stream at `FRACTIONS` of `limit_hz`, stopping after two rates in a row not sustained once one
    was (a shared machine's load can spoil one low rung), or after four when none was: the steps and
    the highest rate sustained."""
    steps, best = [], 0.0
    for frac in FRACTIONS:
        r = stream_at(rig, float(math.ceil(frac * limit_hz)), q_frames, seconds, pty, priority)  # not below frac
        steps.append(r)
        log(f"  [{label}] stream at {r['rate_hz']:.0f} Hz: {'sustained' if r['sustained'] else 'NOT sustained'} "
            f"(skipped {r['skipped']}, faults {r['faults']}, p99 late {r['p99_late_ms']:.2f} ms)")
        if r["sustained"]:
            best = max(best, r["rate_hz"])
        elif sum(not x["sustained"] for x in steps[-(2 if best else 4):]) == (2 if best else 4):
            break
    return {"stream": steps, "sustained_hz": best}


def run(seconds: float = SECONDS_PER_RATE, repeats: int = REPEATS, log=print) -> dict:
    base = load_rig("dxl_quadruped")
    try:
        import poda_hw.bridge.stream  # noqa: F401
        from poda_hw.locomotion.engine import Engine
        q_frames = np.array([f.q for f in Engine(base.figure, kinematic=True, rate_hz=100).run(2.0)])
    except ImportError:
        q_frames = None
    out: dict = {} if q_frames is not None else {
        "note": "poda_hw.bridge.stream is not there: the driver round trip is the measure"}
    if q_frames is not None:
        null = ladder(base, NULL_CEILING_HZ, q_frames, seconds, None, PRIORITY, log, "null_driver")
        out["null_driver"] = {"round_trip_hz": round_trip_hz(base, None, priority=PRIORITY), **null}
    for read, fast in READS.items():
        rig = with_read(base, fast)
        limit = wire_limit(rig)
        lim_hz = limit["wire_limit_hz"]
        log(f"  {read}: wire limit {lim_hz:.0f} Hz ({limit['bytes']}); the emulator charges the same bytes")
        res: dict = {"limit": limit}
        for mode, pty, priority in (("pty", True, PRIORITY), ("pty_normal", True, 0), ("in_process", False, 0)):
            rt = round_trip_hz(rig, pty, priority=priority)
            log(f"  [{read} {mode}] driver write_goal + read_present back to back: {rt:.0f} Hz")
            m: dict = {"round_trip_hz": rt, "round_trip_of_wire_limit": rt / lim_hz}
            if q_frames is not None:
                runs = [ladder(rig, lim_hz, q_frames, seconds, pty, priority, log, f"{read} {mode}")
                        for _ in range(repeats if mode == "pty" else 1)]
                best = statistics.median(r["sustained_hz"] for r in runs)
                m.update(runs=runs, sustained_hz=best, of_wire_limit=best / lim_hz)
                if mode == "pty":
                    turns = [turnaround(rig, TURNAROUND_FRACTION * lim_hz, q_frames, seconds, priority)
                             for _ in range(repeats)]
                    m["turnaround"] = {k: statistics.median(t[k] for t in turns) for k in turns[0]}
                    log(f"  [{read} {mode}] per frame, medians: " + ", ".join(
                        f"{k} {v:.0f}" for k, v in m["turnaround"].items()))
            res[mode] = m
        out[read] = res
    fast = out["fast_sync_read"]
    best = fast["pty"].get("sustained_hz", 0.0)
    out["target"] = {"goal": "stream ≥ 90 % of the wire limit with Fast Sync Read (emulator on a pty, its own "
                             "process; median of the runs)",
                     "wire_limit_hz": fast["limit"]["wire_limit_hz"], "sustained_hz": best,
                     "of_wire_limit": best / fast["limit"]["wire_limit_hz"],
                     "met": best >= 0.9 * fast["limit"]["wire_limit_hz"]}
    return out
