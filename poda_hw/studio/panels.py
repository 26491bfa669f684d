"""The studio's panels: every control turns into a live `Command` (poda_hw/live/commands.py) put in the
inbox, as `poda drive`'s inputs do — the same validation, the same frame source.

    panels = Panels(server, inbox, gaits=["walk", "trot"], postures=["sit"], speed_mps=0.04,
                    period_s=1.2, duty=0.75)

Labels are stable (tests and people find controls by them): `E-STOP` (first, outside every folder:
always visible), `Start`, `Stop`, `Speed (m/s)`, `Turn (deg/s)`, `Pad`, `Gait`, `Posture`, `Period (s)`,
`Duty`, `Follow`. A value `Command.make` refuses is shown in the message line (`say`), the control put
back, and nothing is sent; what the engine refuses comes back through the performer's `say`.

Driving by hand (drivepad.py): the pad (a 2-D area in the Drive folder, speed up, turn sideways)
writes "SPEED TURN" into the `Pad` text field, and the keys (viser's command hotkeys: arrows or
W/A/S/D step the speed and the turn, space = Stop, Escape = E-STOP) step the sliders: every way ends
in the `Speed (m/s)` and `Turn (deg/s)` sliders' own `speed` and `turn` commands.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from ..errors import PodaError
from ..live.commands import Command
from ..live.inbox import Inbox
from .drivepad import KEYS, SPEED_KEY_STEPS, TURN_KEY_STEP_DPS, pad_html, pad_value, parse_pad

#: the source the studio's commands are recorded with
SOURCE = "studio"
#: the turn slider's range (deg/s, either way) and the speed slider's top, a multiple of the start speed
MAX_TURN_DPS = 90.0
SPEED_RANGE = 4.0
MIN_TOP_SPEED_MPS = 0.1


class Panels:
    """The GUI of the studio in `server`, sending to `inbox`. `message` shows the last refusal or what
    was sent; `status` the engine's state (set by the studio's display thread)."""

    def __init__(self, server: viser.ViserServer, inbox: Inbox, *, gaits: list[str], postures: list[str],
                 speed_mps: float, period_s: float, duty: float):
        self.inbox, self.server = inbox, server
        self._from_pad = False
        self._last: dict[str, Any] = {}         # each control's value last sent, by label
        gui = server.gui
        self.estop = gui.add_button("E-STOP", color="red")
        self.estop.on_click(self.estop_clicked)
        self.message = gui.add_markdown("ready")
        self.status = gui.add_markdown("")
        with gui.add_folder("Drive"):
            self.start = gui.add_button("Start", color="green")
            self.start.on_click(self._click("start"))
            self.stop = gui.add_button("Stop")
            self.stop.on_click(self._click("stop"))
            top = max(MIN_TOP_SPEED_MPS, SPEED_RANGE * speed_mps)
            self.speed = gui.add_slider("Speed (m/s)", min=0.0, max=round(top, 3), step=0.001,
                                        initial_value=round(speed_mps, 3))
            self._on(self.speed, "speed")
            self.turn = gui.add_slider("Turn (deg/s)", min=-MAX_TURN_DPS, max=MAX_TURN_DPS, step=1.0,
                                       initial_value=0.0)
            self._on(self.turn, "turn")
            self.pad_view = gui.add_html(pad_html(self.speed.max, MAX_TURN_DPS, self.speed.value, 0.0))
            self.pad = gui.add_text("Pad", initial_value=pad_value(self.speed.value, 0.0),
                                    hint="speed (m/s) and turn (deg/s) the pad above writes; or type them")
            self.pad.on_update(self._padded)
            self.speed.on_update(lambda _: self._show_pad())
            self.turn.on_update(lambda _: self._show_pad())
            self.gait = gui.add_button_group("Gait", options=gaits)
            self.gait.on_click(self._click("gait", named=True))
            self.posture = gui.add_button_group("Posture", options=postures) if postures else None
            if self.posture is not None:
                self.posture.on_click(self._click("posture", named=True))
        with gui.add_folder("Gait timing"):
            self.period = gui.add_number("Period (s)", initial_value=round(period_s, 3), step=0.01)
            self._on(self.period, "period")
            self.duty = gui.add_number("Duty", initial_value=round(duty, 3), step=0.01)
            self._on(self.duty, "duty")
        with gui.add_folder("View"):
            self.follow = gui.add_checkbox("Follow", initial_value=False)
        self.keys = [self._key(label, hotkey, action) for label, hotkey, action in KEYS]

    def _key(self, label: str, hotkey: Any, action: str) -> Any:
        """A command-palette entry with its hotkey doing `action` (drivepad.KEYS)."""
        handle = self.server.gui.add_command(label, hotkey=hotkey)
        if action == "estop":              # as the button: in viser's event loop
            handle.on_trigger(self.estop_clicked)
            return handle

        async def pressed(_: Any) -> None:
            """In viser's event loop too, as the key's message is taken: a plain callback waits for a
            thread of viser's pool (E-STOP's measured hop: up to 100 ms under load); the slider's
            own callbacks, run by its value set, put the command in the inbox from here."""
            self.key(action)
        handle.on_trigger(pressed)
        return handle

    def key(self, action: str) -> None:
        """A key's action: "faster", "slower", "left", "right" step a slider; "stop", "estop" click."""
        if action in ("stop", "estop"):
            self.send(action)
            return
        if action in ("faster", "slower"):
            step = self.speed.max / SPEED_KEY_STEPS * (1 if action == "faster" else -1)
            _set(self.speed, round(min(max(self.speed.value + step, 0.0), self.speed.max), 3))
        else:
            step = TURN_KEY_STEP_DPS * (1 if action == "left" else -1)
            _set(self.turn, min(max(self.turn.value + step, -MAX_TURN_DPS), MAX_TURN_DPS))

    def _padded(self, _: Any) -> None:
        """The pad's field changed (the pad dragged, or typed): the sliders take its speed and turn."""
        try:
            speed, turn = parse_pad(self.pad.value, self.speed.max, MAX_TURN_DPS)
        except PodaError as e:
            self.say(f"refused: {e}")
            self._show_pad()
            return
        self._from_pad = True
        try:
            _set(self.speed, speed)
            _set(self.turn, turn)
        finally:
            self._from_pad = False

    def _show_pad(self) -> None:
        """The pad and its field show the sliders' speed and turn (unless the pad itself moved them: its
        puck is where the pointer put it)."""
        if self._from_pad:
            return
        _set(self.pad, pad_value(self.speed.value, self.turn.value))
        self.pad_view.content = pad_html(self.speed.max, MAX_TURN_DPS, self.speed.value, self.turn.value)

    async def estop_clicked(self, _: Any) -> None:
        """E-STOP clicked: run in viser's event loop itself, as the click's message is taken (a plain
        callback waits for a thread of viser's pool: under load that hop alone took up to 100 ms); the
        `estop` put in the inbox turns torque off here, through the running stream (`Inbox.on_estop`),
        holding the loop only for the torque-off writes."""
        self.send("estop")

    def _click(self, kind: str, named: bool = False) -> Callable[[Any], None]:
        """A click's callback: send `kind` (with the button's name, for a group)."""
        def clicked(event: Any) -> None:
            self.send(kind, *([event.target.value] if named else []))
        return clicked

    def _on(self, handle: Any, kind: str) -> None:
        """Send `kind` with the control's value when it changes; a value refused puts the control back."""
        self._last[handle.label] = handle.value

        def changed(_: Any) -> None:
            if handle.value == self._last[handle.label]:
                return
            if self.send(kind, float(handle.value)):
                self._last[handle.label] = handle.value
            else:
                handle.value = self._last[handle.label]
        handle.on_update(changed)

    def show_timing(self, period_s: float, duty: float) -> None:
        """Show the gait's `period_s` and `duty` in the Gait timing boxes (a new gait walked: its own
        timing), sending nothing."""
        for handle, value in ((self.period, round(period_s, 3)), (self.duty, round(duty, 3))):
            self._last[handle.label] = value          # first: the update it makes is no command
            _set(handle, value)

    def send(self, kind: str, *args: Any) -> bool:
        """Make the command and put it in the inbox; whether it was valid (a refusal shown)."""
        try:
            command = Command.make(kind, *args)
        except PodaError as e:
            self.say(f"refused: {e}")
            return False
        self.inbox.put(command, SOURCE)
        self.say(f"sent {command}")
        return True

    def say(self, line: str) -> None:
        """Show `line` in the message line (one line: the latest)."""
        self.message.content = line



def _set(handle: Any, value: Any) -> None:
    """Set a control's value as the page would (its callbacks run); mypy reads viser's value setter as
    read-only (an asymmetric property, viser/_scene_handles.py says why)."""
    handle.value = value
