"""Terminal bytes to key names: printable characters as themselves, "up" "down" "left" "right" for the
arrow keys, "esc" for Esc pressed alone, "space", and "unknown:<repr>" for any other sequence.

An arrow key arrives as ESC [ A (or ESC O A, the terminal's application mode: ECMA-48 §5.4 CSI and
SS3); Esc alone is the one byte ESC. They are told apart by time: an ESC followed by nothing for
ESC_WAIT_S is Esc. A sequence split across reads is kept until it completes.

    keys = KeyDecoder()
    keys.feed(b"\\x1b[Aw", now_s)  # -> ["up", "w"]
    keys.feed(b"\\x1b", now_s)     # -> [] (Esc or the start of an arrow)
    keys.expire(now_s + 0.1)      # -> ["esc"]
"""

from __future__ import annotations

#: how long a lone ESC waits for the rest of a sequence before it reads as Esc (s): a terminal writes
#: a key's sequence at once; a remote one split by the network is rarely 50 ms apart
ESC_WAIT_S = 0.05
#: a control sequence longer than this is garbage: dropped as unknown
MAX_SEQUENCE = 16

_ESC = 0x1B
_FINAL = {"A": "up", "B": "down", "C": "right", "D": "left"}


class KeyDecoder:
    """Bytes from a terminal in cbreak mode → key names (the module docstring)."""

    def __init__(self) -> None:
        self._pending = bytearray()
        self._since_s = 0.0

    def feed(self, data: bytes, now_s: float) -> list[str]:
        """The keys `data` completes, in order; an unfinished sequence is kept for the next call."""
        if not self._pending:
            self._since_s = now_s
        self._pending += data
        keys: list[str] = []
        while self._pending:
            key, used = _one(bytes(self._pending))
            if key is None:
                break
            keys.append(key)
            del self._pending[:used]
            self._since_s = now_s
        return keys

    def due_s(self) -> float | None:
        """When `expire` must be called (time.monotonic), None with nothing pending."""
        return self._since_s + ESC_WAIT_S if self._pending else None

    def expire(self, now_s: float) -> list[str]:
        """A pending sequence that waited ESC_WAIT_S: a lone ESC is Esc, anything else unknown."""
        if not self._pending or now_s < self._since_s + ESC_WAIT_S:
            return []
        rest = bytes(self._pending)
        self._pending.clear()
        return ["esc"] if rest == bytes([_ESC]) else [f"unknown:{rest!r}"]


def _one(buf: bytes) -> tuple[str | None, int]:
    """(the key at the start of `buf`, bytes it used), or (None, 0) when it needs more bytes."""
    if buf[0] != _ESC:
        return _character(buf)
    if len(buf) == 1:
        return None, 0                               # Esc alone, or the start of a sequence: wait
    if buf[1:2] not in (b"[", b"O"):
        return "esc", 1                              # Esc, then another key (or Esc again)
    # CSI: parameter and intermediate bytes 0x20-0x3F, then a final byte 0x40-0x7E; SS3: a final byte
    for i in range(2, min(len(buf), MAX_SEQUENCE)):
        c = buf[i]
        if 0x40 <= c <= 0x7E:
            seq = buf[:i + 1]
            if chr(c) in _FINAL and seq[2:-1] in (b"", b"1"):
                return _FINAL[chr(c)], i + 1
            return f"unknown:{seq!r}", i + 1
        if buf[1:2] == b"O" or not 0x20 <= c <= 0x3F:
            return f"unknown:{buf[:i + 1]!r}", i + 1
    if len(buf) >= MAX_SEQUENCE:
        return f"unknown:{buf[:MAX_SEQUENCE]!r}", MAX_SEQUENCE
    return None, 0


def _character(buf: bytes) -> tuple[str | None, int]:
    """The UTF-8 character at the start of `buf` as a key ("space", itself, or unknown when it is a
    control character or not UTF-8), or (None, 0) while incomplete."""
    b = buf[0]
    if b == 0x20:
        return "space", 1
    n = 1 if b < 0x80 else 2 if b >> 5 == 0b110 else 3 if b >> 4 == 0b1110 else 4 if b >> 3 == 0b11110 else 0
    if n == 0:
        return f"unknown:{buf[:1]!r}", 1
    if len(buf) < n:
        return None, 0
    try:
        text = buf[:n].decode()
    except UnicodeDecodeError:
        return f"unknown:{buf[:1]!r}", 1
    return (text if text.isprintable() else f"unknown:{buf[:n]!r}"), n
