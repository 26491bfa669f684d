"""Best-of timings for comparing two versions of the code on a loaded machine: the minimum of many
repeats (a median moves with other processes' load; a minimum much less). Run it alternately in
checkouts of the two versions and compare the minima:

    python -m bench.best_of [--runs 25]

Prints one JSON line: µs of one `LegSolver.step` and per frame of `LegSolver.track_block` on the PODA
animal, and per frame of the engine (blocks of 64 frames, after 640 frames of warm-up) on four figures.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from poda_hw import Engine, LegSolver, load_figure

#: (figure, path) whose engine frames are timed
ENGINE_CASES = (("poda_quadruped", "straight"), ("insect14", "straight"), ("hexapod", "straight"),
                ("servo_quadruped", "circle:1.0"))


def best_s(fn: Callable[[], object], number: int, runs: int) -> float:
    """The least mean time (s) of `number` calls, over `runs` timings (after one warm-up call)."""
    fn()
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t) / number)
    return min(out)


def measure(runs: int) -> dict[str, float]:
    fig = load_figure("poda_quadruped")
    solver = LegSolver(fig, "numba")
    q = fig.reference_q.copy()
    targets = solver.feet(q) + 0.01                                         # (L, 3)
    q_out = np.empty(fig.n_joints)
    r = {"leg_step_us": best_s(lambda: solver.step(q, targets, out=q_out), 2000, runs) * 1e6}
    B, L = 64, len(fig.legs)
    block = targets[None] + np.cumsum(np.full((B, L, 3), 0.001), axis=0)   # (B, L, 3)
    centers, gains = np.tile(fig.center, (B, 1)), np.tile(fig.gain, (B, 1))
    outs = dict(q_out=np.empty((B, fig.n_joints)), residual_out=np.empty((B, L)),
                locked_out=np.empty((B, L, solver.n_max), dtype=bool), feet_out=np.empty((B, L, 3)))
    r["leg_track_block_us_per_frame"] = best_s(
        lambda: solver.track_block(q, block, centers, gains, **outs), 50, runs) * 1e6 / B
    for name, path in ENGINE_CASES:
        engine = Engine(load_figure(name), path=path)
        for _ in range(640):
            engine.step()

        def frames(e: Engine = engine) -> None:
            for _ in range(64):
                e.step()
        r[f"engine_{name}_us_per_frame"] = best_s(frames, 1, 2 * runs) * 1e6 / 64
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=25, help="timings per measure (default 25)")
    print(json.dumps(measure(ap.parse_args(argv).runs)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
