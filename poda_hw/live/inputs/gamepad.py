"""A gamepad through Linux evdev: its events, read as the kernel writes them, to commands by a mapping
(gamepad_map.py).

The reader decodes `struct input_event` itself (linux/input.h: a struct timeval, then __u16 type,
__u16 code, __s32 value — 24 bytes on a 64-bit kernel) from any file descriptor: an evdev device
opened by the `evdev` package, or a pipe fed recorded events (the tests). Buttons act on press (value
1; repeats and releases do nothing); a hat direction acts when it is pushed; a stick axis becomes a
speed or turn command at most once per `interval_s` (the latest value is sent when the interval
ends, so the stick's rest position always arrives). SYN_DROPPED (the kernel's buffer overran) drops
events up to the next SYN_REPORT and forgets the buttons held (Documentation/input/event-codes.rst).
"""

from __future__ import annotations

import glob
import os
import struct
import time

from ...errors import PodaError
from ..inbox import Inbox
from .base import Input
from .gamepad_map import Action, Mapping, load_mapping

#: struct input_event in the machine's native layout (timeval of two longs, then type, code, value)
EVENT = struct.Struct("llHHi")
EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03
SYN_REPORT, SYN_DROPPED = 0, 3
#: an axis value change smaller than this fraction of its `max` is not a new command
AXIS_RESOLUTION = 0.005
#: the gamepad buttons' code range (BTN_GAMEPAD = BTN_SOUTH 0x130 .. BTN_THUMBR 0x13e)
GAMEPAD_BUTTONS = range(0x130, 0x13F)


class GamepadInput(Input):
    """Events read from `fd` into commands by `mapping`; `ranges` gives each axis code's (min, max)
    (the device's absinfo); `device` (an evdev.InputDevice or None) is closed with the input."""

    source = "gamepad"

    def __init__(self, inbox: Inbox, fd: int, mapping: Mapping, gait_names: list[str],
                 posture_names: list[str], ranges: dict[int, tuple[int, int]], *, name: str = "gamepad",
                 device: object = None, walking: bool = True) -> None:
        super().__init__(inbox, fd)
        self.mapping, self.ranges, self.name, self.device = mapping, dict(ranges), name, device
        self.gaits, self.postures = list(gait_names), list(posture_names)
        self.walking = walking
        self.held: set[int] = set()
        self._buffer = b""
        self._dropping = False
        self._hat_at: dict[int, int] = {}
        #: kind → (value waiting to be sent or None, value last sent, when it was sent)
        self._axis: dict[str, list] = {k: [None, 0.0, -1e9] for k in mapping.axes}

    # -- reading -------------------------------------------------------------------------------------

    def _ready(self) -> bool:
        try:
            data = os.read(self.fd, EVENT.size * 64)
        except (BlockingIOError, InterruptedError):
            return True                              # evdev opens the device non-blocking
        except OSError:
            return False                             # ENODEV: unplugged
        if not data:
            return False
        self.feed(data, time.monotonic())
        return True

    def feed(self, data: bytes, now_s: float) -> None:
        """Bytes of whole or split input_event structs."""
        self._buffer += data
        whole = len(self._buffer) - len(self._buffer) % EVENT.size
        for _, _, type_, code, value in EVENT.iter_unpack(self._buffer[:whole]):
            self.event(type_, code, value, now_s)
        self._buffer = self._buffer[whole:]

    def event(self, type_: int, code: int, value: int, now_s: float) -> None:
        if type_ == EV_SYN:
            if code == SYN_DROPPED:
                self._dropping = True
                self.held.clear()
            elif code == SYN_REPORT:
                self._dropping = False
            return
        if self._dropping:
            return
        if type_ == EV_KEY:
            self._button(code, value)
        elif type_ == EV_ABS:
            self._abs(code, value, now_s)

    def _button(self, code: int, value: int) -> None:
        if value == 0:
            self.held.discard(code)
            return
        if value != 1:
            return                                   # autorepeat
        self.held.add(code)
        together = self.mapping.estop_together
        if together and code in together and self.held.issuperset(together):
            self.make("estop")
        action = self.mapping.buttons.get(code)
        if action is not None:
            self.act(action)

    def _abs(self, code: int, value: int, now_s: float) -> None:
        for kind, axis in self.mapping.axes.items():
            if axis.code == code:
                lo, hi = self.ranges.get(code, (-32768, 32767))
                self._axis[kind][0] = axis.value(value, lo, hi)
        self._send_axes(now_s)
        was = self._hat_at.get(code, 0)
        direction = (value > 0) - (value < 0)
        self._hat_at[code] = direction
        if direction and direction != was:
            action = self.mapping.hats.get((code, direction))
            if action is not None:
                self.act(action)

    def _send_axes(self, now_s: float) -> None:
        for kind, state in self._axis.items():
            waiting, sent, at = state
            if waiting is None or now_s - at < self.mapping.interval_s:
                continue
            state[0] = None
            if abs(waiting - sent) >= AXIS_RESOLUTION * self.mapping.axes[kind].max or \
                    (waiting == 0.0 and sent != 0.0):
                state[1], state[2] = waiting, now_s
                self.make(kind, round(waiting, 6))

    def _timeout_s(self) -> float | None:
        due = [at + self.mapping.interval_s for waiting, _, at in self._axis.values() if waiting is not None]
        return max(0.0, min(due) - time.monotonic()) if due else None

    def _tick(self, now_s: float) -> None:
        self._send_axes(now_s)

    # -- actions -------------------------------------------------------------------------------------

    def act(self, action: Action) -> None:
        if action.kind in ("gait", "posture"):
            target = action.target(self.gaits if action.kind == "gait" else self.postures)
            if target is None:
                self.reject(f"{action}: the figure has no such {action.kind}")
            elif action.kind == "gait":
                self.make("gait", target)
            else:
                self.make("posture", target, *(() if action.seconds is None else (action.seconds,)))
            return
        kind = action.kind
        if kind == "toggle":
            kind = "stop" if self.walking else "start"
        if kind in ("start", "stop"):
            self.walking = kind == "start"
        self.make(kind)

    def _release(self) -> None:
        if self.device is not None:
            self.device.close()                      # type: ignore[attr-defined]

    def help_lines(self) -> list[str]:
        units = {"speed": "m/s", "turn": "deg/s"}
        m = self.mapping
        axes = "  ".join(f"{a.name} {a.kind} (max {a.max:g} {units[a.kind]})" for a in m.axes.values())
        controls: list[tuple[int | tuple[int, int], Action]] = [*m.buttons.items(), *m.hats.items()]
        acts = [f"{m.labels[c]} {self._shown(a)}" for c, a in controls if self._shown(a)]
        lines = [f"gamepad {self.name}: {axes or 'no axes mapped'}"]
        lines += ["  " + "   ".join(acts[i:i + 4]) for i in range(0, len(acts), 4)]
        if m.estop_together:
            lines.append(f"  {' + '.join(m.labels[c] for c in m.estop_together)} together: E-STOP (torque off)")
        return lines

    def _shown(self, action: Action) -> str:
        """What `action` does on this figure ("gait trot", "estop"), "" when nothing."""
        if action.kind not in ("gait", "posture"):
            return action.kind
        target = action.target(self.gaits if action.kind == "gait" else self.postures)
        seconds = "" if action.seconds is None else f" {action.seconds:g} s"
        return "" if target is None else f"{action.kind} {target}{seconds}"


def open_gamepad(inbox: Inbox, gait_names: list[str], posture_names: list[str], device: str | None,
                 mapping_path: str | None) -> GamepadInput:
    """The gamepad `device` (an evdev path, or a part of a device's name; None: the first gamepad)
    read with the mapping file `mapping_path` (None: the shipped default); PodaError when none fits."""
    import evdev
    mapping = load_mapping(mapping_path, gait_names, posture_names)
    dev = _find_device(evdev, device)
    absinfo = dict(dev.capabilities(absinfo=True).get(EV_ABS, []))
    ranges = {code: (info.min, info.max) for code, info in absinfo.items()}
    return GamepadInput(inbox, dev.fd, mapping, gait_names, posture_names, ranges, name=f"{dev.name} ({dev.path})",
                        device=dev)


def _find_device(evdev, wanted: str | None):
    """The evdev.InputDevice `wanted` names (see open_gamepad); PodaError naming what there is."""
    def opened(path: str):
        try:
            return evdev.InputDevice(path)
        except PermissionError:
            raise PodaError(f"--input gamepad:{path}: permission denied; add yourself to the 'input' group "
                            f"(sudo usermod -aG input $USER, then log in again)") from None
        except OSError as e:
            raise PodaError(f"--input gamepad:{path}: cannot open it: {e.strerror or e}") from None

    if wanted is not None and os.path.exists(wanted):
        return opened(wanted)
    if wanted is not None and wanted.startswith("/"):
        raise PodaError(f"--input gamepad:{wanted}: no such device")
    found = []
    for path in sorted(glob.glob("/dev/input/event*")):
        try:
            dev = evdev.InputDevice(path)
        except OSError:
            continue
        keys = dev.capabilities().get(EV_KEY, [])
        fits = (wanted.lower() in dev.name.lower()) if wanted is not None else \
            any(k in GAMEPAD_BUTTONS for k in keys)
        if fits:
            return dev
        found.append(f"{path} ({dev.name})")
        dev.close()
    what = f"no input device named {wanted!r}" if wanted is not None else "no gamepad found"
    seen = f"; the devices: {', '.join(found)}" if found else " (no readable device in /dev/input)"
    raise PodaError(f"--input gamepad{':' + wanted if wanted else ''}: {what}{seen}")
