"""Fault injection: the spec grammar, determinism, and the SDK-level result of each fault kind.

Timeout cases cost the SDK's ~34 ms busy-poll each, so there is one per kind.
"""

import termios
import time

import pytest

from poda_hw.errors import PodaError
from poda_hw.sim import protocol_dxl2
from poda_hw.sim.bus import EmulatedBus
from poda_hw.sim.faults import FaultSpec
from tests.conftest import needs, sdk_bus

pytestmark = [pytest.mark.dynamixel, pytest.mark.feetech]
dxl = needs("dynamixel")
scs = needs("feetech")
serial = pytest.importorskip("serial")  # pyserial, installed with either SDK extra

P2 = dxl.PacketHandler(2.0)


def test_parse_the_example_spec():
    f = FaultSpec.parse("drop=0.01,corrupt=0.01,delay_ms=3,silence=5,error=7:0x20@2.0,vanish@3.5,seed=1")
    assert (f.drop, f.corrupt, f.delay_s, f.delay_fraction) == (0.01, 0.01, 0.003, 1.0)
    assert f.silence == ((5, 0.0),) and f.errors == ((7, 0x20, 2.0),)
    assert (f.vanish_at, f.seed) == (3.5, 1)
    g = FaultSpec.parse(" delay_ms=40:0.25 , silence=3@1.5, silence=4, vanish ")
    assert (g.delay_s, g.delay_fraction, g.silence, g.vanish_at) == (0.04, 0.25, ((3, 1.5), (4, 0.0)), 0.0)
    assert FaultSpec.parse("") == FaultSpec()


@pytest.mark.parametrize("spec, item", [
    ("drop=2", "drop=2"), ("corrupt=x", "corrupt=x"), ("silence=300", "silence=300"),
    ("error=7", "error=7"), ("error=7:0@1", "error=7:0@1"), ("drop=0.1,wobble=3", "wobble=3"),
    ("delay_ms=-1", "delay_ms=-1"), ("silence=2@soon", "silence=2@soon"), ("seed=a", "seed=a"), ("drop", "drop"),
])
def test_bad_items_are_named(spec, item):
    with pytest.raises(PodaError) as e:
        FaultSpec.parse(spec)
    assert str(e.value).startswith(f"faults: {item!r}:") and "\n" not in str(e.value)


def _drop_pattern(seed):
    bus = EmulatedBus("2.0", {1: "XL430-W250"}, faults=f"drop=0.5,seed={seed}")
    ping = protocol_dxl2.packet(1, b"\x01")
    return [len(bus.exchange(bytearray(ping), ping)) for _ in range(64)]


def test_faults_are_seeded_and_deterministic():
    a, b, c = _drop_pattern(1), _drop_pattern(1), _drop_pattern(2)
    assert a == b and a != c
    assert 10 < a.count(0) < 54


def test_dropped_reply_is_rx_timeout_but_the_write_happens():
    bus, port = sdk_bus(faults="drop=1")
    assert P2.write1ByteTxRx(port, 1, 65, 1)[0] == dxl.COMM_RX_TIMEOUT
    assert bus.servo(1).read(65, 1) == 1 and bus.stats["dropped"] == 1


def test_corrupted_reply_is_rx_corrupt():
    bus, port = sdk_bus(faults="corrupt=1")
    assert P2.ping(port, 1)[1] == dxl.COMM_RX_CORRUPT
    assert bus.stats["corrupted"] == 1


def test_corrupted_reply_feetech():
    bus, port = sdk_bus("sts", {1: "STS3215"}, sdk=scs, faults="corrupt=1")
    ph = scs.PacketHandler(0)
    assert ph.read2ByteTxRx(port, 1, 56)[1] == scs.COMM_RX_CORRUPT


def test_silenced_id_is_rx_timeout_and_breaks_sync_read():
    bus, port = sdk_bus(faults="silence=2@1.0")
    bus.step(0.5)
    gsr = dxl.GroupSyncRead(port, P2, 132, 4)
    gsr.addParam(1)
    gsr.addParam(2)
    assert gsr.txRxPacket() == dxl.COMM_SUCCESS
    bus.step(0.6)
    assert P2.ping(port, 1)[1] == dxl.COMM_SUCCESS
    assert gsr.txRxPacket() == dxl.COMM_RX_TIMEOUT
    assert bus.stats["silenced"] >= 1


def test_silenced_id_feetech_timeout():
    bus, port = sdk_bus("sts", {1: "STS3215"}, sdk=scs, faults="silence=1")
    assert scs.PacketHandler(0).ping(port, 1)[1] == scs.COMM_RX_TIMEOUT


def test_error_at_a_time_sets_the_alert_bit():
    bus, port = sdk_bus(faults="error=2:0x20@1.0")
    P2.write1ByteTxRx(port, 2, 64, 1)
    bus.step(0.9)
    assert P2.read1ByteTxRx(port, 2, 64) == (1, dxl.COMM_SUCCESS, 0)
    bus.step(0.2)
    assert P2.read1ByteTxRx(port, 2, 64) == (0, dxl.COMM_SUCCESS, 0x80)  # shutdown: torque off + alert
    assert P2.read1ByteTxRx(port, 2, 70) == (0x20, dxl.COMM_SUCCESS, 0x80)
    assert P2.ping(port, 1) == (1060, dxl.COMM_SUCCESS, 0)  # the other servo is healthy
    assert bus.stats["errors_injected"] == 1


def test_error_bits_on_feetech_status():
    bus, port = sdk_bus("sts", {1: "STS3215"}, sdk=scs, faults="error=1:0x20")
    assert scs.PacketHandler(0).read1ByteTxRx(port, 1, 40) == (0, scs.COMM_SUCCESS, 0x20)


def test_small_delay_still_arrives():
    bus, port = sdk_bus(faults="delay_ms=3")
    t = time.monotonic()
    assert P2.ping(port, 1)[1] == dxl.COMM_SUCCESS
    assert bus.stats["delayed"] == 1 and time.monotonic() - t >= 0.003


def test_vanish_in_process_is_a_port_error():
    bus, port = sdk_bus(faults="vanish@1.0")
    bus.step(0.5)
    assert P2.ping(port, 1)[1] == dxl.COMM_SUCCESS
    bus.step(0.6)
    with pytest.raises(termios.error):  # what pyserial's reset_input_buffer raises on an unplugged tty
        P2.ping(port, 1)
    with pytest.raises(serial.SerialException):
        port.ser.read(1)


def test_vanish_on_the_pty_is_a_port_error():
    bus = EmulatedBus("2.0", {1: "XL430-W250"})
    try:
        port = dxl.PortHandler(bus.open_pty())
        assert port.openPort()
        assert P2.ping(port, 1)[1] == dxl.COMM_SUCCESS
        bus.vanish()
        time.sleep(0.05)  # the responder thread closes the pty
        with pytest.raises((termios.error, serial.SerialException)):
            P2.ping(port, 1)
        with pytest.raises(serial.SerialException):
            port.ser.write(b"\x00")
        port.ser.close()
    finally:
        bus.close()


def test_late_reply_is_read_by_the_next_scservo_transaction():
    """scservo's clearPort only flushes output: a reply later than the timeout becomes a stale value."""
    bus, port = sdk_bus("sts", {1: "STS3215"}, sdk=scs, faults="delay_ms=45")
    ph = scs.PacketHandler(0)
    bus.servo(1).set_present(100)
    assert ph.read2ByteTxRx(port, 1, 56)[1] == scs.COMM_RX_TIMEOUT
    bus.servo(1).set_present(200)
    time.sleep(0.02)
    assert ph.read2ByteTxRx(port, 1, 56) == (100, scs.COMM_SUCCESS, 0)


def test_fast_sync_read_with_a_silenced_servo_is_a_torn_packet():
    bus, port = sdk_bus(servos={1: "XL430-W250", 2: "XL430-W250", 3: "XL430-W250"}, faults="silence=2")
    gsr = dxl.GroupSyncRead(port, P2, 132, 4)
    for i in (1, 2, 3):
        gsr.addParam(i)
    assert gsr.fastSyncRead() == dxl.COMM_RX_CORRUPT
