"""OSC 1.0 packets taken apart strictly (opensoundcontrol.org/spec-1_0): a bundle walked here — its
sizes must fill it exactly, nested at most MAX_BUNDLE_DEPTH deep — and each message decoded by
python-osc, then checked to be exactly its bytes (python-osc skips an unknown type tag and reads a
truncated float as 0.0, for old senders; here either refuses the message).

    for dgram in elements(data):        # ValueError: not a packet (the whole datagram is refused)
        address, params = decode(dgram)  # ValueError: this message is refused
"""

from __future__ import annotations

from typing import Any

#: the OSC argument types taken: numbers and strings, and T F N b so that a command refuses them by
#: name; any other type tag (an array among them) refuses the message
TYPE_TAGS = frozenset("ifdhsTFNb")
#: bundles inside bundles: a show-control program nests one or two
MAX_BUNDLE_DEPTH = 8
_BUNDLE = b"#bundle\x00"
_HEAD = len(_BUNDLE) + 8                             # the tag, then a 64-bit time tag


def elements(data: bytes, depth: int = 0) -> list[bytes]:
    """The message datagrams of a packet, in order (a bundle's time tags are not looked at)."""
    if data.startswith(b"/"):
        return [data]
    if not data.startswith(_BUNDLE):
        raise ValueError("neither an OSC message nor a bundle")
    if depth >= MAX_BUNDLE_DEPTH:
        raise ValueError(f"bundles nested deeper than {MAX_BUNDLE_DEPTH}")
    if len(data) < _HEAD:
        raise ValueError("a bundle cut before its time tag")
    out: list[bytes] = []
    i = _HEAD
    while i < len(data):
        size = int.from_bytes(data[i:i + 4], "big", signed=True)
        i += 4
        if i > len(data) or size <= 0 or size % 4 or i + size > len(data):
            raise ValueError("a bundle element whose size does not fit the bundle")
        out += elements(data[i:i + size], depth + 1)
        i += size
    return out


def decode(dgram: bytes) -> tuple[str, list[Any]]:
    """(address, arguments) of one message, exactly as its bytes say."""
    from pythonosc.osc_message import OscMessage  # the `live` extra, checked by open_input
    from pythonosc.osc_message_builder import OscMessageBuilder
    from pythonosc.parsing.osc_types import get_string
    try:
        address, i = get_string(dgram, 0)
        tags = get_string(dgram, i)[0] if i < len(dgram) else ","
        if not tags.startswith(",") or not set(tags[1:]) <= TYPE_TAGS:
            raise ValueError(f"argument types {tags[:20]!r}: only {''.join(sorted(TYPE_TAGS))} are taken")
        m = OscMessage(dgram)
        rebuilt = OscMessageBuilder(address)
        for value, tag in zip(m.params, tags[1:]):
            rebuilt.add_arg(value, tag)
        exact = rebuilt.build().dgram == dgram or (i == len(dgram) and not m.params)
    except ValueError:
        raise
    except Exception as e:                           # python-osc's ParseError and BuildError, UnicodeError
        raise ValueError(f"not a well-formed message ({type(e).__name__})") from None
    if not exact:
        raise ValueError("its arguments do not fill the message exactly (truncated or padded)")
    return address, list(m.params)
