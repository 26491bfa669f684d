"""Live inputs: the keyboard, a gamepad and OSC, each turning what it reads into commands in an Inbox
(docs/live.md).

    inp = open_input("osc:127.0.0.1:9000", inbox, engine_gait_names, figure_posture_names)
    inp.start()
    try:
        ...                      # the frame loop takes from `inbox`; show inp.help_lines()
    finally:
        inp.close()

The specs: `keyboard` (the terminal on standard input), `gamepad[:DEVICE][:MAPPING.toml]` (DEVICE an
evdev path such as /dev/input/event5 or a part of the device's name; without it the first gamepad
found; MAPPING a mapping file, configs/inputs/gamepad.toml by default), `osc[:[HOST:]PORT]` (127.0.0.1
and 9000 by default; port 0: the system picks one).
"""

from __future__ import annotations

import importlib.util
import sys

from ...errors import PodaError
from ..inbox import Inbox
from .base import Input

KINDS = ("keyboard", "gamepad", "osc")


def open_input(spec: str, inbox: Inbox, gait_names: list[str], posture_names: list[str], *,
               speed_mps: float = 0.0) -> Input:
    """The input `spec` names, ready to `start()`; `speed_mps` is the walk's speed when it starts (what
    the keyboard's ↑ adds to). PodaError (one line) for a bad spec, a missing device or extra."""
    kind, _, rest = spec.strip().partition(":")
    if kind == "keyboard" and not rest:
        from .keyboard import KeyboardInput
        try:
            fd = sys.stdin.fileno()
        except (AttributeError, ValueError, OSError):
            fd = -1
        return KeyboardInput(inbox, fd, gait_names, posture_names, speed_mps=speed_mps)
    if kind == "osc":
        _need("pythonosc", "python-osc", spec)
        from .osc import OscInput
        host, port = _host_port(rest, spec)
        return OscInput(inbox, gait_names, posture_names, host, port)
    if kind == "gamepad":
        if not sys.platform.startswith("linux"):
            raise PodaError(f"--input {spec}: gamepads are read through Linux evdev; on {sys.platform} use "
                            f"--input keyboard or osc")
        _need("evdev", "evdev", spec)
        from .gamepad import open_gamepad
        device, mapping = _device_mapping(rest)
        return open_gamepad(inbox, gait_names, posture_names, device, mapping)
    raise PodaError(f"--input {spec!r}: not an input; the inputs are keyboard, gamepad[:DEVICE][:MAPPING.toml], "
                    f"osc[:[HOST:]PORT]")


def _need(module: str, package: str, spec: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise PodaError(f"--input {spec}: needs {package}: pip install 'poda_hw[live]'")


def _host_port(rest: str, spec: str) -> tuple[str, int]:
    """(host, port) of `osc:[[HOST:]PORT]`; an IPv6 host may be bracketed ([::1]:9000)."""
    from .osc import DEFAULT_HOST, DEFAULT_PORT
    if not rest:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = rest.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    if sep and not host:
        raise PodaError(f"--input {spec}: no host before the port; write osc:HOST:PORT or osc:PORT")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise PodaError(f"--input {spec}: {port_text!r} is not a UDP port (0..65535; 0: any free one)")
    return host, port


def _device_mapping(rest: str) -> tuple[str | None, str | None]:
    """(device, mapping file) of `gamepad:[DEVICE][:MAPPING.toml]` (a device path may hold colons)."""
    if rest.endswith(".toml"):
        device, _, mapping = rest.rpartition(":")
        return device or None, mapping
    return rest or None, None
