"""The stream's highest sustainable rate on the emulated bus with wire timing, against the wire limit
for the dxl_quadruped rig (12 XL430-W250, Protocol 2.0, 1 Mbps, return delay 0).

Wire limit: one frame is one sync write of the goals, one sync read of the present positions and the
12 status packets answering it; at 10 bits a byte the frame needs (write + read + statuses) bytes ×
10 / baud seconds plus the servos' return delays. The byte counts are taken from the emulator's own
capture of one frame's packets (what dynamixel_sdk sends), not from a formula.

Measured: (1) the driver's write_goal + read_present round trip, back to back (no clock); (2) the
bridge's `poda_hw.bridge.stream.Stream`, feedback every frame, at increasing rates: a rate is sustained when
every frame is sent (none skipped: by the stream's overrun rule each left less than a period late) and
no fault is counted; the 99th-percentile lateness is reported with it. Four buses: the `null` driver
(no wire: the stream's own ceiling, its threads real-time as in "pty"); "pty": the emulator in its
own process on a pty (as a real adapter), its serving thread and the stream's clock and bus threads
real-time (SCHED_FIFO at `PRIORITY`, so that other processes' load on a shared machine cannot hold a
frame up, as it could not hold up servos on a wire); "pty_normal": the same with ordinary
scheduling; "in_process": the emulator in this process (`EmulatedBus.serial`, sharing the CPU and the
GIL with the stream, the SDK polling it). The emulator puts every packet on one half-duplex line (the
sync read waits for the sync write's bytes), so its bound is the wire limit; its CPU per transaction
(~0.3 ms for a sync read of 12) overlaps the wire time.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time

import numpy as np

from poda_hw.bridge.rig import load_rig
from poda_hw.drivers.registry import load_driver
from poda_hw.sim.bus import EmulatedBus

RATES_HZ = [50, 100, 200, 250, 300, 310, 320, 325, 330, 340, 350, 360, 400, 450, 600, 800, 1000]
#: SCHED_FIFO priority of the emulator's pty thread and of the stream's clock and bus threads in the
#: "pty" mode ("pty_normal": 0, ordinary scheduling)
PRIORITY = 10
SECONDS_PER_RATE = 1.5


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


def wire_bytes(rig) -> dict:
    """Bytes on the wire for one frame (goal sync write, present sync read, statuses), from a capture."""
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
    write = sum(len(p) for p in req[n0:n1])
    read = sum(len(p) for p in req[n1:])
    statuses = sum(len(p) for p in rep[r0:])
    return {"sync_write": write, "sync_read": read, "statuses": statuses, "n_status": len(rep) - r0}


def round_trip_hz(rig, pty: bool | None, seconds: float = 1.0, priority: int = 0) -> float:
    from poda_hw.bridge.scheduling import realtime, restore_scheduling
    emu = _Emulator(rig, pty, priority=priority)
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
    emu.close()
    return rate


def stream_at(rig, rate_hz: float, q_frames: np.ndarray, seconds: float, pty: bool | None,
              priority: int = 0) -> dict:
    from poda_hw.bridge.stream import Stream, StreamOptions
    emu = _Emulator(rig, pty, priority=priority)
    drv = emu.driver
    n = int(round(rate_hz * seconds))
    frames = [_Frame(k, k / rate_hz, q_frames[k % len(q_frames)]) for k in range(n)]
    options = StreamOptions(rate_hz=rate_hz, soft_start_s=0.1, feedback_every=1, realtime_priority=priority)
    with Stream(rig, [drv], options) as s:
        s.open()
        result = s.run(frames)
        status = s.status()
    emu.close()
    late = np.asarray(result.lateness_s)
    p99 = float(np.percentile(late, 99)) if late.size else float("inf")
    ok = result.reason == "end" and result.skipped == 0 and status.faults == 0
    return {"rate_hz": rate_hz, "frames": result.frames, "skipped": result.skipped, "faults": status.faults,
            "p99_late_ms": p99 * 1e3, "reason": result.reason, "sustained": bool(ok)}


def run(rates=RATES_HZ, seconds: float = SECONDS_PER_RATE, log=print) -> dict:
    rig = load_rig("dxl_quadruped")
    b = rig.buses[0]
    wb = wire_bytes(rig)
    delay_s = len(b.servos) * (b.return_delay_us or 0) * 1e-6
    frame_s = (wb["sync_write"] + wb["sync_read"] + wb["statuses"]) * 10.0 / b.baud + delay_s
    # the emulator charges every packet on one half-duplex line (sim/bus.py): its bound is the wire's
    limit = {"servos": len(b.servos), "baud": b.baud, "bytes": wb, "return_delay_us": b.return_delay_us,
             "wire_limit_hz": 1.0 / frame_s, "emulator_bound_hz": 1.0 / frame_s}
    log(f"  wire limit {limit['wire_limit_hz']:.0f} Hz ({wb}); the emulator charges the same bytes")
    out = {"limit": limit}
    try:
        import poda_hw.bridge.stream  # noqa: F401
        from poda_hw.locomotion.engine import Engine
        q_frames = np.array([f.q for f in Engine(rig.figure, kinematic=True, rate_hz=100).run(2.0)])
    except ImportError:
        q_frames = None
        out["note"] = "poda_hw.bridge.stream is not there: the driver round trip is the measure"
    for mode, pty, priority in (("null_driver", None, PRIORITY), ("pty", True, PRIORITY), ("pty_normal", True, 0),
                                ("in_process", False, 0)):
        rt = round_trip_hz(rig, pty, priority=priority)
        log(f"  [{mode}] driver write_goal + read_present back to back: {rt:.0f} Hz")
        res = {"round_trip_hz": rt, "round_trip_of_wire_limit": rt / limit["wire_limit_hz"]}
        if q_frames is not None:
            ladder, best = [], 0.0
            for rate in rates:
                r = stream_at(rig, float(rate), q_frames, seconds, pty, priority)
                ladder.append(r)
                log(f"  [{mode}] stream at {rate} Hz: {'sustained' if r['sustained'] else 'NOT sustained'} "
                    f"(skipped {r['skipped']}, faults {r['faults']}, p99 late {r['p99_late_ms']:.2f} ms)")
                if r["sustained"]:
                    best = max(best, float(rate))
                elif sum(not x["sustained"] for x in ladder[-2:]) == 2:
                    break
            res.update(stream=ladder, sustained_hz=best, of_wire_limit=best / limit["wire_limit_hz"])
        out[mode] = res
    best = out["pty"].get("sustained_hz", 0.0)
    out["target"] = {"goal": "stream ≥ 90 % of the wire limit (emulator on a pty, its own process)",
                     "of_wire_limit": best / limit["wire_limit_hz"],
                     "met": best >= 0.9 * limit["wire_limit_hz"]}
    return out
