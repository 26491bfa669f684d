"""Rendering speed: frames per second of the headless 640×480 renderer (MUJOCO_GL=egl) on the shipped
figures, with the preview's settings (no shadows, no reflections). Run:
    .venv/bin/python bench/render.py [--frames N] [--size 640x480]
"""

from __future__ import annotations

import argparse
import os
import time

from poda_hw import load_figure
from poda_hw.sim.mjfigure import MjFigure
from poda_hw.sim.video import Renderer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--figures", default="servo_quadruped,hexapod,insect14,poda_quadruped")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    print(f"MUJOCO_GL={os.environ['MUJOCO_GL']}, {w}x{h}, {a.frames} frames, {os.cpu_count()} CPUs")
    for name in a.figures.split(","):
        mjf = MjFigure(load_figure(name))
        r = Renderer(mjf.model, w, h)
        r.render(mjf.data)                      # context warm-up
        t = time.perf_counter()
        for _ in range(a.frames):
            mjf.step_frame()
            r.render(mjf.data)
        fps = a.frames / (time.perf_counter() - t)
        r.close()
        print(f"  {name:<16} {fps:7.1f} frames/s (render + one frame of physics)")


if __name__ == "__main__":
    main()
