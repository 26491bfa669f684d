"""Ctrl-C by hand, scripted: `poda emulate dxl_quadruped` in a process of its own (its pty read from its
stdout), `poda drive servo_quadruped --rig dxl_quadruped --port P --input osc` against it in another, a
few OSC messages (valid and hostile), SIGINT `--sigint` s after the first sync write; then the exit code,
and each servo's Torque Enable (64) and Bus Watchdog (98: 0xFF once it tripped) read back with
dynamixel_sdk (XL430 e-manual, control table). Both are instrumented (time.perf_counter, one clock for
both processes): the drive's sync writes, bus transactions, waits for the frame source, garbage
collections and (in the frame source's child) background preparations; the emulator's times at which
servo 1 heard an instruction — the gaps its bus watchdog (100 ms) measures.

    python -m bench.ctrl_c [--runs 20] [--sigint 5] [--steer N [--gap S]] [--out runs.jsonl] [--keep DIR]
                           [--emulate FLAGS] [DRIVE FLAGS]

A run is clean when it exits 130 with every torque 0 and no watchdog tripped. PODA_CTRL_C_LIVE=DIR runs
the drive with DIR's performer.py and apart.py in place of poda_hw/live's (another commit's, to compare).
On a machine loaded by other sessions, run it in a session of its own at a high share (as root:
`setsid sh -c 'echo -15 > /proc/self/autogroup; exec nice -n -15 python -m bench.ctrl_c ...'`): the
runs then see the machine as a quiet one would (docs/performance.md, the Ctrl-C runs).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the OSC messages sent 1 s apart after the first write: two valid, two hostile (rejected)
MESSAGES = [("/poda/speed", 0.035), ("/poda/turn", 8.0), ("/poda/speed", 1e9), ("/poda/gait", "nope")]
#: with --steer N: N of these in turn, --gap s apart, 3 s after the first write (bench/osc_latency's)
STEER = [("/poda/speed", 0.035), ("/poda/turn", 8.0), ("/poda/speed", 0.02), ("/poda/turn", -8.0)]
TORQUE_ENABLE, BUS_WATCHDOG = 64, 98


def _osc(address: str, *args) -> bytes:
    from pythonosc.osc_message_builder import OscMessageBuilder
    b = OscMessageBuilder(address=address)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


def _drive_child(port: str, osc_port: int, timing: str, extra: list[str]) -> int:
    """In the drive's process: `poda drive` with every sync write and every frame-source wait timed."""
    import gc
    import importlib.util

    variant = os.environ.get("PODA_CTRL_C_LIVE")      # a directory with performer.py and apart.py to run
    if variant:
        import poda_hw.live
        for name in ("performer", "apart"):
            spec = importlib.util.spec_from_file_location(f"poda_hw.live.{name}", Path(variant) / f"{name}.py")
            assert spec is not None and spec.loader is not None
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
            setattr(poda_hw.live, name, module)

    from poda_hw.bridge import worker
    from poda_hw.cli import main
    from poda_hw.live import apart
    writes: list[float] = []
    nexts: list[tuple[float, float]] = []
    gcs: list[tuple[float, float, int]] = []
    bus: list[tuple[str, float, float]] = []
    real_write, real_next, real_attempt = worker.BusWorker._write, apart.Apart.__next__, worker.BusWorker._attempt

    def attempt(self, job, fn):
        t0 = time.perf_counter()
        try:
            return real_attempt(self, job, fn)
        finally:
            bus.append((getattr(fn, "__name__", "write"), t0, time.perf_counter()))

    def write(self, goal):
        ok = real_write(self, goal)
        writes.append(time.perf_counter())
        if len(writes) == 1:
            print("FIRST-WRITE", flush=True)
        return ok

    def next_(self):
        t0 = time.perf_counter()
        try:
            return real_next(self)
        finally:
            nexts.append((t0, time.perf_counter()))

    gc_t0 = [0.0]

    def on_gc(phase, info):
        if phase == "start":
            gc_t0[0] = time.perf_counter()
        else:
            gcs.append((gc_t0[0], time.perf_counter(), info["generation"]))

    worker.BusWorker._write, apart.Apart.__next__, worker.BusWorker._attempt = write, next_, attempt
    from poda_hw.live import performer
    jobs: list[tuple[float, float, bool]] = []            # in the frame source's child
    real_job, real_perform = performer.Performer._prepare_job, apart._perform

    def job_(self, job, *a):
        t0 = time.perf_counter()
        try:
            return real_job(self, job, *a)
        finally:
            jobs.append((t0, time.perf_counter(), job.finale))

    def perform(*a, **kw):
        try:
            return real_perform(*a, **kw)
        finally:
            Path(timing + ".child").write_text(json.dumps({"jobs": jobs}))

    performer.Performer._prepare_job, apart._perform = job_, perform
    gc.callbacks.append(on_gc)
    try:
        code = main(["drive", "servo_quadruped", "--rig", "dxl_quadruped", "--port", port,
                     "--input", f"osc:127.0.0.1:{osc_port}", *extra])
    finally:
        Path(timing).write_text(json.dumps({"writes": writes, "nexts": nexts, "gcs": gcs, "bus": bus}))
    return code


def _emulate_child(heard_file: str, flags: list[str]) -> int:
    """In the emulator's process: `poda emulate dxl_quadruped` with the times (time.perf_counter, the
    clock the drive's are on) at which servo 1 heard an instruction, written at its end."""
    from poda_hw.cli import main
    from poda_hw.sim import servo
    heard: list[float] = []
    real_heard = servo.EmulatedServo.heard
    first: list = []

    def heard_(self):
        real_heard(self)
        if not first:
            first.append(self)
        if self is first[0]:
            heard.append(time.perf_counter())

    servo.EmulatedServo.heard = heard_     # type: ignore[method-assign]
    try:
        return main(["emulate", "dxl_quadruped", *flags])
    finally:
        Path(heard_file).write_text(json.dumps(heard))


def _read_back(port: str, ids: list[int], baud: int) -> dict:
    """Torque Enable and Bus Watchdog of every servo (Protocol 2.0), via dynamixel_sdk."""
    import dynamixel_sdk as sdk
    ph, pk = sdk.PortHandler(port), sdk.PacketHandler(2.0)
    if not ph.openPort() or not ph.setBaudRate(baud):
        return {"error": "port"}
    out: dict = {"torque": [], "watchdog": []}
    try:
        for i in ids:
            for reg, key in ((TORQUE_ENABLE, "torque"), (BUS_WATCHDOG, "watchdog")):
                value, comm, err = pk.read1ByteTxRx(ph, i, reg)
                out[key].append(value if comm == sdk.COMM_SUCCESS else None)
    finally:
        ph.closePort()
    return out


def _gaps(timing: dict, sigint: float) -> dict:
    w = timing["writes"]
    gaps = [(w[i + 1] - w[i], w[i]) for i in range(len(w) - 1)]
    top = sorted(gaps, reverse=True)[:3]
    nexts = timing["nexts"]
    return {"writes": len(w), "max_gap_ms": round(top[0][0] * 1e3, 1) if top else None,
            "top_gaps": [(round(g * 1e3, 1), round(t - sigint, 3)) for g, t in top],
            "max_next_ms": round(max((b - a for a, b in nexts), default=0) * 1e3, 1),
            "long_nexts": [(round((b - a) * 1e3, 1), round(a - sigint, 3)) for a, b in nexts if b - a > 0.03][:8],
            "long_gcs": [(round((b - a) * 1e3, 1), round(a - sigint, 3), g) for a, b, g in timing["gcs"]
                         if b - a > 0.01][:8]}


def one(run: int, sigint_s: float, extra: list[str], keep: Path | None, emulate: list[str],
        steer: int = 0, gap_s: float = 0.8) -> dict:
    """One run (see the module doc): its exit code, torques, watchdogs, the gaps between writes."""
    ids = list(range(1, 13))            # configs/rigs/dxl_quadruped.toml
    heard = Path(tempfile.mkdtemp()) / "heard.json"
    emu = subprocess.Popen([sys.executable, "-m", "bench.ctrl_c", "--emulate-child", str(heard), *emulate],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert emu.stdout is not None
        port = emu.stdout.readline().strip()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            osc_port = s.getsockname()[1]
        with tempfile.TemporaryDirectory() as tmp:
            timing = Path(tmp) / "timing.json"
            log = Path(tmp) / "stderr.txt"
            with open(log, "w") as err:
                drive = subprocess.Popen([sys.executable, "-m", "bench.ctrl_c", "--drive-child", port,
                                          str(osc_port), str(timing), *extra],
                                         stdout=subprocess.PIPE, stderr=err, text=True)
                assert drive.stdout is not None
                line = ""
                t_start = time.monotonic()
                while "FIRST-WRITE" not in line and drive.poll() is None and time.monotonic() - t_start < 120:
                    line = drive.stdout.readline()
                t_first = time.monotonic()
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                plan = ([(1.0 + i, m) for i, m in enumerate(MESSAGES)] if not steer else
                        [(3.0 + i * gap_s, STEER[i % len(STEER)]) for i in range(steer)])
                for at_s, m in plan:
                    time.sleep(max(0.0, t_first + at_s - time.monotonic()))
                    sock.sendto(_osc(*m), ("127.0.0.1", osc_port))
                sock.close()
                time.sleep(max(0.0, t_first + sigint_s - time.monotonic()))
                t_sig = time.perf_counter()
                if drive.poll() is None:
                    drive.send_signal(signal.SIGINT)
                try:
                    rc = drive.wait(60)
                except subprocess.TimeoutExpired:
                    drive.kill()
                    rc = drive.wait()
            back = _read_back(port, ids, 1_000_000)
            data = json.loads(timing.read_text()) if timing.exists() else {"writes": [], "nexts": [], "gcs": []}
            child = Path(str(timing) + ".child")
            data["jobs"] = json.loads(child.read_text())["jobs"] if child.exists() else []
            stderr = log.read_text()
            result = {"run": run, "rc": rc, **back, "load_1min": round(os.getloadavg()[0], 2),
                      **_gaps(data, t_sig), "tail": stderr.strip().splitlines()[-4:]}
    finally:
        emu.send_signal(signal.SIGTERM)
        try:
            emu.wait(5)
        except subprocess.TimeoutExpired:
            emu.kill()
    heard_at = json.loads(heard.read_text()) if heard.exists() else []
    hg = [(b - a, a) for a, b in zip(heard_at, heard_at[1:])]
    result["heard_max_gap_ms"] = round(max(hg)[0] * 1e3, 1) if hg else None
    result["heard_top"] = [(round(g * 1e3, 1), round(t - t_sig, 3)) for g, t in sorted(hg, reverse=True)[:3]]
    if keep is not None:
        (keep / f"run{run}.json").write_text(json.dumps({**data, "sigint": t_sig, "stderr": stderr,
                                                         "heard": heard_at}))
    return result


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--emulate-child":
        return _emulate_child(argv[1], argv[2:])
    if argv and argv[0] == "--drive-child":
        return _drive_child(argv[1], int(argv[2]), argv[3], argv[4:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--sigint", type=float, default=5.0, help="s after the first write")
    ap.add_argument("--out", default=None, help="append each run's result (JSON lines)")
    ap.add_argument("--keep", default=None, help="a directory for each run's write times")
    ap.add_argument("--steer", type=int, default=0, metavar="N",
                    help="send N speed and turn changes --gap s apart from 3 s on instead (as bench/osc_latency)")
    ap.add_argument("--gap", type=float, default=0.8)
    ap.add_argument("--emulate", default="", help="flags for poda emulate, e.g. '--wire-timing --realtime 10' "
                    "(the other flags go to poda drive)")
    args, extra = ap.parse_known_args(argv)
    keep = Path(args.keep) if args.keep else None
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
    clean = 0
    for r in range(args.runs):
        res = one(r, args.sigint, extra, keep, args.emulate.split(), args.steer, args.gap)
        ok = res["rc"] == 130 and res.get("torque") == [0] * len(res.get("torque", [])) \
            and all(w != 0xFF for w in res.get("watchdog", []))
        clean += ok
        print(json.dumps({"ok": ok, **res}), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps({"ok": ok, **res}) + "\n")
    print(f"clean {clean} of {args.runs}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
