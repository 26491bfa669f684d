"""`python -m poda_hw.sim.bus`: prints the pty path on its own line and serves until Ctrl-C."""

import signal
import subprocess
import sys

import pytest

from poda_hw.errors import PodaError
from poda_hw.sim.bus import parse_servos
from tests.conftest import needs


def test_parse_servos():
    assert parse_servos(["1-3:XL430-W250", "7:AX-12A,8:AX-12A"]) == {
        1: "XL430-W250", 2: "XL430-W250", 3: "XL430-W250", 7: "AX-12A", 8: "AX-12A"}
    for bad in ("1-3", "x:AX-12A", "3-1:AX-12A", "1:AX-12A,1:AX-12A"):
        with pytest.raises(PodaError, match="servos: "):
            parse_servos([bad])


@pytest.mark.dynamixel
def test_main_serves_a_pty_until_ctrl_c():
    dxl = needs("dynamixel")
    proc = subprocess.Popen([sys.executable, "-m", "poda_hw.sim.bus", "--protocol", "2.0",
                             "--servos", "1-12:XL430-W250"], stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/pts/")
        port = dxl.PortHandler(path)
        assert port.openPort()
        ph = dxl.PacketHandler(2.0)
        assert [ph.ping(port, i)[:2] for i in (1, 12)] == [(1060, 0), (1060, 0)]
        port.closePort()
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0


def test_main_refuses_a_bad_model_in_one_line():
    r = subprocess.run([sys.executable, "-m", "poda_hw.sim.bus", "--servos", "1:XL999"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.strip().count("\n") == 0 and "unknown model 'XL999'" in r.stderr
