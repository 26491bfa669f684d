"""`poda studio` with a rig on the emulated Dynamixel bus (the shipped 100 ms bus watchdog, --realtime 10)
while a page connects and reconnects: the servo stream keeps its clock. A client in a process of its
own loads the page and opens viser's websocket (the whole scene sent to it each time) four times during
the walk, four CPU burners (nice 0) beside it — the machine's ordinary load, heavier; the run ends when
its --seconds run out (exit 0: a tripped watchdog stops it as a fault),
no frame was sent later than the watchdog, and the servos, on the emulator's side, heard an instruction
at least every 100 ms from torque on to the end."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import threading
import time
from contextlib import redirect_stderr, redirect_stdout

import pytest

pytest.importorskip("viser")

import viser  # noqa: E402

from poda_hw.bridge.scheduling import realtime, restore_scheduling  # noqa: E402
from poda_hw.cli import _drivers as drivers_cli  # noqa: E402
from poda_hw.cli import main  # noqa: E402
from tests.test_drive import BusWatch  # noqa: E402
from tests.test_studio import Opened, until  # noqa: E402

pytestmark = [pytest.mark.studio, pytest.mark.dynamixel, pytest.mark.slow, pytest.mark.realtime]

#: the rig's bus watchdog (s), shipped in dxl_quadruped.toml
WATCHDOG_S = 0.1
CONNECTS = 4
HOLD_S = 0.8
#: CPU burners run while the page connects: each waits for a byte on its stdin, then spins
BURNERS = 4
BURN = "import sys; sys.stdin.read(1)\nwhile True: pass"


#: the client (a process of its own, started before the stream, only websockets imported): given the
#: page's address on its stdin, it loads the page and holds viser's websocket open HOLD_S, CONNECTS
#: times, then prints the bytes received each time
PAGE = """
import json, sys, time, urllib.request
from websockets.sync.client import connect
version, connects, hold_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
url = sys.stdin.readline().strip()
got = []
for _ in range(connects):
    urllib.request.urlopen(url, timeout=60).read()
    n = 0
    with connect(url.replace("http://", "ws://"), subprotocols=["viser-v" + version], max_size=None,
                 open_timeout=60) as ws:
        end = time.monotonic() + hold_s
        while time.monotonic() < end:
            try:
                n += len(ws.recv(timeout=0.05))
            except TimeoutError:
                pass
    got.append(n)
print(json.dumps(got), flush=True)
"""


def _run(argv: list[str]) -> tuple[int, str, str]:
    """`poda ARGV`: (exit status, stderr, stdout: the stream's summary)."""
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main(argv)
    return code, err.getvalue(), out.getvalue()


def test_a_page_connecting_during_a_walk_does_not_starve_the_servo_stream(monkeypatch):
    scheduling = realtime(1)
    if scheduling is None:
        pytest.skip("SCHED_FIFO is not permitted here: the stream cannot keep a 100 ms watchdog on a loaded machine")
    restore_scheduling(scheduling)
    watch = BusWatch(monkeypatch)
    opened = Opened(monkeypatch)
    heard: list[float] = []
    build = drivers_cli.emulated_bus             # BusWatch's

    def keep(*args, **kw):                       # the first servo's instructions, timed as it hears them
        bus = build(*args, **kw)
        servo = bus.servos[0]
        hear = servo.heard

        def timed() -> None:
            heard.append(time.perf_counter())
            hear()
        servo.heard = timed
        return bus
    monkeypatch.setattr(drivers_cli, "emulated_bus", keep)
    # made before the stream: nothing starts beside it
    client = subprocess.Popen([sys.executable, "-c", PAGE, viser.__version__, str(CONNECTS), str(HOLD_S)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    burners = [subprocess.Popen([sys.executable, "-c", BURN], stdin=subprocess.PIPE) for _ in range(BURNERS)]
    seen: dict = {}

    def browse() -> None:
        if not watch.torque_on.wait(120) or not until(lambda: opened.studios):
            return
        seen["on"] = time.perf_counter()
        time.sleep(0.5)
        for b in burners:
            b.stdin.write(b"!")
            b.stdin.flush()
        client.stdin.write(opened.studios[0].url + "\n")
        client.stdin.flush()
        seen["got"] = json.loads(client.stdout.readline() or "[]")
    t = threading.Thread(target=browse, daemon=True)
    t.start()
    try:
        code, err, out = _run(["studio", "servo_quadruped", "--rig", "dxl_quadruped", "--port", "emulated",
                             "--realtime", "10", "--rate", "50", "--soft-start", "0.2", "--preflight", "1",
                             "--http", "127.0.0.1:0", "--seconds", "8"])
    finally:
        t.join(10)
        client.kill()
        client.wait(5)
        for b in burners:
            b.kill()
            b.wait(5)
    assert code == 0, err                                   # no watchdog trip (a fault: exit 3)
    assert len(seen.get("got", [])) == CONNECTS and min(seen["got"]) > 10_000, (seen, err)   # the scene sent each time
    late = re.search(r"lateness: p50 [\d.]+ ms, p99 [\d.]+ ms, max ([\d.]+) ms", out)   # the stream's summary
    assert late and float(late.group(1)) < WATCHDOG_S * 1e3, out
    gaps = [b - a for a, b in zip(heard, heard[1:]) if a >= seen["on"]]
    print(f"the first servo heard an instruction at most {max(gaps) * 1e3:.0f} ms apart; the latest frame "
          f"{late.group(1)} ms late; the page received {seen['got']} bytes")
    assert len(gaps) > 100 and max(gaps) < WATCHDOG_S, err
