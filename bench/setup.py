"""What live work waits on besides the frames (issue 18), per shipped figure, warm (kernels compiled,
figure loaded): `Engine(figure)` set-up, each live `engine.command(...)` that re-validates the walk alone
and with the next block of frames it makes the engine compute, and `copy.deepcopy(engine)` (the live frame
source's snapshot before a command). Medians of `repeats` timings; each command is timed on a fresh
deep copy of an engine that has walked one block, so every timing sees the same state. Wall-clock
medians, and set-up's CPU-time median beside (on a loaded machine the wall clock also counts the time
other processes held the CPU)."""

from __future__ import annotations

import copy
import statistics
import time

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine

FIGURES = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]
#: issue 18's targets (s)
SETUP_TARGET_S, COMMAND_TARGET_S = 0.020, 0.005
#: another gait for each figure, commanded by name
OTHER_GAIT = {"biped": "run", "hexapod": "ripple", "insect14": "wave", "poda_quadruped": "trot",
              "servo_quadruped": "trot"}


def commands(name: str, engine: Engine) -> dict[str, dict]:
    """The live commands timed: name → engine.command keywords."""
    return {"speed": dict(speed=0.8 * engine.gait.speed_mps), "period": dict(period=1.1 * engine.gait.period_s),
            "gait": dict(gait=OTHER_GAIT[name]), "path": dict(path="circle:2.0")}


def _medians(fn, repeats: int) -> tuple[float, float]:
    """(wall, CPU) medians (s) of `repeats` calls of fn()."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def figure_row(name: str, repeats: int) -> dict:
    """{"setup_s", "setup_cpu_s", "deepcopy_s", "command_s": {kind: s}, "command_block_s": {kind: s},
    "block_s"} medians."""
    fig = load_figure(name)
    Engine(fig)                                             # warm-up (kernels, caches)
    setup_s, setup_cpu_s = _medians(lambda: Engine(fig), repeats)
    walked = Engine(fig)
    for _ in range(walked.block_frames):
        walked.step()
    deepcopy_s = _medians(lambda: copy.deepcopy(walked), repeats)[0]
    command_s, command_block_s = {}, {}
    for kind, kw in commands(name, walked).items():
        alone, with_block = [], []
        for _ in range(repeats):
            e = copy.deepcopy(walked)
            t = time.perf_counter()
            e.command(**kw)
            t1 = time.perf_counter()
            e.step()
            alone.append(t1 - t)
            with_block.append(time.perf_counter() - t)
        command_s[kind], command_block_s[kind] = statistics.median(alone), statistics.median(with_block)

    def block():
        e = copy.deepcopy(walked)
        t = time.perf_counter()
        e.step()
        return time.perf_counter() - t
    block_s = statistics.median(block() for _ in range(repeats))
    return dict(figure=name, setup_s=setup_s, setup_cpu_s=setup_cpu_s, deepcopy_s=deepcopy_s, command_s=command_s,
                command_block_s=command_block_s, block_s=block_s,
                setup_met=setup_s <= SETUP_TARGET_S, command_met=max(command_s.values()) <= COMMAND_TARGET_S)


def run(repeats: int = 7, figures=FIGURES, log=print) -> dict:
    rows = {}
    for name in figures:
        r = rows[name] = figure_row(name, repeats)
        log(f"  {name}: set-up {r['setup_s'] * 1e3:.1f} ms (CPU {r['setup_cpu_s'] * 1e3:.1f}), commands "
            + ", ".join(f"{k} {v * 1e3:.2f}" for k, v in r["command_s"].items())
            + f" ms, deepcopy {r['deepcopy_s'] * 1e3:.1f} ms")
    return {"rows": rows, "setup_target_s": SETUP_TARGET_S, "command_target_s": COMMAND_TARGET_S}


def table(r: dict) -> list[str]:
    """The markdown table of `run`'s result."""
    kinds = list(next(iter(r["rows"].values()))["command_s"])
    lines = ["| figure | set-up ms | set-up CPU ms | " + " | ".join(f"command {k} ms (+ next block)" for k in kinds)
             + " | next block alone ms | deepcopy ms |",
             "|---|---:|---:|" + "---:|" * len(kinds) + "---:|---:|"]
    for row in r["rows"].values():
        cells = [f"{row['command_s'][k] * 1e3:.2f} ({row['command_block_s'][k] * 1e3:.1f})" for k in kinds]
        lines.append(f"| {row['figure']} | {row['setup_s'] * 1e3:.1f} | {row['setup_cpu_s'] * 1e3:.1f} | "
                     + " | ".join(cells)
                     + f" | {row['block_s'] * 1e3:.1f} | {row['deepcopy_s'] * 1e3:.2f} |")
    return lines
