"""OSC over UDP (Open Sound Control 1.0, opensoundcontrol.org/spec-1_0; packets taken apart by osc_wire) for show
control: QLab, TouchDesigner, a phone app. Each message becomes one command:

    /poda/speed f         m/s                     /poda/start  /poda/stop  /poda/estop   (no argument)
    /poda/turn f          deg/s, left positive    /poda/look x y z   world point (m); /poda/look: release
    /poda/gait s          a gait of the figure    /poda/period f     s
    /poda/posture s [f]   a posture [in seconds]  /poda/path s       a path spec (docs/paths.md)
    /poda/ping            answered with /poda/pong i i (commands received, messages rejected) to the sender

Numbers may be sent as int32, int64, float32 or float64. Anything else — a garbage datagram, an unknown
address (patterns are not expanded), a wrong type or count, NaN, inf, a value out of its range, a gait or
posture the figure does not have — is rejected (counted in the inbox, logged) and never reaches the
engine; a bundle's messages are taken one by one, in order, at once (time tags are not waited for).
The socket binds 127.0.0.1:DEFAULT_PORT unless told otherwise.
"""

from __future__ import annotations

import errno
import socket
from typing import Any

from ...errors import PodaError
from ..inbox import Inbox
from .base import Input
from .osc_wire import decode, elements

DEFAULT_HOST = "127.0.0.1"
#: the port most OSC tools suggest first; QLab and TouchDesigner send to any port given
DEFAULT_PORT = 9000
#: the largest UDP payload (IPv4: 65,535 less the IP and UDP headers)
MAX_DATAGRAM = 65507
#: address → command kind; "ping" is the server's own
ADDRESSES = {f"/poda/{k}": k for k in ("speed", "turn", "gait", "posture", "start", "stop", "estop", "look",
                                       "period", "path", "ping")}


class OscInput(Input):
    """An OSC server on UDP `host`:`port` (port 0: one the system picks; `address` tells which)."""

    source = "osc"

    def __init__(self, inbox: Inbox, gait_names: list[str], posture_names: list[str],
                 host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
        from pythonosc.osc_message_builder import OscMessageBuilder  # the `live` extra, checked by open_input
        self._builder = OscMessageBuilder
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except (OSError, OverflowError) as e:
            sock.close()
            why = "in use by another program" if getattr(e, "errno", None) == errno.EADDRINUSE else \
                getattr(e, "strerror", None) or str(e)
            raise PodaError(f"--input osc:{host}:{port}: cannot listen there: {why}") from None
        sock.setblocking(False)
        self.sock = sock
        self.gaits, self.postures = list(gait_names), list(posture_names)
        super().__init__(inbox, sock.fileno())

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the server listens on."""
        host, port = self.sock.getsockname()[:2]
        return host, port

    def _ready(self) -> bool:
        for _ in range(64):                          # what arrived, without starving the wake-up pipe
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:                     # an ICMP error from an earlier reply: not ours to end on
                self.reject(f"socket: {e.strerror or e}")
                continue
            try:
                self.datagram(data, sender)
            except Exception as e:                   # no datagram ends the server
                self.reject(f"a datagram from {_who(sender)} failed: {type(e).__name__}: {e}")
        return True

    def datagram(self, data: bytes, sender: Any) -> None:
        """One datagram: each of its messages → a command, a ping's answer, or a rejection."""
        try:
            dgrams = elements(data)
        except ValueError as e:
            self.reject(f"not an OSC packet ({len(data)} bytes from {_who(sender)}): {e}")
            return
        for dgram in dgrams:
            try:
                address, params = decode(dgram)
            except ValueError as e:
                self.reject(f"a message from {_who(sender)}: {e}")
                continue
            self.message(address, params, sender)

    def message(self, address: str, params: list, sender: Any) -> None:
        kind = ADDRESSES.get(address)
        if kind is None:
            self.reject(f"unknown address {address[:80]!r} from {_who(sender)}; the addresses are "
                        f"{', '.join(ADDRESSES)}")
            return
        if kind == "ping":
            self._pong(params, sender)
            return
        if kind == "gait" and len(params) == 1 and isinstance(params[0], str) and params[0] not in self.gaits:
            self.reject(f"{address}: no gait {params[0][:40]!r}: the figure's are {', '.join(self.gaits)}")
        elif kind == "posture" and params and isinstance(params[0], str) and params[0] not in self.postures:
            self.reject(f"{address}: no posture {params[0][:40]!r}: the figure's are "
                        f"{', '.join(self.postures) or '(none)'}")
        else:
            self.make(kind, *params)

    def _pong(self, params: list, sender: Any) -> None:
        if params:
            self.reject(f"/poda/ping takes no argument, got {len(params)}")
            return
        b = self._builder("/poda/pong")
        b.add_arg(self.inbox.received % 2 ** 31, "i")
        b.add_arg(sum(self.inbox.rejected_counts.values()) % 2 ** 31, "i")
        try:
            self.sock.sendto(b.build().dgram, sender)
        except OSError as e:
            self.reject(f"/poda/pong to {_who(sender)}: {e.strerror or e}")

    def _release(self) -> None:
        self.sock.close()

    def help_lines(self) -> list[str]:
        host, port = self.address
        where = f"{host}:{port}" + ("" if host in ("127.0.0.1", "::1") else
                                    "  (open to the network: anyone who reaches it steers the puppet)")
        return [f"OSC on udp {where}: /poda/speed f  /poda/turn f  /poda/gait s  /poda/posture s [f]",
                "  /poda/start  /poda/stop  /poda/estop  /poda/look x y z  /poda/period f  /poda/path s  "
                "/poda/ping"]


def _who(sender: Any) -> str:
    return f"{sender[0]}:{sender[1]}" if isinstance(sender, tuple) and len(sender) >= 2 else str(sender)
