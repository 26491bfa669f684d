"""The studio's view, driving and token in a real headless browser (the set-up of
tests/test_studio_browser.py: Debian's Chromium driven by Playwright, one browser for the module), on a
studio served beyond localhost with its token and no engine behind it — what the page sends is read
from the inbox: without the token the page is refused (no panels, nothing sent); with it, the pad
dragged and the keys pressed send the sliders' speed and turn commands, space a stop and Escape the
e-stop; the gait diagram and the pad are in the page."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("playwright")

from playwright.sync_api import sync_playwright  # noqa: E402

from poda_hw.figure.loader import load_figure  # noqa: E402
from poda_hw.live.inbox import Inbox  # noqa: E402
from poda_hw.studio.server import Studio  # noqa: E402
from poda_hw.studio.token import new_token  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-gpu-compositing"]   # the page composited in software (faster here)

pytestmark = [pytest.mark.studio, pytest.mark.slow,
              pytest.mark.skipif(not CHROMIUM.exists(),
                                 reason="no /usr/bin/chromium: the browser test needs Debian's chromium "
                                        "(apt-get install chromium); playwright's own browser is not used")]


def last(got: list[tuple], kind: str, default: float) -> float:
    """The value of the last `kind` command in `got` (default: none came)."""
    values = [c[1] for c in got if c[0] == kind]
    return values[-1] if values else default


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def studio():
    inbox = Inbox()
    s = Studio(load_figure("servo_quadruped"), inbox, lambda: "", gaits=["walk", "trot"], postures=[],
               speed_mps=0.03, period_s=1.2, duty=0.75, host="0.0.0.0", port=0, token=new_token())
    yield s, inbox
    s.close()


def sent(inbox: Inbox, n: int, timeout_s: float = 30.0) -> list[tuple]:
    """The studio's commands in the inbox once at least n came (or the timeout passed)."""
    got: list[tuple] = []
    t_end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < t_end:
        got += [(a.command.kind, *a.command.args) for a in inbox.take() if a.source == "studio"]
        time.sleep(0.05)
    return got


def test_without_the_token_the_page_is_refused_and_with_it_the_pad_and_the_keys_drive(browser, studio):
    s, inbox = studio
    bare = f"http://127.0.0.1:{s.port}/"
    stranger = browser.new_context()
    page = stranger.new_page()
    assert page.goto(bare).status == 403
    assert page.get_by_role("button", name="E-STOP").count() == 0 and "needs its token" in page.content()
    stranger.close()
    assert sent(inbox, 1, 1.0) == []

    ctx = browser.new_context(viewport={"width": 1100, "height": 900})
    try:
        page = ctx.new_page()
        assert page.goto(f"{bare}?token={s.token}").status == 200
        # the page's websocket (opened at the bare address) carries the token in the cookie set
        page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=60_000)
        assert page.get_by_role("img").count() >= 1                   # the gait diagram
        # the view's WebGL without antialiasing (studio/page.py: it halved the frames SwiftShader drew)
        assert page.evaluate("(() => { const c = document.querySelector('canvas');"
                             " const gl = c.getContext('webgl2') || c.getContext('webgl');"
                             " return gl.getContextAttributes().antialias; })()") is False
        # viser's background-image plane (a full-view quad, every pixel discarded: half of SwiftShader's
        # frame) is drawn only while the page has a background image (studio/page.py)
        plane = ("() => { const m = window.__viserMutable; let v = null; m.scene.traverse(o => {"
                 " if (o.material === m.backgroundMaterial) v = o.visible; }); return v; }")
        page.wait_for_function(f"() => ({plane})() === false", timeout=10_000)
        s.server.scene.set_background_image(np.full((4, 4, 3), 200, np.uint8), format="png")
        page.wait_for_function(f"() => ({plane})() === true", timeout=10_000)
        s.server.scene.set_background_image(None)
        page.wait_for_function(f"() => ({plane})() === false", timeout=10_000)
        pad = page.locator("[data-poda-pad]")
        pad.wait_for(state="visible", timeout=60_000)
        page.locator("label", has_text="Pad").wait_for(state="visible", timeout=60_000)
        box = pad.bounding_box()
        assert box is not None
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] - 2)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] / 4, box["y"] + box["height"] / 2, steps=5)   # half up, left
        page.mouse.up()
        got: list[tuple] = []                 # the drag's values every 100 ms, then the release's (a page
        t_end = time.monotonic() + 60.0       # that draws fast sends the ones on the way too)
        while time.monotonic() < t_end and not (abs(last(got, "speed", -1.0) - s.panels.speed.max / 2) < 0.01
                                                and 35 <= last(got, "turn", 0.0) <= 55):
            got += sent(inbox, 1, 1.0)
        field = page.evaluate("Array.from(document.querySelectorAll('input')).map(i => i.value).join('|')")
        speeds = [c[1] for c in got if c[0] == "speed"]
        turns = [c[1] for c in got if c[0] == "turn"]
        assert speeds and abs(speeds[-1] - s.panels.speed.max / 2) < 0.01, (got, field)
        assert turns and 35 <= turns[-1] <= 55, got                   # a quarter from the left: +45 deg/s
        page.mouse.click(200, 300)                                    # the focus out of any field (the 3D view)
        inbox.take()
        speed0 = s.panels.speed.value
        page.keyboard.press("ArrowUp")
        page.keyboard.press("d")
        page.keyboard.press("Space")
        page.keyboard.press("Escape")
        got = sent(inbox, 4, 60.0)
        assert got[:2] == [("speed", round(speed0 + s.panels.speed.max / 10, 3)),
                           ("turn", s.panels.turn.value)], got
        assert got[2:] == [("stop",), ("estop",)], got
    finally:
        ctx.close()
