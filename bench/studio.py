"""The studio's benchmark (issue 19), in the headless browser (Debian's Chromium driven by Playwright,
software WebGL: SwiftShader): `poda studio FIGURE --rate 50` without a rig, the page open.

- display: the page's animation frames per second (requestAnimationFrame over `window_s`; an empty
  page's first, the browser's own ceiling on this machine), the frames the page's WebGL renderer drew
  (three.js `renderer.info.render.frame`: viser renders on demand, when a message changed the
  scene) and the browser's CPU time per frame drawn (its processes' user + system time, all of
  them: the page, SwiftShader's GPU process), and the view's updates per second (a frame drawn by
  the studio's display thread); the page shows min(drawn, updates) new frames a second — the
  target ≥ 30 with the PODA animal; `dpr` sets the page's pixel ratio (viser's `fixedDpr`);
- change → first new frame on screen: a key pressed in the page (ArrowUp: a `speed` command) →
  the command taken by the performer (the recording's commands table: the frame k it took effect
  before) → the view drawing frame k (server clock) → that drawing drawn by the page: the scene's
  server-to-page delivery measured alone (a scene node moved as the view moves its meshes → its
  three.js object seen moved after the page's frame, polled every animation frame: the frame that
  drew it drawn; its composition onto the screen, at most a vsync, not counted); a line put in the
  message line → seen in the page's text is measured too (React's commit after the frame: a frame
  more). Target ≤ 100 ms. Where it goes is kept: press → command taken, → frame k drawn (the frames
  computed ahead, poda_hw.live.apart's AHEAD_S, and the command's preparation lead,
  poda_hw.live.performer), → on screen; the display's part of it (frame k given to the studio →
  drawn by its view, → drawn by the page) on its own; and each press's steps (bench/studio_trace.py:
  the inbox's arrival, the child's preparation submitted, prepared, adopted before frame k, k computed
  by the child, taken by the parent, drawn) with the gaps between frames the parent took.
- `--rig RIG`: the studio on that rig's emulated buses (`--realtime 10`; the browser under nice 10);
  `--no-page`: no browser, each press a `speed` command put in the studio's inbox (the performer's
  path alone; results.json's `studio_no_page`, `studio_rig_no_page`).

    python -m bench.studio [--figure poda_quadruped] [--changes 5] [--window 5]   # writes results.json's "studio"
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from . import jsonout
from .browser import Browser
from .studio_trace import Trace, breakdown

#: the tests' browser, its page composited in software: SwiftShader's GL compositing cost the page
#: ~25 ms a frame even with nothing drawn (an empty page 43 frames/s, 60 without; docs/studio.md)
ARGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-gpu-compositing"]
#: the steps of a press's path (bench/studio_trace.py), s after the press, and what they count
STEPS = ("arrival", "queued", "submitted", "prepared", "adopted", "computed", "handed", "drawn", "cost_s", "tries",
         "child_ahead_frames")
FPS_TARGET = 30.0
CHANGE_TARGET_S = 0.1
_RAF_RATE = ("s => new Promise(done => { let n = 0; const t0 = performance.now();"
             " function f() { n++; if (performance.now() - t0 < s * 1000) requestAnimationFrame(f);"
             " else done(n / ((performance.now() - t0) / 1000)); } requestAnimationFrame(f); })")
#: Date.now() once the page's three.js object of the bench's node is at x = the argument (polled every
#: animation frame, after the page's own callback: the frame that drew it was drawn)
_MOVED = ("x => { const o = window.__viserMutable.nodeRefFromName['/bench/delivery'];"
          " return o !== undefined && Math.abs(o.position.x - x) < 1e-6 && Date.now(); }")
#: [animation frames/s, frames the renderer drew per s] over s seconds
_DRAWN_RATE = ("s => new Promise(done => { const info = window.__viserTestpoints.rendererInfo.render;"
               " const f0 = info.frame; let n = 0; const t0 = performance.now(); function f() { n++;"
               " if (performance.now() - t0 < s * 1000) requestAnimationFrame(f); else { const dt ="
               " (performance.now() - t0) / 1000; done([n / dt, (info.frame - f0) / dt]); } }"
               " requestAnimationFrame(f); })")
#: the page notes each key pressed (Date.now(), ms: the system clock, as time.time())
_STAMP_KEYS = ("() => document.addEventListener('keydown', () => { window.podaPressedMs = Date.now(); },"
               " {capture: true})")


def _cpu_s(pids: list[int]) -> float:
    """The user + system CPU time (s) of the processes `pids` (those gone count nothing)."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


def _browse(seen: dict, studios: list, commands: deque, drawn: deque, changes: int, window_s: float,
            dpr: float | None, ended: threading.Event, niced: bool = False) -> None:
    """The page's side (a thread: the CLI keeps the main thread for its signals), the browser driven in
    a process of its own (bench/browser.py: Playwright's client not in the studio's process, nor its
    GIL); `niced`: the browser under nice 10."""
    t_end = time.monotonic() + 300
    while not studios and time.monotonic() < t_end:
        time.sleep(0.1)
    studio = studios[0]
    while not drawn and time.monotonic() < t_end:   # the browser's start-up not at the stream's (a rig's watchdog)
        time.sleep(0.1)
    time.sleep(1.0)
    # niced: a rig's stream beside it (the browser's start-up starved the frame source a second)
    try:
        with Browser(ARGS, (1100, 640), nice=10 if niced else 0) as page:
            # beside a rig's real-time stream, this thread (its calls hold the studio's interpreter lock
            # a moment) real-time as the page's own threads are (cli/_session.py), once the browser's
            # process is made (it would inherit it)
            from poda_hw.bridge.scheduling import realtime
            from poda_hw.cli._session import PAGE_PRIORITY
            realtime(PAGE_PRIORITY if niced else 0)
            seen["blank_fps"] = page.evaluate(_RAF_RATE, 2.0)    # what the browser draws of an empty page
            page.goto(studio.url + ("" if dpr is None else ("&" if "?" in studio.url else "?") + f"fixedDpr={dpr}"))
            page.wait_button("E-STOP", 120_000)
            page.wait_for_timeout(4000)                       # its shaders compiled
            seen["t_measured"] = time.time()
            pids = page.browser_pids()
            n0, t0, c0 = studio.view.frames_drawn, time.perf_counter(), _cpu_s(pids)
            seen["page_fps"], seen["drawn_fps"] = page.evaluate(_DRAWN_RATE, window_s)
            elapsed_s = time.perf_counter() - t0
            seen["view_fps"] = (studio.view.frames_drawn - n0) / elapsed_s
            seen["cpu_ms_per_drawn"] = (_cpu_s(pids) - c0) / max(seen["drawn_fps"] * elapsed_s, 1) * 1e3
            page.mouse_click(300, 320)                         # the focus on the view, out of any field
            page.evaluate(_STAMP_KEYS)
            # a scene node of no size below the ground, moved as the view moves its meshes (one atomic
            # message, flushed): seen moved by the page's three.js object after the frame that drew it
            node = studio.server.scene.add_frame("/bench/delivery", show_axes=False, position=(0.0, 0.0, -1.0))
            rows = []
            for i in range(changes):
                marker = f"bench delivery {i}"
                t_said = time.time()
                studio.say(marker)
                t_seen = page.wait_for_function("s => document.body.innerText.includes(s) && Date.now()",
                                                marker) / 1000.0
                page.wait_for_timeout(200)
                t_moved = time.time()
                with studio.server.atomic():
                    node.position = (float(i + 1), 0.0, -1.0)
                t_shown = page.wait_for_function(_MOVED, i + 1) / 1000.0
                n_before = len(commands)
                page.press("ArrowUp" if i % 2 == 0 else "ArrowDown")
                t_press = page.evaluate("window.podaPressedMs") / 1000.0    # the page's clock: no pipe in it
                t_taken = k = None
                while time.time() < t_press + 30:
                    if len(commands) > n_before:
                        t_taken, k = commands[n_before]
                        break
                    time.sleep(0.002)
                t_drawn = next((t for t, idx in list(drawn) if k is not None and idx >= k and t >= t_press), None)
                while k is not None and t_drawn is None and time.time() < t_press + 30:
                    time.sleep(0.002)
                    t_drawn = next((t for t, idx in list(drawn) if idx >= k and t >= t_press), None)
                if t_taken is not None and t_drawn is not None:
                    rows.append({"t_press": t_press, "taken_s": t_taken - t_press, "drawn_s": t_drawn - t_press,
                                 "delivery_s": t_seen - t_said, "scene_delivery_s": t_shown - t_moved,
                                 "view_s": t_drawn - t_taken})
                page.wait_for_timeout(1500)
            seen["rows"] = rows
            page.click_button("E-STOP")
    finally:
        if not ended.is_set():                   # the run's end (after E-STOP the studio keeps the page)
            os.kill(os.getpid(), signal.SIGTERM)


def _press_direct(seen: dict, studios: list, commands: deque, drawn: deque, changes: int,
                  ended: threading.Event, rig: bool = False) -> None:
    """No page: each press a `speed` command put in the studio's inbox as its panel puts it (source
    `studio`), 1.5 s apart — the performer's path alone, no browser in the process."""
    from poda_hw.bridge.scheduling import realtime
    from poda_hw.cli._session import PAGE_PRIORITY
    from poda_hw.live.commands import Command
    realtime(PAGE_PRIORITY if rig else 0)      # as the page's threads are beside a rig's stream
    t_end = time.monotonic() + 300
    while not (studios and drawn) and time.monotonic() < t_end:
        time.sleep(0.1)
    time.sleep(2.0)
    seen["t_measured"] = time.time()
    rows = []
    for i in range(changes):
        n_before = len(commands)
        t_press = time.time()
        studios[0].bench_inbox.put(Command.make("speed", 0.033 if i % 2 == 0 else 0.03), "studio")
        while len(commands) <= n_before and time.time() < t_press + 30:
            time.sleep(0.002)
        if len(commands) > n_before:
            t_taken, k = commands[n_before]
            t_drawn = None
            while t_drawn is None and time.time() < t_press + 30:
                t_drawn = next((t for t, idx in list(drawn) if idx >= k and t >= t_press), None)
                time.sleep(0.002)
            if t_drawn is not None:
                rows.append({"t_press": t_press, "taken_s": t_taken - t_press, "drawn_s": t_drawn - t_press,
                             "delivery_s": float("nan"), "scene_delivery_s": float("nan"),
                             "view_s": t_drawn - t_taken})
        time.sleep(1.5)
    seen["rows"] = rows
    if not ended.is_set():
        os.kill(os.getpid(), signal.SIGINT)        # the controlled stop


def run(figure: str = "poda_quadruped", changes: int = 5, window_s: float = 5.0, dpr: float | None = None,
        rig: str | None = None, page: bool = True) -> dict:
    """The measures (see the module doc), medians over `changes` key presses; `rig`: the studio on that
    rig's emulated buses (`--rig RIG --port emulated`); `page`: False, no browser (the presses put in
    the inbox: `_press_direct`)."""
    from poda_hw.bridge import recording  # here: `python -m bench` imports this module for its table
    from poda_hw.cli import main as poda
    from poda_hw.studio import server
    studios: list = []
    commands: deque = deque()                # (time.time() the parent heard it, frame k)
    drawn: deque = deque(maxlen=5000)        # (time.time(), frame index) of each frame the view drew
    cls, add = server.Studio, recording.Recorder.add_command

    class Watched(cls):  # type: ignore[misc, valid-type]
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.bench_inbox = a[1] if len(a) > 1 else kw["inbox"]
            update = self.view.update

            def timed(frame, outlook=None):
                update(frame, outlook)
                drawn.append((time.time(), frame.index))
            self.view.update = timed
            studios.append(self)

    def heard(self, index, source, command_json):
        if source == "studio":
            commands.append((time.time(), int(index)))
        add(self, index, source, command_json)

    seen: dict = {}
    ended = threading.Event()
    fd, trace_path = tempfile.mkstemp(prefix="poda-studio-trace-")
    os.close(fd)
    trace = Trace(trace_path)
    trace.install()
    err = io.StringIO()                      # the studio's stderr: its last lines kept when it fails
    server.Studio, recording.Recorder.add_command = Watched, heard
    thread = (threading.Thread(target=_browse, args=(seen, studios, commands, drawn, changes, window_s, dpr, ended,
                                                     rig is not None), daemon=True) if page else
              threading.Thread(target=_press_direct, args=(seen, studios, commands, drawn, changes, ended,
                                                              rig is not None),
                               daemon=True))
    thread.start()
    try:
        with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stderr(err), \
                contextlib.redirect_stdout(io.StringIO()):
            code = poda(["studio", figure, "--rate", "50", "--http", "127.0.0.1:0", "--seconds", "600",
                         "--record", os.path.join(tmp, "bench.npz"),
                         *([] if rig is None else ["--rig", rig, "--port", "emulated", "--realtime", "10"])])
    finally:
        ended.set()
        server.Studio, recording.Recorder.add_command = cls, add
        trace.uninstall()
    thread.join(30)
    rows = seen.get("rows", [])
    events = trace.read()
    if not os.environ.get("PODA_BENCH_KEEP_TRACE"):
        os.unlink(trace.path)
    for r in rows:
        r["steps"] = breakdown(events, r["t_press"])
        r["steps"]["drawn"] = r["drawn_s"]
    # the display's steadiness: the gaps (ms) between frames the parent took from the child, from the
    # first measure of the page on (its start-up left out), and the longest in the second after each press
    t_handed = np.array([t for t, step, _ in events if step == "handed"])
    t_handed = t_handed[t_handed >= seen.get("t_measured", 0.0)]
    handed = np.diff(t_handed) * 1e3
    after_press = [float(handed[(t_handed[1:] >= r["t_press"]) & (t_handed[1:] < r["t_press"] + 1.0)].max(initial=0))
                   for r in rows]
    gaps = dict(p50=float(np.median(handed)), p99=float(np.percentile(handed, 99)), max=float(handed.max()),
                over_60=int((handed > 60).sum()), frames=len(t_handed),
                after_press_max=float(np.median(after_press)) if after_press else float("nan")) if len(handed) else {}
    # the whole run's gaps over 80 ms (the browser's start and the page's connection included: s since
    # the second frame, ms), counted and the longest kept — the first frame is taken before the soft
    # start, the second after its ramp (the "1025 ms gap as the page connected" of session 10 was it)
    every = np.array([t for t, step, _ in events if step == "handed"])[1:]
    long = [(float(t - every[0]), float(g)) for t, g in zip(every[1:], np.diff(every) * 1e3) if g > 80]
    gaps["over_80_all"] = len(long)
    gaps["longest"] = sorted(long, key=lambda tg: -tg[1])[:8]      # (s, ms), the eight longest
    gaps["ahead_waits_s"] = [float(rest[1]) for _, step, rest in events if step == "ahead_wait"]
    steps = {key: float(np.median([r["steps"][key] for r in rows if key in r["steps"]]))
             for key in STEPS if any(key in r["steps"] for r in rows)}
    page_fps, view_fps, drawn_fps = seen.get("page_fps", 0.0), seen.get("view_fps", 0.0), seen.get("drawn_fps", 0.0)
    blank_fps = seen.get("blank_fps", 0.0)
    med = {key: float(np.median([r[key] for r in rows])) if rows else float("nan")
           for key in ("taken_s", "drawn_s", "delivery_s", "scene_delivery_s", "view_s")}
    # frame k drawn by the view (server clock) → drawn by the page (the scene's delivery: to the end of
    # the page's frame that drew it; its composition onto the screen, a vsync at most, not counted)
    on_screen_s = med["drawn_s"] + med["scene_delivery_s"]
    # the display's part: the command's frame k reached → drawn by the view, → drawn by the page
    display_s = med["view_s"] + med["scene_delivery_s"]
    load = os.getloadavg()
    return dict(figure=figure, rig=rig, exit=code, stderr_tail=err.getvalue().splitlines()[-5:] if code else [],
                dpr=dpr, blank_fps=blank_fps, page_fps=page_fps, drawn_fps=drawn_fps,
                cpu_ms_per_drawn=seen.get("cpu_ms_per_drawn", float("nan")), view_fps=view_fps,
                display_fps=min(drawn_fps, view_fps),
                fps_met=min(drawn_fps, view_fps) >= FPS_TARGET, changes=len(rows), **med,
                on_screen_s=on_screen_s, display_s=display_s, steps=steps, handed_gap_ms=gaps,
                change_met=on_screen_s <= CHANGE_TARGET_S, rows=rows,
                load_average=list(load), targets=dict(fps=FPS_TARGET, change_s=CHANGE_TARGET_S))


def table(r: dict) -> list[str]:
    rig = "no rig" if r.get("rig") is None else f"{r['rig']} on emulated buses"
    return [f"{r['figure']} at 50 frames/s, {rig}, headless Chromium (SwiftShader), pixel ratio "
            f"{r.get('dpr') or 1}, load average {r['load_average'][0]:.1f} on this machine; medians of "
            f"{r['changes']} key presses.", "",
            "| empty page frames/s | page frames/s | drawn frames/s | browser CPU ms a drawn frame | view frames/s "
            "| shown frames/s (≥ 30) | press → command taken ms | → its frame drawn ms | server → page ms "
            "| scene → page drawn ms | → on screen ms (≤ 100) | of which the display's ms |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            f"| {r['blank_fps']:.1f} | {r['page_fps']:.1f} | {r.get('drawn_fps', float('nan')):.1f} "
            f"| {r.get('cpu_ms_per_drawn', float('nan')):.0f} | {r['view_fps']:.1f} | {r['display_fps']:.1f} "
            f"{'met' if r['fps_met'] else 'MISSED'} | {r['taken_s'] * 1e3:.0f} | {r['drawn_s'] * 1e3:.0f} "
            f"| {r['delivery_s'] * 1e3:.0f} | {r.get('scene_delivery_s', float('nan')) * 1e3:.0f} "
            f"| {r['on_screen_s'] * 1e3:.0f} {'met' if r['change_met'] else 'MISSED'} "
            f"| {r.get('display_s', float('nan')) * 1e3:.0f} |", "",
            "press → (ms, medians) " + ", ".join(
                f"{key} {v * 1e3:.0f}" if key not in ("tries", "child_ahead_frames") else f"{key} {v:g}"
                for key, v in r.get("steps", {}).items()),
            "frames taken from the child, gaps (ms) " + ", ".join(f"{key} {v:.0f}" if isinstance(v, float)
                                                                 else f"{key} {v}"
                                                                 for key, v in r.get("handed_gap_ms", {}).items())]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.studio", description=__doc__)
    ap.add_argument("--figure", default="poda_quadruped")
    ap.add_argument("--changes", type=int, default=5)
    ap.add_argument("--window", type=float, default=5.0, help="seconds the page's frame rate is counted over")
    ap.add_argument("--dpr", type=float, default=None, help="the page's pixel ratio (default: the browser's, 1)")
    ap.add_argument("--rig", default=None, help="on this rig's emulated buses (--port emulated); not the studio row")
    ap.add_argument("--no-page", action="store_true", help="no browser: the presses put in the studio's inbox")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    args = ap.parse_args(argv)
    r = run(args.figure, args.changes, args.window, args.dpr, args.rig, not args.no_page)
    print("\n".join(table(r)))
    out = Path(args.out)
    results = json.loads(out.read_text()) if out.exists() else {}
    results["studio" + ("_rig" if args.rig else "") + ("_no_page" if args.no_page else "")] = r
    out.write_text(jsonout.dumps(results))   # as python -m bench writes it
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
