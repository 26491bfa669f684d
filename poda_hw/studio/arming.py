"""The studio's `Arm` button: after an E-STOP (torque off, the engine stopped, the page and the bus
kept) it asks the run to start again — the same start pre-flight and soft start (from the servos'
present positions) as a fresh start, done by the CLI (poda_hw.cli.studio).

    arm = ArmPanel(server, say, order=estop.order + 0.5)   # just below E-STOP
    arm.armed = False                       # the CLI: the run stopped (E-STOP)
    if arm.wait(timeout_s): ...             # the CLI: Arm was pressed (the request taken)

A press while armed is refused in the message line; the button shows whether the run is armed.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import viser


class ArmPanel:
    """The `Arm` button in `server`'s GUI at `order`; `armed` (set by the CLI) says whether the run is on."""

    def __init__(self, server: viser.ViserServer, say: Callable[[str], None], order: float | None = None):
        self.say = say
        self.armed = True
        self._asked = threading.Event()
        self.button = server.gui.add_button("Arm", color="orange", order=order,
                                            hint="start again after E-STOP: pre-flight, then the soft start")
        self.button.on_click(self._clicked)
        self._shown: bool | None = None

    def _clicked(self, _: Any) -> None:
        if self.armed:
            self.say("refused: Arm: the run is armed (Arm starts again after E-STOP)")
            return
        self._asked.set()
        self.say("Arm: the start pre-flight, then the soft start from the present positions")

    def wait(self, timeout_s: float) -> bool:
        """Whether Arm was pressed within `timeout_s` (the request is taken)."""
        if self._asked.wait(timeout_s):
            self._asked.clear()
            return True
        return False

    def disarmed(self) -> None:
        """The run stopped (E-STOP): a press of Arm now asks it to start again; one made before is
        forgotten."""
        self._asked.clear()
        self.armed = False

    def refresh(self) -> None:
        """The button's look follows `armed` (from the studio's display thread)."""
        if self._shown != self.armed:
            self._shown = self.armed
            self.button.color = "gray" if self.armed else "orange"
