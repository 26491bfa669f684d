"""What each part of the studio's scene costs the headless browser's page (issue 19; bench/studio.py's
browser: Debian's Chromium, SwiftShader's software WebGL, composited in software): a studio in this
process with a kinematic engine fed at 50 frames/s, the page open, the page made to draw every
animation frame (viser draws on demand), and the parts of the view put away one after the other —
each row is the page with that part and the ones above it gone. Per row: the frames drawn per second
and the browser's CPU time per frame drawn (its processes' user + system time: less disturbed by the
machine's load than a rate), over `seconds` after as long again to settle (shaders compiled).

    python -m bench.studio_scene [--figure poda_quadruped] [--seconds 4]   # prints the table
"""

from __future__ import annotations

import argparse
import os
import threading
import time

from .browser import CHROMIUM, _descendants
from .studio import ARGS, _cpu_s

#: [frames drawn per s] over s seconds, the page asked to draw at every animation frame
_FORCED = ("s => new Promise(done => { const info = window.__viserTestpoints.rendererInfo.render;"
           " const f0 = info.frame; const t0 = performance.now(); function f() {"
           " window.__viserMutable.requestRender(); if (performance.now() - t0 < s * 1000)"
           " requestAnimationFrame(f); else done((info.frame - f0) / ((performance.now() - t0) / 1000)); }"
           " requestAnimationFrame(f); })")


def run(figure_name: str = "poda_quadruped", seconds: float = 4.0) -> list[tuple[str, float, float]]:
    """(part put away, frames drawn per s, browser CPU ms a frame drawn) per row."""
    from playwright.sync_api import sync_playwright

    from poda_hw.figure.loader import load_figure
    from poda_hw.live.inbox import Inbox
    from poda_hw.locomotion.engine import Engine
    from poda_hw.studio import server

    figure = load_figure(figure_name)
    engine = Engine(figure, gait="walk", path="straight:50", speed=0.04, rate_hz=50, kinematic=True, block_frames=16)
    latest: list = [None]
    studio = server.Studio(figure, Inbox(), lambda: "", gaits=["walk"], postures=[], speed_mps=0.05, period_s=1.2,
                           duty=0.75, port=0, outlook=lambda: latest[0])
    fed, stop = threading.Event(), threading.Event()
    fed.set()

    def feed() -> None:
        due = time.monotonic()
        while not stop.is_set():
            if fed.is_set():
                studio.latest = engine.step()
                latest[0] = engine.outlook()
            due += 1.0 / 50
            time.sleep(max(0.0, due - time.monotonic()))

    view, diagram_hz = studio.view, server.DIAGRAM_HZ
    steps = [("nothing (the whole view, live)", lambda: None),
             ("the grid", lambda: setattr(view.grid, "visible", False)),
             ("the footprints and the path", lambda: (setattr(view.footprints_cloud, "visible", False),
                                                      setattr(view.path_cloud, "visible", False))),
             ("the section boxes", lambda: setattr(view.sections, "visible", False)),
             ("the cylinders (links, support, footholds)", lambda: setattr(view.cylinders, "visible", False)),
             ("the spheres (feet, centre of mass)", lambda: setattr(view.spheres, "visible", False)),
             ("the gait diagram's images", lambda: setattr(server, "DIAGRAM_HZ", 1e-9)),
             ("the frames (no message at all)", fed.clear)]
    rows = []
    threading.Thread(target=feed, daemon=True).start()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            try:
                page = browser.new_page(viewport={"width": 1100, "height": 640})
                page.goto(studio.url)
                page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=120_000)
                pids = _descendants(os.getpid())
                for label, put_away in steps:
                    put_away()
                    page.wait_for_timeout(seconds * 1000)
                    c0 = _cpu_s(pids)
                    drawn = page.evaluate(_FORCED, seconds)
                    rows.append((label, drawn, (_cpu_s(pids) - c0) / max(drawn * seconds, 1) * 1e3))
            finally:
                browser.close()
    finally:
        stop.set()
        server.DIAGRAM_HZ = diagram_hz
        studio.close()
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.studio_scene", description=__doc__)
    ap.add_argument("--figure", default="poda_quadruped")
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args(argv)
    rows = run(args.figure, args.seconds)
    print(f"{args.figure}, load average {os.getloadavg()[0]:.1f}\n\n| put away too | frames drawn/s | browser CPU ms "
          "a frame |\n|---|---:|---:|")
    for label, drawn, cpu_ms in rows:
        print(f"| {label} | {drawn:.1f} | {cpu_ms:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
