"""Golden tests: the unmodified SDKs over the pty get the e-manual's answers, byte for byte.

Examples from `protocols.md` (ROBOTIS e-manual, Feetech memory table). The request bytes the SDK sends
are captured by the emulator and compared with the listed bytes; so are the emulator's replies.
"""

import pytest

from poda_hw.sim.bus import EmulatedBus
from poda_hw.sim.protocol_dxl2 import crc16
from tests.conftest import needs

pytestmark = [pytest.mark.dynamixel, pytest.mark.feetech]
dxl = needs("dynamixel")
scs = needs("feetech")


def h(text: str) -> bytes:
    return bytes.fromhex(text)


@pytest.fixture
def pty_bus():
    """(bus, open PortHandler) factory over a real pseudo-terminal."""
    made = []

    def make(protocol, servos, sdk=dxl, **kw):
        bus = EmulatedBus(protocol, servos, **kw)
        port = sdk.PortHandler(bus.open_pty())
        assert port.openPort() and port.setBaudRate(1_000_000)
        made.append((bus, port))
        return bus, port

    yield make
    for bus, port in made:
        port.closePort()
        bus.close()


def test_crc_check_value():
    assert crc16(b"123456789") == 0xFEE8


@pytest.mark.realtime
def test_p2_emanual_examples(pty_bus):
    bus, port = pty_bus("2.0", {1: "XM430-W210", 2: "XM430-W210"})
    ph = dxl.PacketHandler(2.0)

    assert ph.ping(port, 1) == (1030, dxl.COMM_SUCCESS, 0)
    assert bus.requests()[-1] == h("FF FF FD 00 01 03 00 01 19 4E")
    assert bus.replies()[-1] == h("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")

    bus.servo(1).set_present(166)
    assert ph.read4ByteTxRx(port, 1, 132) == (166, dxl.COMM_SUCCESS, 0)
    assert bus.requests()[-1] == h("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
    assert bus.replies()[-1] == h("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")

    assert ph.write4ByteTxRx(port, 1, 116, 512) == (dxl.COMM_SUCCESS, 0)
    assert bus.requests()[-1] == h("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
    assert bus.replies()[-1] == h("FF FF FD 00 01 04 00 55 00 A1 0C")
    assert bus.servo(1).goal_ticks == 512

    bus.servo(2).set_present(2345)
    gsr = dxl.GroupSyncRead(port, ph, 132, 4)
    gsr.addParam(1)
    gsr.addParam(2)
    assert gsr.txRxPacket() == dxl.COMM_SUCCESS
    assert bus.requests()[-1] == h("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
    assert (gsr.getData(1, 132, 4), gsr.getData(2, 132, 4)) == (166, 2345)

    gsw = dxl.GroupSyncWrite(port, ph, 116, 4)
    gsw.addParam(1, [150, 0, 0, 0])
    gsw.addParam(2, [170, 0, 0, 0])
    assert gsw.txPacket() == dxl.COMM_SUCCESS
    assert ph.ping(port, 1)[1] == dxl.COMM_SUCCESS  # a round trip: the sync write has been processed
    assert h("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87") in bus.requests()
    assert (bus.servo(1).goal_ticks, bus.servo(2).goal_ticks) == (150, 170)
    assert bus.stats["sync_write"] == 1 and bus.stats["sync_read"] == 1 and bus.stats["ping"] == 2


def test_p1_ax12a_examples(pty_bus):
    bus, port = pty_bus("1.0", {0: "AX-12A", 1: "AX-12A"})
    ph = dxl.PacketHandler(1.0)
    assert ph.ping(port, 1) == (12, dxl.COMM_SUCCESS, 0)  # the SDK pings, then reads the model number
    assert bus.requests()[0] == h("FF FF 01 02 01 FB")
    assert bus.replies()[0] == h("FF FF 01 02 00 FC")

    gsw = dxl.GroupSyncWrite(port, ph, 30, 4)
    gsw.addParam(0, [0x10, 0x00, 0x50, 0x01])
    gsw.addParam(1, [0x20, 0x02, 0x60, 0x03])
    assert gsw.txPacket() == dxl.COMM_SUCCESS
    assert ph.ping(port, 0)[1] == dxl.COMM_SUCCESS
    assert h("FF FF FE 0E 83 1E 04 00 10 00 50 01 01 20 02 60 03 67") in bus.requests()
    assert bus.servo(0).goal_ticks == 0x010 and bus.servo(1).goal_ticks == 0x220
    assert bus.servo(1).read(32, 2) == 0x360  # moving speed


def test_sts_examples(pty_bus):
    bus, port = pty_bus("sts", {1: "STS3215", 2: "STS3215"}, sdk=scs)
    ph = scs.PacketHandler(0)  # little-endian
    assert ph.ping(port, 1) == (777, scs.COMM_SUCCESS, 0)
    assert bus.requests()[0] == h("FF FF 01 02 01 FB")

    bus.servo(1).set_present(2048)
    assert ph.read2ByteTxRx(port, 1, 56) == (2048, scs.COMM_SUCCESS, 0)
    assert bus.requests()[-1] == h("FF FF 01 04 02 38 02 BE")
    assert bus.replies()[-1] == h("FF FF 01 04 00 00 08 F2")

    gsw = scs.GroupSyncWrite(port, ph, 42, 2)
    gsw.addParam(1, [0x00, 0x08])
    gsw.addParam(2, [0x00, 0x04])
    assert gsw.txPacket() == scs.COMM_SUCCESS
    assert ph.ping(port, 2)[1] == scs.COMM_SUCCESS
    assert h("FF FF FE 0A 83 2A 02 01 00 08 02 00 04 39") in bus.requests()
    assert (bus.servo(1).goal_ticks, bus.servo(2).goal_ticks) == (2048, 1024)


def test_scs_big_endian(pty_bus):
    bus, port = pty_bus("scs", {1: "SCS0009", 2: "SCS0009"}, sdk=scs)
    try:
        ph = scs.PacketHandler(1)  # big-endian (process-global in scservo_sdk)
        assert ph.ping(port, 1) == (1284, scs.COMM_SUCCESS, 0)
        assert bus.replies()[-1] == h("FF FF 01 04 00 05 04 F1")  # model 1284 = 0x0504, high byte first
        bus.servo(2).set_present(700)
        assert ph.read2ByteTxRx(port, 2, 56) == (700, scs.COMM_SUCCESS, 0)
        assert bus.replies()[-1][5:7] == (700).to_bytes(2, "big")
        gsw = scs.GroupSyncWrite(port, ph, 42, 2)
        gsw.addParam(1, [scs.SCS_LOBYTE(300), scs.SCS_HIBYTE(300)])
        assert gsw.txPacket() == scs.COMM_SUCCESS
        assert ph.ping(port, 1)[1] == scs.COMM_SUCCESS
        assert bus.servo(1).goal_ticks == 300
    finally:
        scs.PacketHandler(0)


def test_p2_fast_sync_read_emanual_example(pty_bus):
    """The e-manual's Fast Sync Read example (Protocol 2.0, "Fast Sync Read (0x8A)": three XC330-T288,
    here XL330-M288 (the same X330 control table and firmware rule), ids listed 3, 7, 4), through
    dynamixel_sdk 4.1.0's GroupSyncRead.fastSyncRead: the instruction, and the one combined status
    packet — one header, then each servo's ERR ID data CRC in list order, unstuffed — byte for byte."""
    bus, port = pty_bus("2.0", {3: "XL330-M288", 7: "XL330-M288", 4: "XL330-M288"})
    for sid, ticks in ((3, 166), (7, 2079), (4, 1023)):
        bus.servo(sid).set_present(ticks)
    gsr = dxl.GroupSyncRead(port, dxl.PacketHandler(2.0), 132, 4)
    for sid in (3, 7, 4):
        gsr.addParam(sid)
    assert gsr.fastSyncRead() == dxl.COMM_SUCCESS
    assert bus.requests()[-1] == h("FF FF FD 00 FE 0A 00 8A 84 00 04 00 03 07 04 20 F2")
    assert bus.replies() == [h("FF FF FD 00 FE 19 00 55"
                               "00 03 A6 00 00 00 84 08"      # ID 3's part
                               "00 07 1F 08 00 00 16 CA"      # ID 7's part
                               "00 04 FF 03 00 00 D1 9E")]    # ID 4's part: its CRC ends the packet
    assert [gsr.getData(sid, 132, 4) for sid in (3, 7, 4)] == [166, 2079, 1023]
    assert bus.stats["fast_sync_read"] == 1 and bus.stats["sync_read"] == 0
