"""The studio's servo panel (with a rig): per servo its goal and present position (deg), load,
temperature, voltage and fault count, as the stream last learnt them (poda_hw.bridge.telemetry).

    panel = ServoPanel(server, rows)      # rows(): the stream's latest, one row per servo (ServoLike)
    panel.refresh()                        # from the studio's display thread, a few times a second

Nothing here touches the stream: `rows()` converts what the stream assigned, in the display thread. A
servo whose bus reads nothing back (hobby PWM boards) shows its goal and `no feedback` in place of the
readings; a reading not made yet (health is read every --health-every s) shows `-`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import viser

#: the columns of the table, with their units
HEADER = ("servo", "joint", "goal (deg)", "present (deg)", "load", "temp (°C)", "voltage (V)", "faults")


#: a servo's row: the fields of poda_hw.bridge.telemetry.ServoRow (bus, id, joint, goal_deg, present_deg,
#: load, load_unit, temperature_c, voltage_v, faults, feedback); the studio layer does not import the bridge
ServoLike = Any


class ServoPanel:
    """A `Servos` folder in `server`'s GUI holding the table of `rows()` (refreshed by `refresh`)."""

    def __init__(self, server: viser.ViserServer, rows: Callable[[], Sequence[ServoLike]]):
        self.rows = rows
        with server.gui.add_folder("Servos"):
            self.table = server.gui.add_markdown(table(rows()))
        self.refreshed = 0

    def refresh(self) -> None:
        """Show the stream's latest."""
        self.table.content = table(self.rows())
        self.refreshed += 1


def table(rows: Sequence[ServoLike]) -> str:
    """The markdown table of `rows`, with a line naming the buses without feedback."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for r in rows:
        if r.feedback:
            load = _num(r.load, ".0f") + (f" × {r.load_unit}" if r.load_unit and not math.isnan(r.load) else "")
            cells = [_num(r.present_deg, ".1f"), load, _num(r.temperature_c, ".0f"), _num(r.voltage_v, ".1f")]
        else:
            cells = ["no feedback", "", "", ""]
        lines.append(f"| {r.bus}:{r.id} | {r.joint} | {_num(r.goal_deg, '.1f')} | " + " | ".join(cells)
                     + f" | {r.faults} |")
    blind = sorted({r.bus for r in rows if not r.feedback})
    if blind:
        lines.append("")
        lines.append(f"bus {', '.join(blind)}: no feedback (a PWM board's servos report nothing: present "
                     "position, load, temperature and voltage are not read)")
    return "\n".join(lines)


def _num(v: float, fmt: str) -> str:
    return "-" if math.isnan(v) else format(v, fmt)
