"""The studio's Physics panel: a `Physics` button that runs the physics preview of the present settings
in the background (a process: the CLI's `PhysicsJob`) and shows its progress, then its report (distance
%, heading error, uprightness, fell) beside the view.

    panel = PhysicsPanel(server, say, start)   # start(): a running job (poll() → ProgressLike)
    panel.refresh()                             # from the studio's display thread

A second click while one runs is refused in the message line (`say`); a start the CLI refuses
(PodaError) says why there too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import viser

from ..errors import PodaError

#: a job's progress: the fields of poda_hw.cli._physics.PhysicsProgress (running, fraction 0..1, the
#: report's lines, an error's line)
ProgressLike = Any


class JobLike(Protocol):
    def poll(self) -> ProgressLike: ...

    def close(self) -> None: ...


class PhysicsPanel:
    """A `Physics` folder in `server`'s GUI: the button and the report."""

    def __init__(self, server: viser.ViserServer, say: Callable[[str], None], start: Callable[[], JobLike]):
        self.say, self.start = say, start
        self.job: JobLike | None = None
        with server.gui.add_folder("Physics"):
            self.button = server.gui.add_button("Physics")
            self.report = server.gui.add_markdown("the physics preview of the present settings (MuJoCo): "
                                                  "press Physics")
        self.button.on_click(self._clicked)

    def _clicked(self, _: Any) -> None:
        if self.job is not None:
            p = self.job.poll()
            if p.running:
                self.say(f"refused: Physics: a preview is running ({100 * p.fraction:.0f} %); wait for its report")
                return
            self.job.close()
        try:
            self.job = self.start()
        except PodaError as e:
            self.say(f"refused: Physics: {e}")
            return
        self.say("Physics: the preview of the present settings started")
        self.report.content = "physics preview: starting"

    def refresh(self) -> None:
        """Show the running job's progress, or its report once it came."""
        if self.job is None:
            return
        p = self.job.poll()
        if p.running:
            text = f"physics preview: {100 * p.fraction:.0f} %"
        elif p.error:
            text = f"physics preview failed: {p.error}"
        else:
            text = "\n\n".join(line.strip() for line in p.lines)
        if text != self.report.content:
            self.report.content = text

    def close(self) -> None:
        if self.job is not None:
            self.job.close()
