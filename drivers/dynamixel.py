"""Dynamixel servos through `dynamixel_sdk` (ROBOTIS): Protocol 2.0 (X series) and 1.0 (AX).

Goal positions go out in one GroupSyncWrite per frame. Present positions come back, on Protocol 2.0,
in one Fast Sync Read (0x8A: one status packet for the whole bus) where every servo on the bus can
answer it, else in one GroupSyncRead (a status packet per servo); on 1.0, which has no sync read, in
individual reads.

Fast Sync Read (ROBOTIS e-manual, Protocol 2.0, "Fast Sync Read (0x8A)",
emanual.robotis.com/docs/en/dxl/protocol2/#fast-sync-read-0x8a): the instruction is Sync Read's with
0x8A; the reply is one packet `FF FF FD 00 FE LEN_L LEN_H 55`, then per listed servo ERR ID data CRC,
each CRC running over the packet from its first byte (the last is the packet's own), not byte-stuffed.
Supported from X430/540 firmware v45 and X330 v46 (`ServoModel.fast_read_firmware`); a rig turns it off
with `fast_sync_read = false` on the bus. The SDK's own `fastSyncReadRxPacket` drops every servo's
error byte and says nothing of which servo failed, so `_fast_positions` sends the SDK's
`fastSyncReadTxPacket`, takes the reply with its `rxPacket(port, fast_option=True)` and reads each
servo's part itself: a part that never came names that servo (a "timeout", as a missing servo is on
a Sync Read: the chain of parts breaks at it), a part whose CRC fails names its servo ("corrupt").
"""

from __future__ import annotations

import struct

import numpy as np

from .base import BusFault, BusSpec, ServoInfo, ServoSpec
from .dxl_crc import install as install_crc
from .sdkbus import SdkDriver

#: Protocol 2.0 status error byte: bit 7 flags a latched hardware error, bits 0-6 the error number
ALERT = 0x80

# Bytes on the wire around a packet's parameters (e-manual packet layouts; byte stuffing not counted).
#: Protocol 2.0 instruction: FF FF FD 00 ID LEN LEN INST .. CRC CRC
P2_INSTRUCTION = 10
#: Protocol 2.0 status: FF FF FD 00 ID LEN LEN 55 ERR .. CRC CRC
P2_STATUS = 11
#: Fast Sync Read status before the first servo's part: FF FF FD 00 FE LEN LEN 55
FAST_HEADER = 8
#: one servo's part of it besides the data: ERR ID .. CRC CRC
FAST_PART = 4
#: Protocol 1.0 instruction: FF FF ID LEN INST .. CHECKSUM; status: FF FF ID LEN ERR .. CHECKSUM
P1_PACKET = 6
#: bits per byte on the line (start, 8 data, stop)
BITS_PER_BYTE = 10


def uses_fast_sync_read(bus: BusSpec) -> bool:
    """Whether a Dynamixel bus reads its positions by Fast Sync Read: Protocol 2.0, the rig allows it,
    and every servo's model has it (a servo whose firmware `identify()` finds too old turns it off)."""
    return (bus.protocol == "2.0" and bus.fast_sync_read and bool(bus.servos)
            and all(s.model.fast_read_firmware is not None for s in bus.servos))


class DynamixelDriver(SdkDriver):
    protocols = ("2.0", "1.0")
    # dynamixel_sdk PortHandler.getCFlagBaud's list (checked against the SDK in the tests).
    bauds = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
             1152000, 2000000, 2500000, 3000000, 3500000, 4000000)
    sdk_module = "dynamixel_sdk"
    extra = "dynamixel"
    sync_read_protocols = ("2.0",)
    broadcast_ping_protocols = ("2.0",)

    def __init__(self, bus: BusSpec, serial_factory=None):
        super().__init__(bus, serial_factory)
        self.fast = uses_fast_sync_read(bus)  # present positions by Fast Sync Read
        # a Fast Sync Read reply's parts after its header, as struct fields: ERR ID data CRC per servo
        size = bus.servos[0].model.present_position[1] if self.fast else 1
        self._parts = struct.Struct("<" + ("BB" + {1: "B", 2: "H", 4: "I"}[size] + "H") * len(bus.servos))
        self._id_tuple = tuple(bus.ids.tolist())

    @classmethod
    def wire_s(cls, bus: BusSpec) -> tuple[float, float] | None:
        """Seconds of wire one frame takes on `bus` at its baud: (the goals' sync write, the present
        positions' read with its replies and the servos' return delays) — a Fast Sync Read's one reply
        and one return delay where the bus uses it (12 XL430 at 1 Mbps: 74 B, then 26 + 104 B; by Sync
        Read 26 + 12 × 15 B). Byte stuffing is not counted (a few bytes where FF FF FD occurs)."""
        n = len(bus.servos)
        if not n or bus.protocol not in cls.protocols:
            return None
        goal, present = bus.servos[0].model.goal_position, bus.servos[0].model.present_position
        if goal is None or present is None:
            return None
        if bus.protocol == "2.0":
            write = P2_INSTRUCTION + 4 + n * (1 + goal[1])
            read = P2_INSTRUCTION + 4 + n
            if uses_fast_sync_read(bus):
                read, delays = read + FAST_HEADER + n * (FAST_PART + present[1]), 1
            else:
                read, delays = read + n * (P2_STATUS + present[1]), n
        else:  # one sync write; a read instruction and its status per servo
            write = P1_PACKET + 2 + n * (1 + goal[1])
            read, delays = n * (P1_PACKET + 2 + P1_PACKET + present[1]), n
        byte_s = BITS_PER_BYTE / bus.baud
        return write * byte_s, read * byte_s + delays * bus.return_delay_us * 1e-6

    def _packet_handler(self):
        """The SDK's packet handler; on Protocol 2.0 with its CRC computed a word at a time (`dxl_crc`)."""
        ph = self.sdk.PacketHandler(float(self.bus.protocol))
        if float(self.bus.protocol) == 2.0:
            install_crc(ph)
        return ph

    def _encode(self, value: int, size: int, sign_bit: int | None) -> list[int]:
        # what DXL_LOBYTE/HIBYTE of DXL_LOWORD/HIWORD give (little-endian, two's complement), in one call
        return list((value & ((1 << (8 * size)) - 1)).to_bytes(size, "little"))

    def _decode(self, raw: int, size: int, sign_bit: int | None) -> int:
        if sign_bit is not None:  # sign-magnitude (AX-12A load: direction bit 10)
            return -(raw & ((1 << sign_bit) - 1)) if raw & (1 << sign_bit) else raw & ((1 << sign_bit) - 1)
        if size >= 2 and raw >= 1 << (8 * size - 1):  # two's complement (X series)
            return raw - (1 << (8 * size))
        return raw

    def _failure_bits(self, error: int) -> int:
        # 2.0: the alert bit says only that a hardware error is latched; the instruction was done
        return error & ~ALERT if self.bus.protocol == "2.0" else error

    def _error_bits(self, s: ServoSpec, error: int) -> int:
        if self.bus.protocol != "2.0" or not error & ALERT or s.model.hardware_error is None:
            return error
        try:  # the alert bit names no error: Hardware Error Status does
            return self._read(s.id, s.model.hardware_error)[0] or error
        except BusFault:
            return error

    def identify(self) -> list[ServoInfo]:
        """As `SdkDriver.identify`; a servo whose firmware is older than its model's first with Fast
        Sync Read turns the bus back to Sync Read (it would not answer, and break every read)."""
        found = super().identify()
        if any(s.model.fast_read_firmware is None or info.firmware < s.model.fast_read_firmware
               for s, info in zip(self.bus.servos, found)):
            self.fast = False
        return found

    def _positions(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.fast or self._sync_read is None:
            return super()._positions()
        return self._fast_positions()

    def _fast_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """One Fast Sync Read: ((n,) present positions, (n,) each servo's error byte) in bus order;
        BusFault naming the first servo whose part did not come whole or fails its CRC."""
        result = self._call(None, self._sync_read.fastSyncReadTxPacket, settle=False)
        if result != self.sdk.COMM_SUCCESS:
            raise self._fault(None, result)
        packet, result = self._call(None, self.ph.rxPacket, self.port, True, settle=False)
        # COMM_SUCCESS: the packet's own CRC (the last part's) held, so every part is whole; otherwise
        # each part's running CRC says which servo's bytes are bad, and a short packet where it broke
        whole = result == self.sdk.COMM_SUCCESS
        size = self._present[1]
        sign = self.bus.servos[0].model.position_sign_bit
        if whole and len(packet) >= self._parts.size + FAST_HEADER:
            # the usual frame: every part in one unpack (ERR ID data CRC per servo), then the ids checked
            fields = self._parts.unpack_from(bytes(packet), FAST_HEADER)
            if fields[1::4] == self._id_tuple:
                out = np.array([self._decode(raw, size, sign) for raw in fields[2::4]], dtype=np.int64)
                return out, np.array(fields[0::4], dtype=np.int64)
        step = FAST_PART + size
        out = np.empty(len(self.ids), dtype=np.int64)
        errors = np.zeros(len(self.ids), dtype=np.int64)
        crc, done = 0, 0
        for i, sid in enumerate(self.ids.tolist()):
            end = FAST_HEADER + (i + 1) * step
            part = bytes(packet[end - step:end])
            if len(part) < step:  # the chain broke here: this servo sent nothing
                raise self._fault(sid, self.sdk.COMM_RX_TIMEOUT)
            if not whole:
                crc, done = self.ph.updateCRC(crc, packet[done:end - 2], end - 2 - done), end - 2
            if part[1] != sid or not whole and crc != part[-2] | part[-1] << 8:
                raise self._fault(sid, self.sdk.COMM_RX_CORRUPT)
            errors[i] = part[0]
            out[i] = self._decode(int.from_bytes(part[2:2 + size], self.byteorder), size, sign)
        return out, errors
