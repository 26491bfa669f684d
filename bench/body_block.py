"""The body model in blocks: µs per frame of `body.poses(k0, 64)` + `body.progress(k0, 64)` (steady
state, frames forgotten behind as the engine does) and of a per-frame `body.pose(k)`, for the PODA
animal and insect14 on circle:1.0, straight:3 and the slalom path file, under the dynamics and the
kinematic model. Medians over blocks.

    python -m bench.body_block [--blocks 60]
"""

from __future__ import annotations

import argparse
import statistics
import time

from poda_hw.compiled import body_kernels as bk
from poda_hw.figure.loader import load_figure, resolve_shipped
from poda_hw.locomotion.engine import Engine

FIGURES = ("poda_quadruped", "insect14")
PATHS = ("circle:1.0", "straight:3", str(resolve_shipped("slalom", "paths")))
BLOCK = 64
#: the per-frame budget of the body model in a 50 µs engine frame (issue 8)
BUDGET_US = 5.0


def run(figure: str, path: str, kinematic: bool, blocks: int) -> dict:
    body = Engine(load_figure(figure), path=path, kinematic=kinematic).body
    k0 = 10 * BLOCK                                    # past what the engine's set-up computed
    body.poses(k0, BLOCK)
    k0 += BLOCK
    per_block = []
    for _ in range(blocks):
        t = time.perf_counter()
        body.poses(k0, BLOCK)
        body.progress(k0, BLOCK)
        per_block.append((time.perf_counter() - t) / BLOCK)
        body.forget_before(k0 - 4 * BLOCK)
        k0 += BLOCK
    per_frame = []
    for _ in range(blocks * 8):
        t = time.perf_counter()
        body.pose(k0)
        per_frame.append(time.perf_counter() - t)
        k0 += 1
    return {"block_us": statistics.median(per_block) * 1e6, "block_min_us": min(per_block) * 1e6,
            "frame_us": statistics.median(per_frame) * 1e6}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=60)
    args = ap.parse_args(argv)
    print(f"back end: {bk.kernels().name}; block = {BLOCK} frames; budget {BUDGET_US:g} µs/frame\n")
    print("| figure | path | body | poses(k0, 64) µs/frame (median) | min | pose(k) µs (median) |")
    print("|---|---|---|---:|---:|---:|")
    for figure in FIGURES:
        for path in PATHS:
            for kinematic in (False, True):
                r = run(figure, path, kinematic, args.blocks)
                print(f"| {figure} | {path.rsplit('/', 1)[-1]} | {'kinematic' if kinematic else 'dynamics'} | "
                      f"{r['block_us']:.2f} | {r['block_min_us']:.2f} | {r['frame_us']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
