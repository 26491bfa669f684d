"""The keyboard in the terminal: keys to commands.

    ↑ / w, ↓ / s     speed up / down by speed_step_mps (never below 0)
    ← / a, → / d     turn left / right by turn_step_dps (left positive); 0 walks straight (turn 0)
    1..9             the figure's gaits, in their order
    space            stop, or start again when stopped
    letters          postures: each posture's first letter not taken, in the figure's order
    Esc              e-stop (torque off at once)
    q                a controlled stop, and `quit_requested` is set (the program ends once stopped)

The terminal goes into cbreak mode (no echo, a key at a time; ISIG kept, so Ctrl-C still sends
SIGINT for the program's controlled stop) and its attributes are restored by `close()` — which the
program calls in a `finally` (or a `with`), so an exception or a signal restores them too.
"""

from __future__ import annotations

import os
import termios
import threading
import time
import tty

from ...config import bounds
from ...errors import PodaError
from .base import Input
from .keys import KeyDecoder

#: the default steps of one key press
SPEED_STEP_MPS = 0.01
TURN_STEP_DPS = 10.0
#: keys the map itself uses (a posture takes the first letter of its name not among these)
RESERVED = set("wasdq")
_READ_BYTES = 1024


def posture_keys(posture_names: list[str]) -> dict[str, str]:
    """letter → posture name: each posture's first letter (a-z, of its lower-cased name) that neither
    the map nor an earlier posture took; a posture with none free gets no key."""
    keys: dict[str, str] = {}
    for name in posture_names:
        letter = next((c for c in name.lower() if "a" <= c <= "z" and c not in RESERVED and c not in keys),
                      None)
        if letter is not None:
            keys[letter] = name
    return keys


class KeyboardInput(Input):
    """Keys read from the terminal `fd` (a tty) into commands; `speed_mps` is the walk's speed when it
    starts (the first ↑ adds a step to it), `walking` whether it walks (what space does first)."""

    source = "keyboard"

    def __init__(self, inbox, fd: int, gait_names: list[str], posture_names: list[str], *,
                 speed_mps: float = 0.0, walking: bool = True, speed_step_mps: float = SPEED_STEP_MPS,
                 turn_step_dps: float = TURN_STEP_DPS) -> None:
        if fd < 0 or not os.isatty(fd):
            raise PodaError("--input keyboard: standard input is not a terminal; run it in one, or use "
                            "--input osc or gamepad")
        self._saved = termios.tcgetattr(fd)
        super().__init__(inbox, fd)
        self.gaits = list(gait_names)[:9]
        self.postures = posture_keys(posture_names)
        self.speed_mps = float(speed_mps)
        self.turn_dps = 0.0
        self.walking = walking
        self.speed_step_mps = speed_step_mps
        self.turn_step_dps = turn_step_dps
        self.quit_requested = threading.Event()
        self._keys = KeyDecoder()
        tty.setcbreak(fd, termios.TCSANOW)

    def _ready(self) -> bool:
        try:
            data = os.read(self.fd, _READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            return False                             # the terminal hung up (EIO on a closed pty)
        if not data:
            return False
        for key in self._keys.feed(data, time.monotonic()):
            self.press(key)
        return True

    def _timeout_s(self) -> float | None:
        due = self._keys.due_s()
        return None if due is None else max(0.0, due - time.monotonic())

    def _tick(self, now_s: float) -> None:
        for key in self._keys.expire(now_s):
            self.press(key)

    def press(self, key: str) -> None:
        """One key (a KeyDecoder name) → its command, or a rejection when it is not mapped."""
        k = key.lower() if len(key) == 1 else key
        if k in ("up", "w", "down", "s"):
            step = self.speed_step_mps if k in ("up", "w") else -self.speed_step_mps
            self.speed_mps = min(max(round(self.speed_mps + step, 9), 0.0), bounds.MAX_SPEED_MPS)
            self.make("speed", self.speed_mps)
        elif k in ("left", "a", "right", "d", "0"):
            step = {"left": 1, "a": 1, "right": -1, "d": -1}.get(k, 0) * self.turn_step_dps
            limit = bounds.MAX_TURN_RATE_DPS
            self.turn_dps = 0.0 if k == "0" else min(max(round(self.turn_dps + step, 9), -limit), limit)
            self.make("turn", self.turn_dps)
        elif k.isdigit() and 1 <= int(k) <= len(self.gaits):
            self.make("gait", self.gaits[int(k) - 1])
        elif k == "space":
            self.walking = not self.walking
            self.make("start" if self.walking else "stop")
        elif k in self.postures:
            self.make("posture", self.postures[k])
        elif k == "esc":
            self.make("estop")
        elif k == "q":
            self.walking = False
            self.make("stop")
            self.quit_requested.set()
        else:
            self.reject(f"key {key!r} does nothing")

    def _release(self) -> None:
        termios.tcsetattr(self.fd, termios.TCSAFLUSH, self._saved)

    def help_lines(self) -> list[str]:
        gaits = "  ".join(f"{i} {g}" for i, g in enumerate(self.gaits, 1))
        postures = "  ".join(f"{k} {n}" for k, n in self.postures.items())
        lines = [f"↑/w ↓/s speed ±{self.speed_step_mps:g} m/s   ←/a →/d turn ±{self.turn_step_dps:g} deg/s   "
                 f"0 straight",
                 f"gaits: {gaits}" if gaits else "gaits: (none)",
                 "space stop/start   q stop and quit   Esc E-STOP (torque off)"]
        if postures:
            lines.insert(2, f"postures: {postures}")
        return lines
