"""The studio's E-STOP, click → torque off on the bus (issue 19: ≤ 100 ms), and where the time goes.

`poda studio servo_quadruped --rig dxl_quadruped --port emulated --rate 25` (the browser test's run: a
1 s bus watchdog, tests/test_drive.slack_rig) with its page in a headless Chromium of its own process
(bench/browser.py); E-STOP clicked `--clicks` times, Arm between (then the walk again, a random
0.3-1.3 s: the clicks fall anywhere in a frame's slot). Each click's steps, on the system clock (s
after the click, the page's Date.now(), to the ms):

- `posted`: the page's main thread hands the click's message to viser's websocket worker (its first
  message after the click); `recv`: the server's first message received after the click (its
  deserialization, in viser's event loop);
- `ws`: the click's message handled by viser's event loop (`GuiApi._handle_gui_updates`);
- `handler`: the E-STOP callback entered (`Panels.estop_clicked`, before it: `Panels.send`);
- `cut`: the stream's E-STOP entered in whatever thread calls it (`Stream.estop`; absent on code without
  it), and `raised`: `EStop` made (where the stream's frame loop notices it);
- `close`: the stream's close entered;
- `torque_off`: the first torque-off write taken by an emulated servo (its register write).

`--burners N`: N CPU burners (`python3 -c 'while 1: pass'`, nice 0) run meanwhile; `--realtime P`: the
stream under --realtime P, and so (P ≥ 3) the page's threads real-time too (cli/_session.py).

    python -m bench.estop [--clicks 20] [--burners 2] [--realtime 10] [--out bench/results.json]
    # writes "studio_estop[_burnersN][_realtimeP]"
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import io
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from . import jsonout
from .browser import Browser

ARGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-gpu-compositing"]
TARGET_S = 0.1
STEPS = ("posted", "recv", "ws", "handler", "cut", "raised", "close", "torque_off")
#: the page notes each click of E-STOP and the first message its main thread then hands the websocket's
#: worker (viser's client sends from a Web Worker) (Date.now(), ms)
_STAMP = """() => {
    const b = [...document.querySelectorAll('button')].find(b => b.textContent.trim() === 'E-STOP');
    b.addEventListener('click', () => { window.podaClickedMs = Date.now(); window.podaPostedMs = null; },
                       {capture: true});
    if (!window.podaPostWrapped) {
        window.podaPostWrapped = true;
        const post = Worker.prototype.postMessage;
        Worker.prototype.postMessage = function (m, t) {
            if (m && m.type === 'send' && window.podaPostedMs === null) window.podaPostedMs = Date.now();
            return post.call(this, m, t);
        };
    }
}"""


def _until(cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return bool(cond())


class _Stamps:
    """The first time.time() of each step since `armed()` (a click's: the later ones of a step kept out)."""

    def __init__(self) -> None:
        self.at: dict[str, float] = {}
        self.torque_on = threading.Event()

    def note(self, step: str) -> None:
        self.at.setdefault(step, time.time())


def _hook(stamps: _Stamps, watched: list) -> list:
    """Patch the steps' functions (module doc) to note their times; the (owner, name, original) to undo."""
    import viser._gui_api as gui_api
    import viser.infra._messages as messages

    from poda_hw.bridge import stream
    from poda_hw.cli import _drivers as drivers_cli
    from poda_hw.live import performer
    from poda_hw.studio import panels, server
    undo = []

    def patch(owner, name, make):
        original = getattr(owner, name)
        undo.append((owner, name, vars(owner).get(name, original)))   # a classmethod as it was
        setattr(owner, name, make(original))

    def on_entry(step):
        def make(original):
            if inspect.iscoroutinefunction(original):     # viser awaits it in its event loop: kept so
                async def awaited(*a, **kw):
                    stamps.note(step)
                    return await original(*a, **kw)
                return awaited

            def entered(*a, **kw):
                stamps.note(step)
                return original(*a, **kw)
            return entered
        return make

    def ws(original):
        async def handled(self, client_id, message):
            stamps.note("ws")
            return await original(self, client_id, message)
        return handled
    patch(gui_api.GuiApi, "_handle_gui_updates", ws)

    def received(original):
        def deserialize(cls, raw):
            stamps.note("recv")
            return original.__func__(cls, raw)
        return classmethod(deserialize)
    patch(messages.Message, "deserialize", received)
    if hasattr(panels.Panels, "estop_clicked"):
        patch(panels.Panels, "estop_clicked", on_entry("handler"))
    else:
        def send(original):
            def sent(self, kind, *a):
                if kind == "estop":
                    stamps.note("handler")
                return original(self, kind, *a)
            return sent
        patch(panels.Panels, "send", send)
    if hasattr(stream.Stream, "estop"):
        patch(stream.Stream, "estop", on_entry("cut"))
    patch(stream.Stream, "close", on_entry("close"))

    def made(original):
        def init(self, source):
            stamps.note("raised")
            original(self, source)
        return init
    patch(performer.EStop, "__init__", made)

    def studio(original):
        class Watched(original):  # type: ignore[misc, valid-type]
            def __init__(self, *a, **kw):
                super().__init__(*a, **kw)
                watched.append(self)
        return Watched
    patch(server, "Studio", studio)

    def bus(original):
        def built(*a, **kw):
            b = original(*a, **kw)
            for s in b.servos:
                addr, write = s.model.reg("torque_enable").addr, s.bus_write

                def bus_write(a_, data, write=write, addr=addr):
                    if a_ == addr:
                        if data[0] == 1:
                            stamps.torque_on.set()
                        else:
                            stamps.note("torque_off")
                    return write(a_, data)
                s.bus_write = bus_write
            return b
        return built
    patch(drivers_cli, "emulated_bus", bus)
    return undo


def _click(page: Browser, studios: list, stamps: _Stamps, clicks: int, rows: list, ended: threading.Event,
           failed: list, priority: int = 0) -> None:
    """The page's side, in a thread (the CLI keeps the main thread for its signals); what stopped it
    early in `failed`; `priority` > 0: real-time as the page's own threads are then (cli/_session.py)."""
    from poda_hw.bridge.scheduling import realtime
    realtime(priority)
    try:
        if not _until(lambda: studios and stamps.torque_on.is_set(), 300):
            return
        page.goto(studios[0].url)
        page.wait_button("E-STOP")
        page.wait_for_timeout(3000)
        for _ in range(clicks):
            time.sleep(random.uniform(0.3, 1.3))
            page.evaluate(_STAMP)
            stamps.at.clear()
            page.click_button("E-STOP")
            if not _until(lambda: "torque_off" in stamps.at, 10):
                failed.append("no torque off within 10 s of a click")
                break
            t_click, t_posted = (t / 1000.0 if t else None for t in
                                 page.evaluate("[window.podaClickedMs, window.podaPostedMs]"))
            if stamps.at["torque_off"] < t_click:
                failed.append("torque went off before the click: the stream had stopped itself")
                break
            rows.append({step: stamps.at[step] - t_click for step in STEPS if step in stamps.at}
                        | ({"posted": t_posted - t_click} if t_posted else {}))
            if not _until(lambda: "disarmed" in studios[0].status(), 10):
                failed.append("not disarmed within 10 s of a click")
                break
            stamps.torque_on.clear()
            page.click_button("Arm")
            if not (stamps.torque_on.wait(60) and _until(lambda: "walking" in studios[0].status(), 30)):
                failed.append("not walking again within 90 s of Arm")
                break
    except Exception as e:  # noqa: BLE001 - said in the result
        failed.append(f"{type(e).__name__}: {e}")
    finally:
        if not ended.is_set():
            os.kill(os.getpid(), signal.SIGTERM)       # the run's end (after E-STOP it keeps the page)


def run(clicks: int = 20, burners: int = 0, priority: int = 0) -> dict:
    """`priority` > 0: the studio's stream under --realtime at it (and so its page's threads)."""
    from poda_hw.bridge.rig import resolve_rig
    from poda_hw.cli import main as poda
    from poda_hw.cli._session import page_priority
    stamps, studios, rows, failed = _Stamps(), [], [], []
    ended = threading.Event()
    undo = _hook(stamps, studios)
    procs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(burners)]
    err = io.StringIO()
    try:
        with tempfile.TemporaryDirectory() as tmp, Browser(ARGS, (960, 600)) as page:
            rig = Path(tmp) / "dxl_quadruped.toml"       # the browser test's: a 1 s bus watchdog
            rig.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 1000"))
            thread = threading.Thread(target=_click, args=(page, studios, stamps, clicks, rows, ended, failed,
                                                                 page_priority(argparse.Namespace(realtime=priority),
                                                                               True)),
                                      daemon=True)
            thread.start()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    code = poda(["studio", "servo_quadruped", "--rig", str(rig), "--port", "emulated", "--period",
                                 "2.5", "--rate", "25", "--soft-start", "0.2", "--preflight", "1", "--http",
                                 "127.0.0.1:0", "--seconds", "900", "--realtime", str(priority)])
            finally:
                ended.set()
            thread.join(30)
    finally:
        for p in procs:
            p.kill()
            p.wait()
        for owner, name, original in undo:
            setattr(owner, name, original)
    took = np.array([r["torque_off"] for r in rows])
    steps = {step: float(np.median([r[step] for r in rows if step in r])) for step in STEPS
             if any(step in r for r in rows)}
    return dict(clicks=len(rows), burners=burners, realtime=priority, exit=code, failed=failed,
                stderr_tail=err.getvalue().splitlines()[-5:],
                median_s=float(np.median(took)) if len(took) else float("nan"),
                max_s=float(took.max()) if len(took) else float("nan"),
                over_target=int((took > TARGET_S).sum()), steps_median_s=steps, rows=rows,
                load_average=list(os.getloadavg()), target_s=TARGET_S)


def table(r: dict) -> list[str]:
    return [f"E-STOP clicked in the page → torque off on the emulated bus, {r['clicks']} clicks, {r['burners']} CPU "
            f"burners, load average {r['load_average'][0]:.1f}: median {r['median_s'] * 1e3:.0f} ms, max "
            f"{r['max_s'] * 1e3:.0f} ms, {r['over_target']} over {r['target_s'] * 1e3:.0f} ms",
            "steps (ms after the click, medians): " + ", ".join(f"{k} {v * 1e3:.1f}"
                                                                for k, v in r["steps_median_s"].items())]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.estop", description=__doc__)
    ap.add_argument("--clicks", type=int, default=20)
    ap.add_argument("--burners", type=int, default=0)
    ap.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                    help="the stream under --realtime PRIORITY (and the page's threads real-time: ≥ 3)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    args = ap.parse_args(argv)
    r = run(args.clicks, args.burners, args.realtime)
    print("\n".join(table(r)))
    out = Path(args.out)
    results = json.loads(out.read_text()) if out.exists() else {}
    results["studio_estop" + (f"_burners{args.burners}" if args.burners else "")
            + (f"_realtime{args.realtime}" if args.realtime else "")] = r
    out.write_text(jsonout.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
