"""The cold start (issue 18): `poda walk servo_quadruped --seconds 1` in a new process, wall and CPU time
(the children's, from /proc via os.wait4), (1) with an empty numba cache (NUMBA_CACHE_DIR a new
directory: every kernel the walk calls is compiled, as on a first run with no warm-up), (2) with the
install's cache, filled by `make venv` (`poda warm`), and (3) with that cache, a
new process to its first engine frame (imports, `Engine(figure)`, the kernels loaded, one block).
Targets: (2) ≤ 15 s wall — the first walk after an install — and (3) ≤ 1 s (CPU: on a shared machine the
wall clock counts the other processes' time too). The runs write and read Python's bytecode caches, as
a user's do.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WALK = [str(Path(sys.executable).with_name("poda")), "walk", "servo_quadruped", "--seconds", "1"]
FIRST_FRAME = [sys.executable, "-c", "from poda_hw import load_figure; from poda_hw.locomotion.engine import Engine; "
               "Engine(load_figure('servo_quadruped')).step()"]
WALK_TARGET_S, FIRST_FRAME_TARGET_S = 15.0, 1.0


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """(wall s, CPU s) of running cmd to its end (its output discarded; a failure raises)."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode() if p.stderr else ""
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}: {err.strip().splitlines()[-1:]}")
    return wall, usage.ru_utime + usage.ru_stime


def run(repeats: int = 3, cold: bool = True, log=print) -> dict:
    # PYTHONDONTWRITEBYTECODE (set on some CI and sandbox machines, not by Python) left out too: with it
    # every run compiles poda_hw's sources to bytecode again (~0.1 s of CPU), where a user's later run
    # reads the .pyc the first one wrote
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "PODA_HW_NO_NUMBA", "PYTHONDONTWRITEBYTECODE")}
    timed(WALK[:1] + ["warm"], env)          # the install's cache, as make venv fills it
    r: dict = {}
    if cold:
        with tempfile.TemporaryDirectory() as empty:
            r["cold_wall_s"], r["cold_cpu_s"] = timed(WALK, dict(env, NUMBA_CACHE_DIR=empty))
        log(f"  empty cache: poda walk servo_quadruped --seconds 1 {r['cold_wall_s']:.1f} s wall, "
            f"{r['cold_cpu_s']:.1f} s CPU (compiling the kernels it calls)")
    walks = [timed(WALK, env) for _ in range(repeats)]
    firsts = [timed(FIRST_FRAME, env) for _ in range(repeats)]
    r.update(walk_wall_s=statistics.median(w for w, _ in walks), walk_cpu_s=statistics.median(c for _, c in walks),
             first_frame_wall_s=statistics.median(w for w, _ in firsts),
             first_frame_cpu_s=statistics.median(c for _, c in firsts),
             walk_target_s=WALK_TARGET_S, first_frame_target_s=FIRST_FRAME_TARGET_S)
    log(f"  the install's cache: the walk {r['walk_wall_s']:.1f} s wall ({r['walk_cpu_s']:.1f} CPU), a new process "
        f"to its first frame {r['first_frame_wall_s']:.2f} s wall ({r['first_frame_cpu_s']:.2f} CPU)")
    return r


def table(r: dict) -> list[str]:
    lines = ["| run | wall s | CPU s | target |", "|---|---:|---:|---|"]
    if "cold_wall_s" in r:
        lines.append(f"| `poda walk servo_quadruped --seconds 1`, empty numba cache (compiles) | "
                     f"{r['cold_wall_s']:.1f} | {r['cold_cpu_s']:.1f} | (what `make venv` does once) |")
    lines += [f"| the same walk, the install's cache (`make venv`) | {r['walk_wall_s']:.1f} | {r['walk_cpu_s']:.1f} | "
              f"≤ {r['walk_target_s']:g} s wall |",
              f"| a new process to its first engine frame, the install's cache | {r['first_frame_wall_s']:.2f} | "
              f"{r['first_frame_cpu_s']:.2f} | ≤ {r['first_frame_target_s']:g} s wall |"]
    return lines
