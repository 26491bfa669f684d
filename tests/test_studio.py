"""`poda studio` on the emulated bus, driven through its GUI from the server side (viser's API: a
control's value set, a button clicked, as the page would): the commands reach the engine (the
recording's commands table, the status line), the bus's goals follow (a Stop holds them, a speed walks
again), a refused value shows its line and changes nothing, and E-STOP turns torque off within 100 ms
measured on the bus's side and keeps the page (disarmed); SIGTERM then ends the run."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("viser")

from poda_hw.bridge.recording import load  # noqa: E402
from poda_hw.cli.studio import http_address, needs_token  # noqa: E402
from poda_hw.errors import PodaError  # noqa: E402
from poda_hw.studio import server  # noqa: E402
from poda_hw.studio.geometry import support_polygon  # noqa: E402
from tests.test_bus_safety import wait_for  # noqa: E402
from tests.test_drive import RUNNING, BusWatch, run_cli, slack_rig  # noqa: E402

pytestmark = pytest.mark.studio


def until(what, timeout_s: float = 30.0) -> bool:
    """Whether `what()` turned true within `timeout_s`."""
    return wait_for(what, timeout_s)


def goals(watch: BusWatch, seconds: float = 0.5) -> list[tuple[int, ...]]:
    """Every servo's goal (ticks) on the emulated buses, sampled every 20 ms for `seconds`."""
    out = []
    for _ in range(int(seconds / 0.02)):
        out.append(tuple(s.goal_ticks for bus in watch.buses for s in bus.servos))
        time.sleep(0.02)
    return out


class Opened:
    """The studios `poda studio` opens in this test (the server's Studio, watched)."""

    def __init__(self, monkeypatch):
        self.studios: list[server.Studio] = []
        cls = server.Studio
        opened = self.studios

        class Watched(cls):  # type: ignore[misc, valid-type]
            def __init__(self, *a, **kw):
                super().__init__(*a, **kw)
                opened.append(self)
        monkeypatch.setattr(server, "Studio", Watched)


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.realtime
def test_the_studio_s_controls_steer_the_engine_and_the_bus_and_e_stop_cuts_torque(monkeypatch, tmp_path):
    watch = BusWatch(monkeypatch)
    opened = Opened(monkeypatch)
    seen: dict = {}

    def session():
        if not watch.torque_on.wait(120) or not until(lambda: opened.studios):
            return
        studio = opened.studios[0]
        p = studio.panels
        time.sleep(1.0)
        p.duty.value = 1.5                                   # refused when made: nothing sent
        seen["duty"] = (p.message.content, p.duty.value)
        p.stop.value = True                                  # a click
        seen["stopped"] = until(lambda: "standing" in studio.status())
        time.sleep(1.0)                                      # the status is a block ahead of the bus
        seen["held"] = goals(watch)
        p.speed.value = 0.05
        seen["walking"] = until(lambda: "walking" in studio.status() and "0.050 m/s" in studio.status())
        drawn, t0 = studio.view.frames_drawn, time.perf_counter()
        seen["moving"] = goals(watch, 1.0)
        seen["display_hz"] = (studio.view.frames_drawn - drawn) / (time.perf_counter() - t0)
        seen["estop_at"] = time.perf_counter()
        p.estop.value = True
        seen["disarmed"] = until(lambda: "disarmed" in studio.status(), 10)
        if RUNNING.is_set():
            os.kill(os.getpid(), signal.SIGTERM)              # the run goes on disarmed until a signal

    t = threading.Thread(target=session, daemon=True)
    t.start()
    out = tmp_path / "studio.npz"
    code, err = run_cli(["studio", "servo_quadruped", "--rig", slack_rig(tmp_path), "--port", "emulated",
                         "--period", "2.5", "--rate", "50", "--soft-start", "0.2", "--preflight", "1",
                         "--http", "127.0.0.1:0", "--seconds", "60", "--record", str(out)])
    t.join(5)
    assert "studio on http://127.0.0.1:" in err
    message, duty = seen["duty"]
    assert message.startswith("refused: command duty: 1.5 is out of range") and duty != 1.5
    assert seen["stopped"] and len(set(seen["held"])) == 1, err
    assert seen["walking"] and len(set(seen["moving"])) > 5, err
    print(f"display: {seen['display_hz']:.1f} frames/s")
    assert seen["display_hz"] >= 30.0                        # the view drawn at >= 30 frames/s (45 asked)
    assert seen["disarmed"] and code == 143, err             # E-STOP kept the page; SIGTERM's exit
    took_s = watch.torque_off_at - seen["estop_at"]
    print(f"E-STOP to torque off: {took_s * 1e3:.1f} ms")
    assert 0 < took_s <= 0.1
    rec = load(out)
    studio_cmds = [c for c, s in zip(rec.command_json, rec.command_source) if s == "studio"]
    assert studio_cmds == ['["stop"]', '["speed", 0.05]']


def test_the_studio_asks_for_a_token_beyond_a_loopback_host():
    assert http_address("127.0.0.1:0") == ("127.0.0.1", 0) and http_address("9000") == ("127.0.0.1", 9000)
    assert http_address("[::1]:8080") == ("::1", 8080) and http_address("0.0.0.0:8080") == ("0.0.0.0", 8080)
    assert [needs_token(h) for h in ("127.0.0.1", "::1", "localhost", "0.0.0.0", "192.168.1.20")] == \
        [False, False, False, True, True]
    for bad in ("example.org:80", "127.0.0.1:http", "127.0.0.1:70000"):
        with pytest.raises(PodaError, match=r"^--http "):
            http_address(bad)


def test_the_support_polygon_is_the_hull_of_the_feet_in_support():
    feet = np.array([[0, 0, 0.01], [1, 0, 0.0], [1, 1, 0.0], [0, 1, 0.0], [0.5, 0.5, 0.0]], float)
    hull = support_polygon(feet, np.array([1, 1, 1, 1, 1], bool))
    assert {tuple(p) for p in hull[:, :2]} == {(0, 0), (1, 0), (1, 1), (0, 1)} and np.all(hull[:, 2] == 0)
    assert len(support_polygon(feet, np.array([1, 1, 0, 0, 0], bool))) == 2
