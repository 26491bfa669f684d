"""The studio's editors: the figure file's values edited in the page, each edit tried on the document
(`FigureDocument.edit`: the figure's own loader) and, accepted, sent to the engine as a live `figure`
command (its whole text: the recording's commands table holds it, replays take it); `Save` writes the
document back to its file.

    editors = Editors(server, inbox, document, say, gait=lambda: "walk", frame=lambda: studio.latest,
                      timing=lambda: (period_s, duty), panels=panels)
    editors.refresh()      # the display thread: the handles follow the body, the boxes the gait

Folders and labels (stable): *Gait phases* — `Phase LEG (cycles)` per leg, the relative phase R of
eq. 9 of the gait being walked (its `[gaits.NAME] phase`; a gait the file has no table for gets one,
`base = NAME`; a new gait walked, they show its phases, and the panels' `Period (s)` and `Duty` its
timing, `timing()`); *Dynamics* — `Mass (kg)`, `Gravity (m/s²)`, `Vertical force (N)`, `Maximum
force (N)` (the `[dynamics]` keys of docs/config.md; 0 for the force keys: unset, their default;
each taken live);
*Figure* — each leg's reference position a handle at its foot in the body's frame
(`/editors/reference/LEG`, the frame following the body of `frame()`, dragged in its x-y plane: its
`[[chain]] reference_from_hip_m`); *Path* — the presets `straight`, `circle`, `eight` and the shipped
path files (`slalom`), and the control points of a path through them as handles on the ground
(`/editors/path/I`, their frame placed where the path was last sent from: on the path walked),
`Add point`, `Delete point`, `Speed keys (m, m/s)` (each change the live `path` command
`points:x,y;...@s,v;...`, walked from where the body is); and `Save`.

A value the loader refuses shows its one line (file, line, key) in the message line, the control goes
back and nothing changes. An accepted edit the walking engine can take live (`[gaits]`, a leg's
step or reference position, `[dynamics]`: poda_hw.live.refigure `not_live`) is sent, "taken
live"; one it cannot (a reference's height, a joint) stays in the document,
saying so: it is taken when the saved figure is loaded again. When the engine refuses a
figure command (its walk-through fails: `refused_line`), the document goes back to what it was
before that edit.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from typing import Any

import numpy as np
import tomlkit
import viser
import viser.transforms as vtf

from ..errors import PodaError
from ..figure.loader import shipped
from ..live.commands import Command
from ..live.inbox import Inbox
from ..live.refigure import not_live
from ..locomotion.engine import Frame
from ..locomotion.gait import named_gait
from ..locomotion.path import parse_path
from ..locomotion.spline import Spline
from .document import FigureDocument, Key, one_line
from .panels import Panels

#: the studio's commands' source (as panels.SOURCE)
SOURCE = "studio"
#: Dynamics folder: (label, [dynamics] key); a force key at 0 is removed (its default)
DYNAMICS = (("Mass (kg)", "mass_kg"), ("Gravity (m/s²)", "gravity_mps2"),
            ("Vertical force (N)", "vertical_force_n"), ("Maximum force (N)", "max_force_n"))
UNSET_AT_ZERO = frozenset({"vertical_force_n", "max_force_n"})
#: the path presets (poda_hw.locomotion.path.parse_path specs), then the shipped path files
#: (configs/paths/: `slalom`); the control points the Path folder starts with (m: a gentle left
#: bend) and how far beyond the last a point is added (m)
PRESETS = ("straight", "circle", "eight")
FIRST_POINTS_M = ((0.0, 0.0), (0.5, 0.0), (1.0, 0.2))
POINT_STEP_M = 0.3
#: a path point's handle: the length of its arrows (m)
POINT_HANDLE_M = 0.15


#: the scene frames the reference handles (the body's, following it) and the path's points (where the
#: path was last sent from, on the ground) are drawn in; the speed keys' field
REFERENCES = "/editors/reference"
POINTS = "/editors/path"
SPEED_KEYS = "Speed keys (m, m/s)"


def presets() -> dict[str, str]:
    """The Path folder's presets: name → path spec (the shipped path files by their stem)."""
    return {**{p: p for p in PRESETS}, **{f.stem: str(f) for f in shipped("paths")}}


def path_placement(body_in_world: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """Where the points (n, 2) of a `points:` path lie in the world when it is walked from the body
    at `body_in_world` (4, 4): the frame (its origin (2,) m, its heading rad) that takes the points
    onto the walked path — the path moved to start at the origin heading +x
    (`locomotion.path.through`), then placed at the body, heading where it heads (`BodyPath.placed`)."""
    d0 = Spline(points, "catmull_rom").d1(0.0)
    turn = float(np.arctan2(d0[1], d0[0]))
    yaw = float(np.arctan2(body_in_world[1, 0], body_in_world[0, 0])) - turn
    c, s = np.cos(yaw), np.sin(yaw)
    return body_in_world[:2, 3] - np.array([[c, -s], [s, c]]) @ points[0], yaw


def phase_label(leg: str) -> str:
    return f"Phase {leg} (cycles)"


class Editors:
    """The editing folders in `server`'s GUI over `document`, sending to `inbox`; `say(line)` the
    page's message line; `gait()` the name of the gait being walked. `document` is the latest accepted."""

    def __init__(self, server: viser.ViserServer, inbox: Inbox, document: FigureDocument,
                 say: Callable[[str], None], gait: Callable[[], str], unsaved: str | None = None, *,
                 frame: Callable[[], Frame | None] = lambda: None,
                 timing: Callable[[], tuple[float, float] | None] = lambda: None, panels: Panels | None = None):
        self.inbox, self.document, self.say, self.gait, self.unsaved = inbox, document, say, gait, unsaved
        self.frame, self.timing, self.panels = frame, timing, panels
        self.dragging = False                  # a reference handle held: its frame not moved under it
        self._timing: tuple[float, float] | None = None     # the engine's (period s, duty) last shown
        self._last: dict[str, float] = {}      # each control's value last accepted, by label
        self._sent: collections.deque[FigureDocument] = collections.deque(maxlen=64)  # before each figure sent
        gui = server.gui
        fig = document.figure
        with gui.add_folder("Gait phases"):
            self._gait = gait()
            phases = self.phases(self._gait)
            self.phase = {leg: gui.add_number(phase_label(leg), initial_value=round(float(r), 4), step=0.01)
                          for leg, r in zip(fig.leg_names, phases)}
        for leg, handle in self.phase.items():
            self._on(handle, self._phase_edits(leg))
        with gui.add_folder("Dynamics"):
            self.dynamics = {}
            for label, key in DYNAMICS:
                value = getattr(fig.dynamics, key)
                if key == "mass_kg" and value is None:
                    value = sum(s.mass_kg for s in fig.sections)
                self.dynamics[key] = gui.add_number(label, initial_value=round(float(value or 0.0), 4), step=0.01)
        for key, handle in self.dynamics.items():
            self._on(handle, self._dynamics_edits(key))
        with gui.add_folder("Figure"):
            gui.add_markdown("Reference leg positions: drag a leg's handle at its foot, in the body's frame "
                             "(m; it follows the body)")
        self._scene = server.scene
        self.body_frame = server.scene.add_frame(REFERENCES, show_axes=False)
        self.references = {c.name: self._reference_handle(server, c) for c in fig.legs}
        with gui.add_folder("Path"):
            self.presets = gui.add_button_group("Preset", options=list(presets()))
            gui.add_markdown("Control points: drag a point's handle on the ground (m); the path through them "
                             "is walked from where the body is, and drawn there")
            self.add_point = gui.add_button("Add point")
            self.delete_point = gui.add_button("Delete point")
            self.speed_keys: Any = gui.add_text(SPEED_KEYS, initial_value="",
                                           hint="s,v;s,v: v m/s at s m along the path; empty: the gait's speed")
        self.presets.on_click(self._preset)
        self._keys_sent = ""
        self.speed_keys.on_update(lambda _: self._speed_keys())
        self.path_frame = server.scene.add_frame(POINTS, show_axes=False)
        self.points: list[Any] = []                  # the path's control points' handles
        for xy in FIRST_POINTS_M:
            self._point(xy)
        self.add_point.on_click(lambda _: self._add_point())
        self.delete_point.on_click(lambda _: self._delete_point())
        self.save = gui.add_button("Save")
        self.save.on_click(lambda _: self.write())

    def _reference_handle(self, server: viser.ViserServer, chain: Any) -> Any:
        """A handle at `chain`'s reference position in the root section's frame (REFERENCES, which
        follows the body), moved in that frame's x-y plane; let go, its `reference_from_hip_m` follows."""
        at = self.document.figure.section_poses(self.document.figure.reference_q)[chain.parent]
        ref = at[:3, :3] @ np.asarray(chain.reference_in_parent) + at[:3, 3]     # (a leg's: never None)
        handle = server.scene.add_transform_controls(
            f"{REFERENCES}/{chain.name}", scale=0.05, active_axes=(True, True, False), disable_rotations=True,
            disable_sliders=True, position=(float(ref[0]), float(ref[1]), float(ref[2])))
        where = [np.array(handle.position, float)]

        def released(event: Any) -> None:
            self.dragging = event.phase != "end"
            if event.phase != "end":                # while dragging: nothing until it is let go
                return
            moved = np.array(handle.position, float) - where[0]
            if not np.any(moved[:2]):
                return
            c = self.document.figure.chain(chain.name)
            from_hip = np.asarray(c.reference_in_parent) - c.base[:3, 3]   # the file's key, inherited or not
            value = [round(float(v), 5) for v in from_hip + at[:3, :3].T @ np.r_[moved[:2], 0.0]]
            if self.apply([(("chain", chain.name, "reference_from_hip_m"), value)]):
                where[0] = np.array(handle.position, float)
            else:
                handle.position = tuple(where[0])
        handle.on_update(released)
        return handle

    # -- values -----------------------------------------------------------------------------
    def phases(self, name: str) -> np.ndarray:
        """(n_legs,) the relative phases R of gait `name` in the document's figure (its table, else the
        library gait's)."""
        fig = self.document.figure
        g = fig.gaits.get(name)
        if g is None:
            g = named_gait(name, fig.hips_in_body(), fig.leg_names)
        return np.asarray(g.phase, float)

    def _phase_edits(self, leg: str) -> Callable[[float], list[tuple[Key, Any]]]:
        return lambda value: self._phase_edit(leg, value)

    @staticmethod
    def _dynamics_edits(key: str) -> Callable[[float], list[tuple[Key, Any]]]:
        """The edit of a [dynamics] key to a value (0 for a force: the key removed, its default)."""
        return lambda value: [(("dynamics", key), None if key in UNSET_AT_ZERO and value == 0.0 else value)]

    def _phase_edit(self, leg: str, value: float) -> list[tuple[Key, Any]]:
        """The edits that set `leg`'s phase of the walked gait to `value` (the whole phase table)."""
        name = self.gait()
        legs = self.document.figure.leg_names
        phase = dict(zip(legs, (float(r) for r in self.phases(name))))
        phase[leg] = value
        table = tomlkit.inline_table()
        table.update(phase)
        edits: list[tuple[Key, Any]] = [(("gaits", name, "phase"), table)]
        if self.document.get(("gaits", name)) is None:
            edits.insert(0, (("gaits", name, "base"), name))
        return edits

    # -- the edits -----------------------------------------------------------------------------
    def refresh(self) -> None:
        """From the display thread: the reference handles follow the body (`follow_body`), and the
        phases, period and duty shown follow the gait walked (`follow_gait`)."""
        self.follow_body()
        self.follow_gait()

    def follow_body(self) -> None:
        """The reference handles' frame at the body's pose in the latest frame (not while one is held)."""
        frame = self.frame()
        if frame is not None and not self.dragging:
            T = np.asarray(frame.body_in_world, float)
            self.body_frame.position = tuple(T[:3, 3])
            self.body_frame.wxyz = tuple(vtf.SO3.from_matrix(T[:3, :3]).wxyz)

    def follow_gait(self) -> None:
        """Show the engine's period and duty (`timing()`) in the Gait timing boxes whenever they change
        (a Gait clicked: its own timing; a period typed: the same once taken, so no flicker while it
        waits), and the document's phases of the gait being walked when it changed."""
        timing = self.timing()
        if timing is not None and timing != self._timing:
            self._timing = timing
            if self.panels is not None:
                self.panels.show_timing(*timing)
        name = self.gait()
        if name == self._gait:
            return
        self._gait = name
        for leg, r in zip(self.phase, self.phases(name)):
            handle: Any = self.phase[leg]
            self._last[handle.label] = round(float(r), 4)     # first: the update it makes is no edit
            handle.value = self._last[handle.label]

    def _on(self, handle: Any, edits: Callable[[float], list[tuple[Key, Any]]]) -> None:
        """On a change of `handle`: `edits(value)` tried; refused, the control put back."""
        self._last[handle.label] = handle.value

        def changed(_: Any) -> None:
            if handle.value == self._last[handle.label]:
                return
            if self.apply(edits(float(handle.value))):
                self._last[handle.label] = handle.value
            else:
                handle.value = self._last[handle.label]
        handle.on_update(changed)

    def apply(self, edits: list[tuple[Key, Any]]) -> bool:
        """Try `edits` on the document; whether they were accepted (a refusal shown, nothing changed)."""
        what = ", ".join(f"{'.'.join(str(p) for p in k)} = {_shown(v)}" for k, v in edits)
        try:
            new = self.document.edits(edits)
        except PodaError as e:
            self.say(f"refused: {one_line(e)}")
            return False
        if new.text == self.document.text:
            return True
        old, self.document = self.document, new
        fixed = not_live(old.text, new.text)
        if not fixed:
            self._sent.append(old)
            self.inbox.put(Command.make("figure", new.text), SOURCE)
            self.say(f"sent {what}: taken live")
        else:
            self.say(f"{what}: valid; taken when the saved figure is loaded again "
                     f"({', '.join(fixed)} is not taken live)")
        return True

    def refused_line(self, line: str) -> None:
        """A line of the performer's: a refused figure command puts the document back to what it was
        before that edit (the oldest sent and not yet answered), and the phases shown with it."""
        if line.startswith("refused figure") and self._sent:
            self.document = self._sent.popleft()
            self._sent.clear()
            self._gait = ""                   # the controls show the document again
            self.follow_gait()

    # -- the path's control points ----------------------------------------------------------------
    def _point(self, xy: Any) -> None:
        """A control point's handle at `xy` (m) on the ground, moved in its plane; let go, the path
        through the points is sent."""
        handle = self._scene.add_transform_controls(
            f"{POINTS}/{len(self.points)}", scale=POINT_HANDLE_M, active_axes=(True, True, False),
            disable_rotations=True, disable_sliders=True, position=(float(xy[0]), float(xy[1]), 0.0))

        def released(event: Any) -> None:
            if event.phase == "end":
                self._path(self.points_spec())
        handle.on_update(released)
        self.points.append(handle)

    def points_spec(self) -> str:
        """The path spec through the handles' points with the speed keys (`points:x,y;...@s,v;...`,
        poda_hw.locomotion.path)."""
        keys = "".join(self.speed_keys.value.split())
        return ("points:" + ";".join(f"{h.position[0]:.4f},{h.position[1]:.4f}" for h in self.points)
                + (f"@{keys}" if keys else ""))

    def _preset(self, event: Any) -> None:
        self._path(presets()[event.target.value])

    def _speed_keys(self) -> None:
        """The speed keys typed: the path through the points sent with them; refused, the field back."""
        if self.speed_keys.value == self._keys_sent:
            return
        if self._path(self.points_spec()):
            self._keys_sent = self.speed_keys.value
        else:
            self.speed_keys.value = self._keys_sent

    def _add_point(self) -> None:
        """A point POINT_STEP_M beyond the last, along the last segment; the path sent."""
        a, b = (np.array(h.position[:2], float) for h in self.points[-2:])
        d = b - a
        self._point(b + POINT_STEP_M * d / max(float(np.linalg.norm(d)), 1e-9))
        self._path(self.points_spec())

    def _delete_point(self) -> None:
        """The last point removed (two stay: a path has two at least); the path sent."""
        if len(self.points) <= 2:
            self.say("refused: a path has two points at least")
            return
        self.points.pop().remove()
        self._path(self.points_spec())

    def _path(self, spec: str) -> bool:
        """Send the path `spec`; whether it was valid (a refusal shown). The engine walks it from
        where the body is, heading where it heads (`Engine.command(path=...)`): the points' frame goes
        there (`path_placement`), so their handles lie on the path walked."""
        try:
            command = Command.make("path", spec)
            parse_path(spec)
        except PodaError as e:
            self.say(f"refused: {e}")
            return False
        self.inbox.put(command, SOURCE)
        self.say(f"sent {command}")
        frame = self.frame()
        if frame is not None and spec.startswith("points:"):
            xy, yaw = path_placement(np.asarray(frame.body_in_world, float),
                                     np.array([h.position[:2] for h in self.points], float))
            self.path_frame.position = (float(xy[0]), float(xy[1]), 0.0)
            self.path_frame.wxyz = tuple(vtf.SO3.from_z_radians(yaw).wxyz)
        return True

    def point_in_world(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Control point i's handle in the world: its position (3,) m and its frame's axes (3, 3)."""
        R = vtf.SO3(np.asarray(self.path_frame.wxyz, float)).as_matrix()
        return np.asarray(self.path_frame.position, float) + R @ np.asarray(self.points[i].position, float), R

    def write(self) -> None:
        """Save: the document to its file (atomic, FILE.bak kept); the line says where, or why not
        (`unsaved`: why this figure's file is not written, a shipped one)."""
        if self.unsaved is not None:
            self.say(f"not saved: {self.unsaved}")
            return
        try:
            path = self.document.save()
        except PodaError as e:
            self.say(f"not saved: {e}")
            return
        self.say(f"saved {path} (the previous file kept as {path.name}.bak)")


def _shown(value: Any) -> str:
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return f"[{len(value)} key positions]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {v:g}" for k, v in value.items()) + "}"
    return "-" if value is None else f"{value:g}" if isinstance(value, float) else str(value)
