"""Instructions through the unmodified SDKs on the in-process transport (fast): every protocol feature."""

import pytest

from poda_hw.sim import protocol_dxl1, protocol_dxl2
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import needs, sdk_bus

pytestmark = [pytest.mark.dynamixel, pytest.mark.feetech]
dxl = needs("dynamixel")
scs = needs("feetech")


P2 = dxl.PacketHandler(2.0)
P1 = dxl.PacketHandler(1.0)


def test_broadcast_ping_answers_in_id_order():
    bus, port = sdk_bus("2.0", {3: "XL430-W250", 1: "XM430-W350", 2: "XL330-M288"})
    found, result = P2.broadcastPing(port)
    assert result == dxl.COMM_SUCCESS
    assert found == {1: [1020, 46], 2: [1200, 46], 3: [1060, 46]}
    assert [r[4] for r in bus.replies()] == [1, 2, 3]


def test_broadcast_ping_wire_timing_spaces_replies_by_return_delay():
    bus = EmulatedBus("2.0", {1: "XL430-W250", 2: "XL430-W250"}, wire_timing=True, baud=57600)
    ping = protocol_dxl2.packet(0xFE, b"\x01")
    buf = bytearray(ping)
    (t1, r1), (t2, r2) = bus.exchange(buf, ping)
    byte_s = 10 / 57600
    assert t1 == pytest.approx(len(ping) * byte_s + 500e-6 + len(r1) * byte_s)
    assert t2 - t1 == pytest.approx(500e-6 + len(r2) * byte_s)


def test_eeprom_write_with_torque_on_is_an_access_error():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    assert P2.write4ByteTxRx(port, 1, 48, 3000) == (dxl.COMM_SUCCESS, 0)
    assert P2.write1ByteTxRx(port, 1, 64, 1) == (dxl.COMM_SUCCESS, 0)
    assert P2.write4ByteTxRx(port, 1, 48, 3500) == (dxl.COMM_SUCCESS, 7)
    assert P2.write4ByteTxRx(port, 1, 116, 3200) == (dxl.COMM_SUCCESS, 6)  # beyond the limit
    assert P2.write2ByteTxRx(port, 1, 116, 5) == (dxl.COMM_SUCCESS, 5)  # half a register
    assert bus.servo(1).read(48, 4) == 3000


def test_reg_write_then_action():
    bus, port = sdk_bus("2.0", {1: "XL430-W250", 2: "XL430-W250"})
    assert P2.regWriteTxRx(port, 1, 116, 4, [0, 4, 0, 0]) == (dxl.COMM_SUCCESS, 0)
    assert P2.regWriteTxRx(port, 2, 116, 4, [0, 8, 0, 0]) == (dxl.COMM_SUCCESS, 0)
    assert bus.servo(1).goal_ticks == 2048 and bus.servo(1).read(69, 1) == 1
    assert P2.action(port, dxl.BROADCAST_ID) == dxl.COMM_SUCCESS
    assert P2.ping(port, 1)[1] == dxl.COMM_SUCCESS
    assert (bus.servo(1).goal_ticks, bus.servo(2).goal_ticks) == (1024, 2048)
    assert bus.servo(1).read(69, 1) == 0
    assert P2.write1ByteTxRx(port, 1, 65, 1) == (dxl.COMM_SUCCESS, 0)
    port.ser.write(protocol_dxl2.packet(1, b"\x05"))  # action with nothing registered
    assert P2.rxPacket(port, False)[0][8] == 2  # instruction error


def test_bulk_read_and_bulk_write():
    bus, port = sdk_bus("2.0", {1: "XL430-W250", 2: "XM430-W350"}, instant=True)
    bw = dxl.GroupBulkWrite(port, P2)
    assert bw.addParam(1, 64, 1, [1])
    assert bw.addParam(2, 112, 8, [0, 0, 0, 0, 0x00, 0x02, 0, 0])  # profile velocity 0, goal 512
    assert bw.txPacket() == dxl.COMM_SUCCESS
    assert bus.stats["bulk_write"] == 1
    assert bus.servo(1).torque_enabled and bus.servo(2).goal_ticks == 512
    bus.servo(2).set_present(777)
    br = dxl.GroupBulkRead(port, P2)
    br.addParam(1, 64, 1)
    br.addParam(2, 132, 4)
    assert br.txRxPacket() == dxl.COMM_SUCCESS
    assert (br.getData(1, 64, 1), br.getData(2, 132, 4)) == (1, 777)
    assert br.fastBulkRead() == dxl.COMM_SUCCESS
    assert (br.getData(1, 64, 1), br.getData(2, 132, 4)) == (1, 777)


def test_sync_read_of_twelve_and_fast_sync_read():
    bus, port = sdk_bus("2.0", {i: "XL430-W250" for i in range(1, 13)})
    for i in range(1, 13):
        bus.servo(i).set_present(100 * i)
    gsr = dxl.GroupSyncRead(port, P2, 132, 4)
    for i in range(1, 13):
        gsr.addParam(i)
    assert gsr.txRxPacket() == dxl.COMM_SUCCESS
    assert [gsr.getData(i, 132, 4) for i in range(1, 13)] == [100 * i for i in range(1, 13)]
    bus.servo(4).set_present(4321)
    assert gsr.fastSyncRead() == dxl.COMM_SUCCESS
    assert gsr.getData(4, 132, 4) == 4321


def test_reboot_clears_a_hardware_error():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    P2.write1ByteTxRx(port, 1, 64, 1)
    bus.servo(1).raise_hardware_error(0x04)  # overheating
    value, result, error = P2.read1ByteTxRx(port, 1, 70)
    assert (value, result, error) == (0x04, dxl.COMM_SUCCESS, 0x80)
    assert P2.read1ByteTxRx(port, 1, 64)[0] == 0  # torque dropped
    assert P2.write1ByteTxRx(port, 1, 64, 1) == (dxl.COMM_SUCCESS, 0x80 | 1)
    assert P2.reboot(port, 1) == (dxl.COMM_SUCCESS, 0x80)  # the status comes before the reboot
    bus.step(bus.servo(1).model.boot_s)  # lock-step past the boot
    assert P2.read1ByteTxRx(port, 1, 70) == (0, dxl.COMM_SUCCESS, 0)
    assert P2.write1ByteTxRx(port, 1, 64, 1) == (dxl.COMM_SUCCESS, 0)


def test_status_return_level():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    assert P2.write1ByteTxRx(port, 1, 68, 1) == (dxl.COMM_SUCCESS, 0)  # the reply still comes at level 2
    assert P2.read1ByteTxRx(port, 1, 68) == (1, dxl.COMM_SUCCESS, 0)
    assert P2.write1ByteTxRx(port, 1, 65, 1)[0] == dxl.COMM_RX_TIMEOUT  # level 1: no status for a write
    assert bus.servo(1).read(65, 1) == 1  # but the write happened
    P2.write1ByteTxOnly(port, 1, 68, 0)
    assert P2.ping(port, 1)[:2] == (1060, dxl.COMM_SUCCESS)  # level 0: ping still answers
    assert P2.read1ByteTxRx(port, 1, 68)[1] == dxl.COMM_RX_TIMEOUT
    assert bus.servo(1).read(68, 1) == 0


def test_status_packet_byte_stuffing():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    value = 0x00FDFFFF  # little-endian bytes FF FF FD 00
    bus.servo(1).write(112, 4, value)
    assert P2.read4ByteTxRx(port, 1, 112) == (value, dxl.COMM_SUCCESS, 0)
    reply = bus.replies()[-1]
    assert b"\xff\xff\xfd\xfd" in reply[7:] and reply[5] == 4 + 4 + 1  # LEN counts the stuffed byte


def test_stuffed_instruction_is_unstuffed():
    bus, _ = sdk_bus("2.0", {1: "XL430-W250"})
    # Indirect Data 1-4 (224): any byte is in range, and at power-on Indirect Address k names Data k itself
    pkt = protocol_dxl2.packet(1, bytes([0x03, 224, 0, 0xFF, 0xFF, 0xFD, 0x00]))
    assert b"\xff\xff\xfd\xfd" in pkt
    bus.exchange(bytearray(pkt), pkt)
    assert bus.servo(1).read(224, 4) == 0x00FDFFFF


def test_crc_error_on_an_instruction_gets_error_3():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    bad = bytearray(protocol_dxl2.packet(1, b"\x01"))
    bad[-1] ^= 0x55
    port.ser.write(bytes(bad))
    rx, result = P2.rxPacket(port, False)
    assert result == dxl.COMM_SUCCESS and rx[8] == 3 and bus.stats["crc_errors_received"] == 1


def test_broadcast_write_has_no_reply_and_reaches_all():
    bus, port = sdk_bus("2.0", {1: "XL430-W250", 2: "XL430-W250"})
    assert P2.write1ByteTxRx(port, dxl.BROADCAST_ID, 65, 1) == (dxl.COMM_SUCCESS, 0)
    assert bus.servo(1).read(65, 1) == bus.servo(2).read(65, 1) == 1 and bus.stats["replies"] == 0


def test_id_change_reroutes():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    assert P2.write1ByteTxRx(port, 1, 7, 9) == (dxl.COMM_SUCCESS, 0)
    assert P2.ping(port, 9)[:2] == (1060, dxl.COMM_SUCCESS)
    assert bus.servo(9).id == 9


def test_ax_features():
    bus, port = sdk_bus("1.0", {1: "AX-12A"}, instant=True)
    assert P1.write1ByteTxRx(port, 1, 24, 1) == (dxl.COMM_SUCCESS, 0)
    assert P1.write2ByteTxRx(port, 1, 30, 700) == (dxl.COMM_SUCCESS, 0)
    assert P1.read2ByteTxRx(port, 1, 36) == (700, dxl.COMM_SUCCESS, 0)
    assert P1.write2ByteTxRx(port, 1, 36, 5) == (dxl.COMM_SUCCESS, 0x08)  # read-only: range bit
    assert P1.regWriteTxRx(port, 1, 30, 2, [0x00, 0x01]) == (dxl.COMM_SUCCESS, 0)
    assert P1.action(port, 1) == dxl.COMM_SUCCESS
    assert bus.servo(1).goal_ticks == 256
    bus.servo(1).raise_hardware_error(0x20)  # overload: the bit itself in every status
    assert P1.read1ByteTxRx(port, 1, 24) == (0, dxl.COMM_SUCCESS, 0x20)
    assert P1.write1ByteTxRx(port, 1, 16, 1) == (dxl.COMM_SUCCESS, 0x20)
    assert P1.write1ByteTxRx(port, 1, 25, 1)[0] == dxl.COMM_RX_TIMEOUT  # level 1: writes unanswered


def test_ax_bad_checksum_and_unknown_instruction():
    bus, port = sdk_bus("1.0", {1: "AX-12A"})
    bad = bytearray(protocol_dxl1.packet(1, b"\x01"))
    bad[-1] ^= 0x01
    port.ser.write(bytes(bad))
    assert P1.rxPacket(port)[0][4] == 0x10
    port.ser.write(protocol_dxl1.packet(1, b"\x30"))
    assert P1.rxPacket(port)[0][4] == 0x40


def test_sts_sync_read_reg_write_and_levels():
    bus, port = sdk_bus("sts", {1: "STS3215", 2: "STS3215"}, sdk=scs)
    ph = scs.PacketHandler(0)
    bus.servo(1).set_present(-300)  # multi-turn / offset frame: sign-magnitude bit 15
    bus.servo(2).set_present(3000)
    gsr = scs.GroupSyncRead(port, ph, 56, 2)
    gsr.addParam(1)
    gsr.addParam(2)
    assert gsr.txRxPacket() == scs.COMM_SUCCESS
    assert scs.SCS_TOHOST(gsr.getData(1, 56, 2), 15) == -300 and gsr.getData(2, 56, 2) == 3000
    assert bus.stats["sync_read"] == 1
    assert ph.regWriteTxRx(port, 2, 42, 2, [0x00, 0x04]) == (scs.COMM_SUCCESS, 0)
    assert ph.action(port, 2) == scs.COMM_SUCCESS
    assert bus.servo(2).goal_ticks == 1024
    assert ph.write1ByteTxRx(port, 1, 8, 0) == (scs.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, 8) == (0, scs.COMM_SUCCESS, 0)  # level 0 still answers reads
    assert ph.write1ByteTxRx(port, 1, 40, 1)[0] == scs.COMM_RX_TIMEOUT
    bus.servo(2).raise_hardware_error(0x04)
    assert ph.read1ByteTxRx(port, 2, 40) == (0, scs.COMM_SUCCESS, 0x04)


def test_bus_refuses_bad_setups():
    from poda_hw.errors import PodaError

    with pytest.raises(PodaError, match="unknown model"):
        EmulatedBus("2.0", {1: "XL999"})
    with pytest.raises(PodaError, match="speaks protocol"):
        EmulatedBus("2.0", {1: "AX-12A"})
    with pytest.raises(PodaError, match="unknown protocol"):
        EmulatedBus("3.0", {})


def test_bus_watchdog_through_the_sdk():
    bus, port = sdk_bus("2.0", {1: "XL430-W250"})
    bus.step(0.0)
    assert P2.write1ByteTxRx(port, 1, 98, 2) == (dxl.COMM_SUCCESS, 0)  # 40 ms
    assert P2.write1ByteTxRx(port, 1, 64, 1) == (dxl.COMM_SUCCESS, 0)
    bus.step(0.03)
    assert P2.write4ByteTxRx(port, 1, 116, 3000) == (dxl.COMM_SUCCESS, 0)
    bus.step(0.05)  # silence longer than 40 ms
    assert P2.read1ByteTxRx(port, 1, 98) == (0xFF, dxl.COMM_SUCCESS, 0)
    assert P2.write4ByteTxRx(port, 1, 116, 3000) == (dxl.COMM_SUCCESS, 4)  # range error
    assert P2.write1ByteTxRx(port, 1, 98, 0) == (dxl.COMM_SUCCESS, 0)
    assert P2.write4ByteTxRx(port, 1, 116, 3000) == (dxl.COMM_SUCCESS, 0)


def test_wire_timing_one_half_duplex_line_a_read_waits_for_the_write_before_it():
    bus = EmulatedBus("2.0", {1: "XL430-W250", 2: "XL430-W250"}, wire_timing=True)
    for s in bus.servos:
        s.write(9, 1, 0)  # return delay 0
    write = protocol_dxl2.packet(0xFE, bytes([protocol_dxl2.SYNC_WRITE, 116, 0, 4, 0]) +
                                 bytes([1, 0, 8, 0, 0, 2, 0, 8, 0, 0]))
    read = protocol_dxl2.packet(0xFE, bytes([protocol_dxl2.SYNC_READ, 132, 0, 4, 0, 1, 2]))
    byte_s = 10 / 1_000_000
    t0 = 1000.0
    assert bus.exchange(bytearray(write), write, at=t0) == []
    # the read reaches the bus 0.1 ms later, while the write is still on the line
    (d1, r1), (d2, r2) = bus.exchange(bytearray(read), read, at=t0 + 1e-4)
    line_free = t0 + len(write) * byte_s
    assert t0 + 1e-4 + d1 == pytest.approx(line_free + (len(read) + len(r1)) * byte_s)
    assert d2 - d1 == pytest.approx(len(r2) * byte_s)
    # a request on an idle line starts when it arrives
    later = t0 + 1.0
    (d3, r3), _ = bus.exchange(bytearray(read), read, at=later)
    assert d3 == pytest.approx((len(read) + len(r3)) * byte_s)


def test_in_process_port_waits_for_a_reply_like_select():
    bus = EmulatedBus("2.0", {1: "XL430-W250"}, faults="delay_ms=5")
    ser = bus.serial()
    assert ser.wait_readable(0.001) is False  # nothing asked, nothing comes
    ping = protocol_dxl2.packet(1, b"\x01")
    ser.write(ping)
    assert ser.read(64) == b""  # held back 5 ms
    assert ser.wait_readable(1.0) is True
    assert ser.read(64) == bus.replies()[-1]


def _pty_sdk(bus):
    """dynamixel_sdk's PortHandler and protocol 2.0 handler on a new pty of `bus` (served from a thread)."""
    port = dxl.PortHandler(bus.open_pty())
    assert port.openPort() and port.setBaudRate(1_000_000)
    return port, dxl.PacketHandler(2.0)


def _watchdog_after(hold_lock: bool) -> int:
    """A 100 ms bus watchdog, torque on, a goal every 10 ms; then 0.3 s in which either the emulator's own thread
    is held up (the bus lock taken from another thread) while the host goes on sending, or the host sends nothing
    while the emulator watches; then the watchdog register (0xFF: tripped)."""
    import threading
    import time

    bus = EmulatedBus("2.0", {1: "XL430-W250"})
    port, ph = _pty_sdk(bus)
    try:
        assert ph.write1ByteTxRx(port, 1, 98, 5)[0] == dxl.COMM_SUCCESS
        assert ph.write1ByteTxRx(port, 1, 64, 1)[0] == dxl.COMM_SUCCESS
        for _ in range(5):
            ph.write4ByteTxOnly(port, 1, 116, 2048)
            time.sleep(0.01)
        if hold_lock:
            held = threading.Event()

            def hold():
                with bus.lock:
                    held.set()
                    time.sleep(0.3)
            holder = threading.Thread(target=hold)
            holder.start()
            held.wait()
            for _ in range(30):   # sent on time; they wait in the pty for the held-up emulator
                ph.write4ByteTxOnly(port, 1, 116, 2048)
                time.sleep(0.01)
            holder.join()
        else:
            time.sleep(0.3)
        value, result, _ = ph.read1ByteTxRx(port, 1, 98)
        assert result == dxl.COMM_SUCCESS
        return value
    finally:
        port.closePort()
        bus.close()


def test_a_stall_of_the_emulators_own_thread_is_not_the_hosts_silence():
    assert _watchdog_after(hold_lock=True) == 5       # device time stood still while its thread could not look
    assert _watchdog_after(hold_lock=False) == 0xFF   # watched silence still trips it


def test_device_time_stands_still_past_a_gap_in_the_looks_and_goes_on_continuously():
    import time

    from poda_hw.sim.device import BLIND_S
    bus = EmulatedBus("2.0", {1: "XL430-W250"})
    t = time.monotonic()
    bus.looked(t)
    before = bus.now()
    time.sleep(BLIND_S + 0.05)
    frozen = bus.now()
    assert frozen - before == pytest.approx(BLIND_S, abs=0.01)
    bus.looked()
    assert bus.now() - frozen < 0.005
    bus.unwatched()
    assert bus.now() - frozen < 0.005
