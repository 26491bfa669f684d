"""The studio's server: a viser page (three.js over a websocket) with the 3D view and the panels, fed
the frames the frame loop hands out.

    studio = Studio(figure, inbox, status, gaits=..., postures=..., speed_mps=..., period_s=..., duty=...,
                    outlook=lambda: source.outlook())      # the engine's plan ahead (None: not yet)
    for frame in studio.tap(performer): ...     # the frame loop (poda drive's: to the rig, or at rate)
    studio.close()

The frame loop only keeps the latest frame (`tap`: one reference assigned and an event set, no copy);
a display thread draws each new one as soon as it comes (at most DISPLAY_HZ a second; the first frame
of a change — the frame source's `applied` count grew with it — at once, not at the display's next
slot), sends it to the page at once (viser's window of up to 1/60 s flushed), and draws the gait
diagram (gaitdiagram.py) at DIAGRAM_HZ and the status line, so the page never holds up the stream.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np
import viser

from ..errors import PodaError
from ..figure.model import Figure
from ..live.inbox import Inbox
from ..locomotion.engine import Frame
from ..locomotion.outlook import Outlook
from .document import FigureDocument
from .editors import Editors
from .gaitdiagram import ROW_PX, WIDTH_PX, diagram
from .page import hooked, rewritten
from .panels import Panels
from .token import gate
from .view import View

#: the most frames drawn a second, the gait diagram's (images/s: each costs SwiftShader's page
#: about a frame's drawing, docs/studio.md) and how often the status line is refreshed (s)
DISPLAY_HZ = 45.0
DIAGRAM_HZ = 10.0
STATUS_EVERY_S = 0.25


class Studio:
    """The page at `url` (port 0: any free one; `port` says which), steering `inbox` — with `token`
    (token.py), only for a browser that brings it;
    `status()` the line shown of the walk (poda drive's status line), `outlook()` the engine's plan
    ahead (`Apart.outlook`; None before the frames run)."""

    def __init__(self, figure: Figure, inbox: Inbox, status: Callable[[], str], *, gaits: list[str],
                 postures: list[str], speed_mps: float, period_s: float, duty: float,
                 host: str = "127.0.0.1", port: int = 8080,
                 extras: Iterable[Callable[[Studio], Any]] = (), document: FigureDocument | None = None,
                 gait: Callable[[], str] = lambda: "", unsaved: str | None = None,
                 outlook: Callable[[], Outlook | None] = lambda: None, token: str | None = None,
                 timing: Callable[[], tuple[float, float] | None] = lambda: None):
        self.token = token
        # the page served without antialiasing (page.py), and with a token only to a browser bringing it
        with hooked(lambda inner: rewritten(inner) if token is None else gate(token, rewritten(inner))) as made:
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if not made and token is not None:
            self.server.stop()
            raise PodaError("poda studio: viser no longer opens its server through websockets' serve, so the "
                            "page cannot ask for a token: the studio does not serve beyond localhost")
        self.server.gui.configure_theme(control_width="large")
        self.host, self.port = host, int(self.server.get_port())
        self.panels = Panels(self.server, inbox, gaits=gaits, postures=postures, speed_mps=speed_mps,
                             period_s=period_s, duty=duty)
        self.editors = (Editors(self.server, inbox, document, self.panels.say, gait, unsaved,
                                frame=lambda: self.latest, timing=timing, panels=self.panels)
                        if document is not None else None)   # the figure's editors and Save (editors.py)
        self.view = View(self.server, figure)
        with self.server.gui.add_folder("Gait diagram"):
            self.diagram = self.server.gui.add_image(np.full((len(figure.legs) * ROW_PX, WIDTH_PX, 3), 255, np.uint8),
                                                     label="Gait diagram", format="png")
            self.server.gui.add_markdown("rows: " + ", ".join(figure.leg_names)
                                         + "; dark support, pale transfer, red now, a period either side")
        self.diagrams_drawn = 0
        self.status, self.outlook = status, outlook
        #: more panels (servos.py, physics.py), each made by a factory of this studio; `refresh()`ed
        #: with the status line
        self.extras = [make(self) for make in extras]
        self.latest: Frame | None = None
        self._closed = threading.Event()
        self._new = threading.Event()            # a frame came (set by `tap`, or `close`)
        self._changed = False                    # it is a change's first frame: drawn without waiting
        self._thread = threading.Thread(target=self._display, name="studio-display", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The page's address (with the token when one is asked for)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}" + (f"/?token={self.token}" if self.token is not None else "")

    def tap(self, frames: Iterable[Frame]) -> Iterator[Frame]:
        """`frames`, each kept as the latest for the display on its way through; one that came with
        more commands applied than the one before (`frames.applied`: the live frame source's count, as
        of that frame) is drawn at once."""
        applied = getattr(frames, "applied", None)
        for frame in frames:
            now = getattr(frames, "applied", None)
            if now != applied:
                applied, self._changed = now, True
            self.latest = frame
            self._new.set()
            yield frame

    def say(self, line: str) -> None:
        """A line for the page's message line (a refused command's, from the performer)."""
        self.panels.say(line)
        if self.editors is not None:
            self.editors.refused_line(line)
        self.server.flush()                      # sent now, not at viser's next window (up to 16 ms)

    def _display(self) -> None:
        """Draw each new frame as it comes, at most DISPLAY_HZ a second (`latest` assigned without
        `tap` is seen within a period), and the status line, until closed."""
        drawn: Frame | None = None
        next_status = next_diagram = 0.0
        period_s = 1.0 / DISPLAY_HZ
        last_drawn = -period_s
        while not self._closed.is_set():
            self._new.wait(period_s)
            self._new.clear()                    # before `latest` is read: a frame after it sets it again
            if self._closed.wait(0.0 if self._changed else max(0.0, last_drawn + period_s - time.monotonic())):
                break
            self._changed = False
            frame = self.latest
            self.view.follow = bool(self.panels.follow.value)
            outlook = self.outlook()
            if frame is not None and frame is not drawn:
                last_drawn = time.monotonic()
                self.view.update(frame, outlook)
                self.server.flush()              # sent now, not at viser's next window (up to 1/60 s)
                drawn = frame
            now = time.monotonic()
            if frame is not None and outlook is not None and now >= next_diagram:
                next_diagram = now + 1.0 / DIAGRAM_HZ
                self.diagram.image = diagram(outlook, frame.t)
                self.diagrams_drawn += 1
            if now >= next_status:
                next_status = now + STATUS_EVERY_S
                self.panels.status.content = self.status()
                for extra in self.extras:
                    extra.refresh()
                if self.editors is not None:
                    self.editors.refresh()

    def close(self) -> None:
        """Stop drawing and close the server (its port freed)."""
        self._closed.set()
        self._new.set()
        self._thread.join(timeout=2.0)
        self.server.stop()
