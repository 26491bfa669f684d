"""Feetech servos through `scservo_sdk`: STS/SMS (little-endian) and SCS (big-endian).

scservo_sdk keeps its byte order in a module global set by `PacketHandler(0|1)`, so one process can
speak only one of the two: opening an SCS bus while an STS bus is open (or the reverse) is refused,
and a rig that mixes them is refused at load. STS has sync read; SCS is read servo by servo.
"""

from __future__ import annotations

from ..errors import PodaError
from .base import BusSpec
from .sdkbus import SdkDriver

_ENDS = {"sts": 0, "scs": 1}  # scservo_sdk PacketHandler argument: 0 little-endian, 1 big-endian
_ORDER = {"sts": "STS, little-endian", "scs": "SCS, big-endian"}
_open_buses: dict[str, str] = {}  # open bus name -> protocol, in this process


class FeetechDriver(SdkDriver):
    protocols = ("sts", "scs")
    # scservo_sdk PortHandler.getCFlagBaud's list (checked against the SDK in the tests).
    bauds = (4800, 9600, 14400, 19200, 38400, 57600, 115200, 128000, 250000, 500000, 1000000)
    sdk_module = "scservo_sdk"
    extra = "feetech"
    sync_read_protocols = ("sts",)
    max_id = 253  # STS3215 datasheet and memory table: ID 0-253

    @classmethod
    def check_buses(cls, buses: list[BusSpec]) -> list[tuple[int, str]]:
        first = next((b for b in buses if b.protocol in _ENDS), None)
        return [(i, f"speaks {_ORDER[b.protocol]} but bus '{first.name}' speaks {_ORDER[first.protocol]}: "
                    "scservo_sdk's byte order is process-global, so one process cannot drive both")
                for i, b in enumerate(buses) if first and b.protocol in _ENDS and b.protocol != first.protocol]

    def open(self) -> None:
        clash = next((n for n, p in _open_buses.items() if p != self.bus.protocol), None)
        if clash:
            raise PodaError(
                f"bus '{self.bus.name}' speaks {_ORDER[self.bus.protocol]} but bus '{clash}' "
                f"({_ORDER[_open_buses[clash]]}) is open in this process: scservo_sdk's byte order is "
                "process-global; run the two buses in separate processes")
        super().open()
        _open_buses[self.bus.name] = self.bus.protocol

    def close(self):
        try:
            return super().close()
        finally:
            _open_buses.pop(self.bus.name, None)

    def _packet_handler(self):
        return self.sdk.PacketHandler(_ENDS[self.bus.protocol])

    @property
    def byteorder(self) -> str:
        return "big" if _ENDS[self.bus.protocol] else "little"

    def _encode(self, value: int, size: int, sign_bit: int | None) -> list[int]:
        sdk = self.sdk
        if sign_bit is not None:
            value = sdk.SCS_TOSCS(value, sign_bit)
        if size == 1:
            return [sdk.SCS_LOBYTE(value)]
        if size == 2:
            return [sdk.SCS_LOBYTE(value), sdk.SCS_HIBYTE(value)]
        lo, hi = sdk.SCS_LOWORD(value), sdk.SCS_HIWORD(value)
        return [sdk.SCS_LOBYTE(lo), sdk.SCS_HIBYTE(lo), sdk.SCS_LOBYTE(hi), sdk.SCS_HIBYTE(hi)]

    def _decode(self, raw: int, size: int, sign_bit: int | None) -> int:
        return self.sdk.SCS_TOHOST(raw, sign_bit) if sign_bit is not None else raw
