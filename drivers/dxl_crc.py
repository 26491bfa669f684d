"""The CRC of Dynamixel Protocol 2.0 (CRC-16/BUYPASS: poly 0x8005, init 0, not reflected; ROBOTIS
e-manual, "CRC Calculation", emanual.robotis.com/docs/en/dxl/crc/) sixteen bits at a time, for
dynamixel_sdk's packet handler to call.

The SDK's own `Protocol2PacketHandler.updateCRC(crc, data, size)` builds its 256-entry table on every
call and takes one Python step a byte: ~30 µs for the 104-byte Fast Sync Read reply on this machine
(60 µs at load 10), on the stream's critical path (the reply's last byte → the positions decoded). This
is the same function — the same arguments, the same result, checked against the SDK's own over random
packets in tests/test_dxl_crc.py — stepping a 16-bit word at a time through a 65536-entry table
(one register width: the word XORed into the register, the table gives the register after its sixteen
shifts), the words unpacked by `struct` in one call. The SDK still frames, stuffs and parses every
packet: `install(ph)` sets it on one packet handler instance (`PacketHandler(2.0)` makes a new one per
call), not on the SDK's class.

    install(ph)                      # ph: the driver's dynamixel_sdk Protocol2PacketHandler
    update_crc(0, list(b"123456789"), 9) == 0xFEE8
"""

from __future__ import annotations

import struct
from functools import lru_cache

POLY = 0x8005


def _byte_table() -> list[int]:
    """The register after shifting one byte through it: T8[i] for the register (i << 8)."""
    out = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ POLY) if c & 0x8000 else (c << 1)
        out.append(c & 0xFFFF)
    return out


T8 = _byte_table()


@lru_cache(maxsize=1)
def word_table() -> list[int]:
    """T16[w]: the register w after sixteen shifts (two byte steps of T8 from crc = w, data 0): built on
    first use (~40 ms), a list (~2.4 MB: indexing it is a third faster than an array's, which makes an
    int object per lookup)."""
    t = []
    for w in range(65536):
        c = ((w << 8) ^ T8[w >> 8]) & 0xFFFF
        t.append(((c << 8) ^ T8[c >> 8]) & 0xFFFF)
    return t


def update_crc(crc_accum: int, data_blk_ptr, data_blk_size: int) -> int:
    """dynamixel_sdk's `updateCRC`: the CRC register `crc_accum` after the first `data_blk_size` bytes of
    `data_blk_ptr` (a list of ints 0..255, as the SDK keeps its packets)."""
    data = bytes(data_blk_ptr[:data_blk_size])
    n = len(data) >> 1
    t = word_table()
    crc = crc_accum & 0xFFFF
    for w in struct.unpack_from(f">{n}H", data):
        crc = t[crc ^ w]
    if len(data) & 1:
        crc = ((crc << 8) ^ T8[(crc >> 8) ^ data[-1]]) & 0xFFFF
    return crc


def install(ph) -> None:
    """`update_crc` in place of the SDK's on the packet handler instance `ph` (Protocol 2.0)."""
    word_table()
    ph.updateCRC = update_crc
