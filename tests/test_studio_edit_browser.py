"""The studio's editors in a real headless browser (Debian's Chromium driven by Playwright, as
tests/test_studio_browser.py): a refused value typed into the page shows its line there, a gait
phase typed reaches the engine (the frame source takes the figure command), `Save` clicked writes the
file (its backup kept) and `poda check` passes on it, and a path point's handle dragged with the mouse
sends the path through the points, which the engine takes; the figure stopped, a Step key's handle
dragged writes the leg's step (kept for Save). PODA_STUDIO_SCREENSHOT=1 writes docs/img/studio_view.png
and docs/img/studio.png (walking, the Drive folder), docs/img/studio_edit.png (saved) and
docs/img/studio_step.png (the Step key dragged)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("playwright")

import viser.transforms as vtf  # noqa: E402
from playwright.sync_api import Error as PlaywrightError  # noqa: E402
from playwright.sync_api import sync_playwright  # noqa: E402

from poda_hw.figure.loader import load_figure, resolve_figure  # noqa: E402
from poda_hw.studio.editors import POINT_HANDLE_M  # noqa: E402
from poda_hw.studio.step import KEY_HANDLE_M, StepPanel  # noqa: E402
from tests.test_drive import RUNNING, run_cli  # noqa: E402
from tests.test_studio import Opened, until  # noqa: E402
from tests.test_studio_browser import CHROMIUM, NO_TOASTS, SHOT, doc_shot, screenshot  # noqa: E402

PAGE_SHOT = SHOT.with_name("studio.png")
VIEW_SHOT = SHOT.with_name("studio_view.png")
EDIT_SHOT = SHOT.with_name("studio_edit.png")
STEP_SHOT = SHOT.with_name("studio_step.png")
SOFTWARE_GL = ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
               "--disable-gpu-compositing"]   # the page composited in software (faster here)

pytestmark = [pytest.mark.studio,
              pytest.mark.skipif(not CHROMIUM.exists(),
                                 reason="no /usr/bin/chromium: the browser test needs Debian's chromium "
                                        "(apt-get install chromium); playwright's own browser is not used")]


def typed(page, label: str, value: str) -> None:
    """Type `value` into the number field labelled `label` and press Enter (the page sends it)."""
    box = page.get_by_label(label, exact=True)
    box.fill(value, force=True, timeout=90_000)        # forced: the status line reflows the panel 4 times a second
    page.keyboard.press("Enter")


def drag_x(page, studio, at: np.ndarray, axes: np.ndarray, pixels: int, arrow_m: float = POINT_HANDLE_M) -> None:
    """Drag the x arrow (`arrow_m` long) of the handle at `at` (3,) m in the world, its frame's axes
    `axes` (3, 3), `pixels` to the right with the mouse: the camera put where the arrow shows
    (oblique, looking at it, from the right of the handle's frame, as far as the arrow is long), the
    arrow's middle projected to the page (the camera's vertical field of view and aspect, viser's
    CameraHandle)."""
    (client,) = studio.server.get_clients().values()
    camera = client.camera
    eye = at + (arrow_m / POINT_HANDLE_M) * (axes @ np.array([0.0, -0.6, 0.0]) + np.array([0.0, 0.0, 0.8]))
    camera.up_direction, camera.position, camera.look_at = (0.0, 0.0, 1.0), tuple(eye), tuple(at)
    page.wait_for_timeout(3000)
    grab = at + axes @ np.array([0.6 * arrow_m, 0.0, 0.0])
    f = (at - eye) / np.linalg.norm(at - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = grab - eye
    t = np.tan(camera.fov / 2) * (d @ f)
    size = page.viewport_size
    x = (1 + (d @ r) / (t * size["width"] / size["height"])) / 2 * size["width"]
    y = (1 - (d @ u) / t) / 2 * size["height"]
    page.mouse.move(x, y)
    page.wait_for_timeout(1500)         # the hover seen first: SwiftShader draws a frame a second or slower
    page.mouse.down()
    page.wait_for_timeout(500)
    page.mouse.move(x + pixels / 2, y, steps=5)
    page.mouse.move(x + pixels, y, steps=5)
    page.wait_for_timeout(500)
    page.mouse.up()


def performer(studio):
    """The frame source of the arming in progress (the studio's status is cli/_session.py's _Now.status)."""
    return studio.status.__self__.drive.status.performer


def first(opened: Opened):
    """The studio `poda studio` opened (within 120 s), or None."""
    return opened.studios[0] if until(lambda: opened.studios, 120) else None


def goto(page, url: str, tries: int = 3) -> None:
    """page.goto(url), tried again (2 s apart) where the browser's connection was refused: once, in a
    fresh clone's suite, Chromium was refused by the studio's port while the studio served it (the run
    went on to its 400 s); the port is probed with a plain socket first, so a server that is not
    listening still fails, saying so."""
    for n in range(tries):
        try:
            page.goto(url)
            return
        except PlaywrightError as e:
            if "ERR_CONNECTION_REFUSED" not in str(e) or n == tries - 1:
                raise
            host, port = url.split("//")[1].split("/")[0].rsplit(":", 1)
            with socket.create_connection((host.strip("[]"), int(port)), timeout=5):
                pass                                      # listening: the browser is tried again
            time.sleep(2.0)


@contextlib.contextmanager
def page_of(url: str) -> Iterator:
    """A page of the headless Chromium at `url` (software WebGL: SwiftShader), closed after."""
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=SOFTWARE_GL)
        try:
            page = browser.new_page(viewport={"width": 900, "height": 700})
            goto(page, url)
            yield page
        finally:
            browser.close()


@pytest.mark.slow
def test_a_phase_typed_in_the_page_reaches_the_engine_and_save_writes_a_checked_file(monkeypatch, tmp_path):
    path = tmp_path / "quad.toml"
    shutil.copy(resolve_figure("servo_quadruped"), path)
    before = path.read_text()
    opened = Opened(monkeypatch)
    seen: dict = {}

    def browse():
        studio = first(opened)
        if studio is None:
            return
        with page_of(studio.url) as page:
            try:
                page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=120_000)
                seen["running"] = until(lambda: performer(studio) is not None)
                if os.environ.get("PODA_STUDIO_SCREENSHOT"):       # walking, near and then further back
                    until(lambda: "walking" in studio.status(), 60)
                    doc_shot(page, studio, VIEW_SHOT, nearer=0.45)
                    doc_shot(page, studio, PAGE_SHOT, nearer=0.8)
                typed(page, "Mass (kg)", "-2")
                seen["refused"] = until(lambda: "dynamics.mass_kg: must be in" in studio.panels.message.content, 10)
                seen["refused_line"] = studio.panels.message.content
                typed(page, "Phase front_right (cycles)", "0.45")
                seen["taken"] = until(lambda: performer(studio).applied >= 1, 120)
                seen["said"] = studio.panels.message.content
                page.get_by_role("button", name="Save", exact=True).click(force=True, no_wait_after=True,
                                                                          timeout=120_000)
                seen["saved"] = until(lambda: path.with_name("quad.toml.bak").exists(), 60)
                if os.environ.get("PODA_STUDIO_SCREENSHOT"):
                    doc_shot(page, studio, EDIT_SHOT)
                point = studio.editors.points[2]
                seen["point_before"] = tuple(point.position)
                for _ in range(3):      # a drag the page missed (its frame not drawn yet, on a busy machine) again
                    drag_x(page, studio, *studio.editors.point_in_world(2), 60)
                    seen["dragged"] = until(lambda: tuple(point.position) != seen["point_before"]
                                            and studio.panels.message.content.startswith("sent path points:"), 20)
                    if seen["dragged"]:
                        break
                seen["point_after"] = tuple(point.position)
                seen["walked"] = until(lambda: performer(studio).applied >= 2, 120)
                # the Step panel: the figure stood still (its handles follow it), key 3 dragged forward
                studio.panels.send("stop")
                seen["stood"] = until(lambda: performer(studio).state().mode == "standing", 120)
                (step,) = [e for e in studio.extras if isinstance(e, StepPanel)]
                step.key.value = "3"                               # its handle the one drawn
                page.wait_for_timeout(1000)                        # the handles' frame put at the stand
                root = vtf.SO3(np.asarray(step.root.wxyz, float)).as_matrix()
                key = np.asarray(step.root.position, float) + root @ np.asarray(step.handles[2].position, float)
                for _ in range(3):
                    drag_x(page, studio, key, root, 40, KEY_HANDLE_M)
                    seen["stepped"] = until(lambda: studio.editors.document.figure.chain("front_left").step_keys
                                            is not None and "front_left.step" in studio.panels.message.content, 20)
                    if seen["stepped"]:
                        break
                seen["step_said"] = studio.panels.message.content
                if os.environ.get("PODA_STUDIO_SCREENSHOT"):       # the leg from its side, the Step folder
                    (client,) = studio.server.get_clients().values()
                    aside = key + [0.11, 0.04, 0.02]                 # the leg left of the panel
                    client.camera.position, client.camera.look_at = tuple(aside + [0.12, -0.32, 0.06]), tuple(aside)
                    page.get_by_text("Step leg", exact=True).scroll_into_view_if_needed(timeout=60_000)
                    style = page.add_style_tag(content=NO_TOASTS)
                    page.wait_for_timeout(3000)
                    screenshot(page).save(STEP_SHOT)
                    style.evaluate("s => s.remove()")
            finally:                    # the run ends here, before the browser closes, even when the page hung:
                studio.panels.send("estop")             # E-STOP keeps the page (disarmed); SIGTERM ends the run
                until(lambda: "disarmed" in studio.status(), 30)
                if RUNNING.is_set():
                    os.kill(os.getpid(), signal.SIGTERM)

    t = threading.Thread(target=browse, daemon=True)
    t.start()
    # kinematic: under the dynamics servo_quadruped's walk is at the edge of its legs' reach, and a lone
    # phase changed bounces the body out of it (the engine refuses it: tests/test_studio_edit.py)
    code, err = run_cli(["studio", str(path), "--period", "2.5", "--rate", "50", "--kinematic",
                         "--http", "127.0.0.1:0", "--seconds", "400"])
    t.join(30)
    assert seen.get("running"), err
    assert seen["refused"], seen.get("refused_line")
    assert seen["taken"] and "refused figure" not in err, err
    assert seen["saved"], err
    assert seen["dragged"], (seen["point_before"], seen["point_after"])
    assert seen["point_after"][0] > seen["point_before"][0] + 0.05                # moved along x, in the plane
    assert seen["point_after"][1:] == pytest.approx(seen["point_before"][1:], abs=1e-9)
    assert seen["walked"] and "refused path" not in err, err
    assert seen["stood"] and seen["stepped"], err
    assert "sent chain.front_left.step = [5 key positions]: taken live" in seen["step_said"]
    assert code == 143, err
    assert path.with_name("quad.toml.bak").read_text() == before
    assert list(load_figure(path).gaits["walk"].phase) == [0.0, 0.45, 0.25, 0.75]
    assert load_figure(path).chain("front_left").step_keys is None            # saved before the key moved
    code, out = run_cli(["check", "-q", str(path)])
    assert code == 0, out
