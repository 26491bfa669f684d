"""`poda studio` with a rig on the emulated Dynamixel bus, driven in a real headless browser: Debian's
Chromium (/usr/bin/chromium, `apt-get install chromium`; .ci/run installs it where it is root) driven
by Playwright (its own browser download is not used). One studio and one browser for the module, the
tests in order: the 3D canvas is not blank (pixel variance), a period typed in the page changes the
frames (each leg's support lasts duty × period), a gait clicked in the page becomes the engine's gait,
E-STOP clicked turns torque off on the bus within 100 ms (the servos' torque register read back, the
time of the torque-off write measured at the servos), Arm turns torque on again and the figure walks.
With PODA_STUDIO_SCREENSHOT set, the page (walking again, the camera following it, the servo panel in
view) is written to docs/img/studio_rig.png."""

from __future__ import annotations

import base64
import collections
import io
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("playwright")

from PIL import Image  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

from poda_hw.cli import studio as studio_cli  # noqa: E402
from poda_hw.studio import server  # noqa: E402
from tests.test_drive import BusWatch, run_cli, slack_rig  # noqa: E402
from tests.test_studio import Opened, until  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
SHOT = Path(__file__).resolve().parents[1] / "docs" / "img" / "studio_rig.png"
#: the frame rate (Hz): low, so that a loaded machine (CI, helpers' suites) keeps the stream's slots
RATE_HZ = 25
#: the period typed in the page (s; the run starts at 2.5)
NEW_PERIOD_S = 2.0
#: Chromium's WebGL in software (SwiftShader): no GPU in CI
BROWSER_ARGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--disable-gpu-compositing"]   # the page composited in software (faster here)

pytestmark = [pytest.mark.studio, pytest.mark.dynamixel, pytest.mark.slow, pytest.mark.realtime,
              pytest.mark.skipif(not CHROMIUM.exists(),
                                 reason="no /usr/bin/chromium: the browser tests need Debian's chromium "
                                        "(apt-get install chromium; .ci/run installs it as root); playwright's "
                                        "own browser is not used")]


class Run:
    """The studio under test: its Studio, the bus watched, the frames handed out (index, t, contact),
    the page."""

    def __init__(self, studio, watch: BusWatch, frames: collections.deque, page, ended: dict):
        self.studio, self.watch, self.frames, self.page, self.ended = studio, watch, frames, page, ended
        self.before_estop = None        # the gait walked when E-STOP was clicked

    def __repr__(self) -> str:      # what an assertion shows: how the run went
        return f"<studio {self.studio.status()}; {self.ended or 'running'}>"

    @property
    def servos(self) -> list:
        return [s for bus in self.watch.buses for s in bus.servos]

    def torque(self) -> set[bool]:
        """The servos' torque, read from their registers (the emulated bus's side)."""
        return {s.torque_enabled for s in self.servos}

    def goals(self, seconds: float) -> set[tuple[int, ...]]:
        out = set()
        for _ in range(int(seconds / 0.02)):
            out.add(tuple(s.goal_ticks for s in self.servos))
            time.sleep(0.02)
        return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("studio_browser")
    with pytest.MonkeyPatch.context() as mp:
        watch = BusWatch(mp)
        frames: collections.deque = collections.deque(maxlen=2000)
        tap = server.Studio.tap

        def tapped(self, source):
            for frame in tap(self, source):
                frames.append((frame.index, frame.t, np.asarray(frame.contact).copy()))
                yield frame
        mp.setattr(server.Studio, "tap", tapped)
        opened = Opened(mp)
        signals: list = []
        session = studio_cli.session

        def kept(args, sig, cls, **kw):
            signals.append(sig)
            return session(args, sig, cls, **kw)
        mp.setattr(studio_cli, "session", kept)
        ended: dict = {}

        def serve():
            ended["code"], ended["err"] = run_cli(
                ["studio", "servo_quadruped", "--rig", slack_rig(tmp), "--port", "emulated", "--period", "2.5",
                 "--rate", str(RATE_HZ), "--soft-start", "0.2", "--preflight", "1", "--http", "127.0.0.1:0",
                 "--seconds", "300"])
        t = threading.Thread(target=serve, daemon=True)   # Signals installs no handler off the main thread
        t.start()
        assert until(lambda: opened.studios and watch.torque_on.is_set() or "code" in ended, 120), ended
        assert "code" not in ended, ended
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=BROWSER_ARGS)
            try:
                page = browser.new_page(viewport={"width": 960, "height": 600})
                page.set_default_timeout(60_000)             # a loaded machine's software WebGL page is slow
                page.goto(opened.studios[0].url)
                page.get_by_role("button", name="E-STOP").wait_for(state="visible")
                yield Run(opened.studios[0], watch, frames, page, ended)
            finally:
                browser.close()
                signals[0].note(signal.SIGTERM)          # as the handler would: the run ends, torque off
                t.join(30)
        assert ended.get("code") == 143, ended.get("err")


def test_the_3d_canvas_is_not_blank(run):
    run.page.locator("canvas").first.wait_for(state="attached")
    run.page.wait_for_timeout(1500)                       # a few frames drawn
    rects = run.page.evaluate("[...document.querySelectorAll('canvas')].map(c => { const r = "
                              "c.getBoundingClientRect(); return [r.width * r.height, r.x, r.y, r.width, r.height]; })")
    _, x, y, w, h = max(rects)                            # the 3D view's (three.js has a 0 × 0 one too)
    assert w > 100 and h > 100, rects
    page = screenshot(run.page)
    pixels = np.asarray(page.convert("L").crop((int(x), int(y), int(x + w), int(y + h))), dtype=float)
    assert pixels.var() > 20.0, pixels.var()                # a blank canvas is one colour


def screenshot(page) -> Image.Image:
    """The page as the browser draws it, through the DevTools protocol: Playwright's own screenshot
    waits for the fonts first, which a loaded machine's software WebGL page can take past any timeout."""
    cdp = page.context.new_cdp_session(page)
    try:
        data = cdp.send("Page.captureScreenshot", {"format": "png"})["data"]
    finally:
        cdp.detach()
    return Image.open(io.BytesIO(base64.b64decode(data)))


#: a style hiding the page's notifications: viser's "Software WebGL rendering detected" toast, which
#: headless Chromium (WebGL in SwiftShader) gets, covers the view's top left
NO_TOASTS = "[class*='mantine-Notification'] { display: none !important; }"
#: the documentation's screenshots: the page's size (px) beside the panel (~385 px on the right)
DOC_VIEWPORT = {"width": 1280, "height": 900}


def doc_shot(page, studio, path: Path, nearer: float = 0.6) -> None:
    """The page written to `path` for docs/studio.md: at DOC_VIEWPORT, the camera following the body
    (the View folder's `Follow`) from `nearer` × its usual offset, the notifications hidden; the
    page's size, the camera's offset and Follow put back after (a Follow camera stays where it was)."""
    size, offset, follow = page.viewport_size, studio.view.camera_offset_m, studio.panels.follow.value
    page.set_viewport_size(DOC_VIEWPORT)
    studio.view.camera_offset_m = nearer * offset
    studio.panels.follow.value = True
    style = page.add_style_tag(content=NO_TOASTS)
    try:
        page.wait_for_timeout(3000)                          # a few frames drawn from the camera there
        screenshot(page).save(path)
    finally:
        style.evaluate("s => s.remove()")
        studio.panels.follow.value = follow
        studio.view.camera_offset_m = offset
        page.set_viewport_size(size)


def _support_s(frames: list, leg: int, after: int) -> list[float]:
    """The lengths (s) of leg `leg`'s complete support phases in `frames` that began after frame `after`."""
    out, began = [], None
    for (k, t, c), (_, _, c_next) in zip(frames, frames[1:]):
        if k > after and not c[leg] and c_next[leg]:
            began = t
        elif began is not None and c[leg] and not c_next[leg]:
            out.append(t - began)
            began = None
    return out


def test_a_period_typed_in_the_page_changes_the_frames(run):
    field = run.page.get_by_label("Period (s)")
    field.fill(str(NEW_PERIOD_S))
    field.press("Enter")
    assert until(lambda: abs(_timing(run).period_s - NEW_PERIOD_S) < 1e-9, 60), \
        (run, run.studio.panels.message.content)
    since = run.frames[-1][0]
    g = _timing(run)
    expected_s = g.duty * g.period_s
    # from the third support on, within six: a new period reaches each leg at its next mid-stance and the
    # phase shift stretches or squeezes the supports on the way (the engine's state, read above, runs a
    # block and the apart child's look-ahead ahead of the frames seen; where the change lands in the
    # cycle sets how long the shift lasts: the second and third supports were 1.36-1.40 s in some runs)
    tol_s = 2.5 / RATE_HZ                                                     # to a frame or two

    def settled() -> bool:
        s = _support_s(list(run.frames), 0, since)
        return len(s) >= 6 or (len(s) >= 3 and abs(s[-1] - expected_s) <= tol_s)
    assert until(settled, 90)
    support = _support_s(list(run.frames), 0, since)
    assert abs(support[-1] - expected_s) <= tol_s, (support, expected_s)


def _timing(run: Run):
    """The engine's state now (its process's latest: the session's `_Now`): its gait's timing."""
    return run.studio.status.__self__.state()


def test_a_gait_clicked_in_the_page_becomes_the_engine_s_gait(run):
    assert "gait walk" in run.studio.status()
    assert not run.ended, run
    run.page.get_by_role("button", name="trot", exact=True).click(no_wait_after=True)
    assert until(lambda: "gait trot" in run.studio.status(), 20), run


def test_e_stop_clicked_turns_torque_off_on_the_bus_within_100_ms(run):
    assert run.torque() == {True}
    run.before_estop = _timing(run)
    run.page.evaluate(STAMP_CLICK)
    called = time.perf_counter()
    run.page.get_by_role("button", name="E-STOP").click(no_wait_after=True)
    assert until(lambda: run.watch.torque_off_at is not None, 10)
    clicked_ms = run.page.evaluate("window.podaClickedMs")
    wall_minus_perf_s = time.time() - time.perf_counter()           # one clock for the page and the bus
    took_s = run.watch.torque_off_at + wall_minus_perf_s - clicked_ms / 1e3
    print(f"E-STOP: the click in the page to the torque-off write at the servos {took_s * 1e3:.0f} ms "
          f"(from Playwright's click call, its actionability waits included: "
          f"{(run.watch.torque_off_at - called) * 1e3:.0f} ms)", file=sys.__stderr__)   # run_cli has sys.stdout
    assert -0.002 < took_s <= 0.1                                    # Date.now() is to the ms
    assert until(lambda: run.torque() == {False}, 2)
    assert until(lambda: "disarmed" in run.studio.status(), 5)
    time.sleep(0.5)
    assert run.torque() == {False}                              # and it stays off: the page and bus kept


#: the page notes when E-STOP is clicked (Date.now(), ms: the system clock, as Python's time.time())
STAMP_CLICK = """() => {
    const b = [...document.querySelectorAll('button')].find(b => b.textContent.trim() === 'E-STOP');
    b.addEventListener('click', () => { window.podaClickedMs = Date.now(); }, {capture: true});
}"""


def test_arm_turns_torque_on_and_walks_again(run):
    run.watch.torque_on.clear()
    run.watch.torque_off_at = None
    run.page.get_by_role("button", name="Arm", exact=True).click(no_wait_after=True)
    assert run.watch.torque_on.wait(30), run.studio.panels.message.content
    assert until(lambda: run.torque() == {True}, 5)
    assert until(lambda: "walking" in run.studio.status(), 20), run.studio.status()
    now, before = _timing(run), run.before_estop                  # the settings walked at the E-STOP
    assert (now.gait, now.period_s, now.duty, now.gait_speed_mps) == (before.gait, before.period_s, before.duty,
                                                                      before.gait_speed_mps)
    assert len(run.goals(1.0)) > 5                               # the goals move: walking on the bus
    if os.environ.get("PODA_STUDIO_SCREENSHOT"):                 # the servo panel in view: the folders above shut
        run.page.set_viewport_size(DOC_VIEWPORT)
        for folder in ("Drive", "Gait timing", "View", "Physics"):
            run.page.get_by_text(folder, exact=True).first.click()
        run.page.get_by_text("Servos", exact=True).first.evaluate("e => e.scrollIntoView({block: 'start'})")
        doc_shot(run.page, run.studio, SHOT)
