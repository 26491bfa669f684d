"""What a posture command costs the engine, per shipped figure and posture, warm (kernels compiled, figure
loaded): `engine.posture(name)` (the move checked from standing: `Poser.check`, MOVE_SAMPLES samples and the
jump checks), the move's start (the first posed frame: the move checked again from where the stop left the
figure, with the joints' speed limits, then solved), and a frame of the move (`Move.at`: the planted legs
solved for that frame). Medians of `repeats` timings of the process's CPU time, each on a fresh deep copy of
an engine that walked 0.3 s, stopped and settled, so every timing sees the same state."""

from __future__ import annotations

import copy
import statistics
import time

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine

FIGURES = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]


def _settled(name: str) -> Engine:
    """The figure's engine, walked 0.3 s, then stopped and settled (a frame after)."""
    eng = Engine(load_figure(name))
    list(eng.run(0.3))
    eng.stop()
    while not eng.settled:
        eng.step()
    eng.step()
    return eng


def figure_rows(name: str, repeats: int) -> dict[str, dict]:
    """{posture: {"command_s", "start_s", "frame_s", "frames"}}: CPU medians (s) and the move's frames."""
    base = _settled(name)
    out = {}
    for posture in base.figure.postures:
        command, start, frame, frames = [], [], [], 0
        for _ in range(repeats):
            e = copy.deepcopy(base)
            t0 = time.process_time()
            e.posture(posture)
            t1 = time.process_time()
            e.step()
            t2 = time.process_time()
            frames = 0
            while not e.posed:
                e.step()
                frames += 1
            t3 = time.process_time()
            command.append(t1 - t0)
            start.append(t2 - t1)
            frame.append((t3 - t2) / max(frames, 1))
        out[posture] = {"command_s": statistics.median(command), "start_s": statistics.median(start),
                        "frame_s": statistics.median(frame), "frames": frames}
    return out


def run(repeats: int = 7) -> dict:
    """{"rows": {figure: figure_rows}, "repeats"}."""
    return {"rows": {name: figure_rows(name, repeats) for name in FIGURES}, "repeats": repeats}


def table(r: dict) -> list[str]:
    lines = [f"CPU medians of {r['repeats']} timings per figure and posture, warm; command = `engine.posture(name)` "
             "(the move checked from standing), start = the move's first frame (checked again from where the stop "
             "left the figure, with the joints' speed limits), frame = a frame of the move.", "",
             "| figure | posture | command ms | start ms | frame ms | move frames |", "|---|---|---:|---:|---:|---:|"]
    for name, rows in r["rows"].items():
        for posture, row in rows.items():
            lines.append(f"| {name} | {posture} | {row['command_s'] * 1e3:.1f} | {row['start_s'] * 1e3:.1f} | "
                         f"{row['frame_s'] * 1e3:.2f} | {row['frames']} |")
    return lines


if __name__ == "__main__":
    print("\n".join(table(run())))
