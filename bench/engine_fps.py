"""Engine frames per second for every shipped figure, through the public API (`Engine(figure).step()`),
with PODA's dynamics (the default) and with the kinematic body (`kinematic=True`). Set-up (pre-flight
IK, the start pose; the first figure's also loads the cached kernels) is timed apart from the frames."""

from __future__ import annotations

import time

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine

from .timing import measure

FIGURES = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]
#: issue 8's targets (frames per second)
TARGETS = {"poda_quadruped": 20_000, "insect14": 10_000}


def run(repeats: int = 7, run_s: float = 0.2, figures=FIGURES, log=print) -> dict:
    rows = {}
    for name in figures:
        fig = load_figure(name)
        for kinematic in (False, True):
            t = time.perf_counter()
            engine = Engine(fig, kinematic=kinematic)
            setup_s = time.perf_counter() - t
            m = measure(engine.step, repeats, run_s)
            fps = 1.0 / m["median_s"]
            key = f"{name}{' (kinematic)' if kinematic else ''}"
            row = dict(figure=name, kinematic=kinematic, n_joints=fig.n_joints, n_legs=len(fig.legs),
                       fps=fps, cpu_fps=1.0 / m["cpu_median_s"], setup_s=setup_s,
                       frames_timed=m["number"] * repeats, **m)
            if name in TARGETS:
                row["target_fps"] = TARGETS[name]
                row["of_target"] = fps / TARGETS[name]
            rows[key] = row
            log(f"  {key}: {fps:,.0f} frames/s ({row['cpu_fps']:,.0f} per CPU second; set-up {setup_s * 1e3:.0f} ms)")
    return {"rows": rows}
