"""The studio's Step panel: a leg's key leg positions (its `[[chain]] step`, docs/config.md) edited the
way PODA's animator set them — "a key position records the position of the foot (as a control point in
the spline) and the center angles and gains that are associated with that position" (paper, *Leg
Support and Transfer Trajectories*) — each edit tried on the editors' document (the figure's loader).

    step = StepPanel(server, editors, keys, frame=lambda: studio.latest)   # keys: {leg: [KeyPosition]}
    step.refresh()         # the display thread: the handles follow the leg's section

*Step* folder, stable labels: `Step leg` (the leg edited), `Key` (its key positions, 1 … N), `Add key`
(half-way after the chosen one), `Delete key` (the chosen; two stay), and for the chosen key one box
per joint: `Centre JOINT (deg)` (m for a prismatic joint) and `Gain JOINT (0–1)`.
In the view, a handle per key position (`/editors/step/key/I`, moved in 3D) in the leg's section
frame, which follows the walking figure — only the chosen key's drawn (`Key`; a handle is six draw
calls, three arrows of a line and a cone each: the five keys' were 30 of the page's 67, and the
editors' handles together cost SwiftShader's page ~5.5 ms of its ~33 a frame, docs/studio.md,
Benchmark), the keys dark dots on the curve; the leg drawn (blue) in IK at the key moved (`solve_ik`
from its reference posture, under the key's centre angles and gains, eq. 6) while it moves, and the
step's Catmull-Rom curve through the keys (`locomotion.step.Step`). Let go, the leg's `step` is
written: every key's `foot_m` (m, from the reference foot position in the section's axes) and those
centres and gains a key has of its own. A leg the file gives no step starts from the one the engine
walks (`keys`: its default five, `step.default_keys`). A key the leg cannot reach (IK residual over
REACH_TOL_M) or a value the loader refuses shows its one line (file, line, key), the handle or box
goes back and nothing changes. An accepted step is sent as the live `figure` command: a walking
engine takes it live (`live.refigure`, `locomotion.refit`), each leg at its next lift-off.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import tomlkit
import viser
import viser.transforms as vtf

from ..config.schema import Source
from ..limb.clearance import chain_points, link_segments
from ..limb.ik import solve_ik
from ..limb.kinematics import Chain
from ..locomotion.engine import Frame
from ..locomotion.step import KeyPosition, Step
from .editors import Editors
from .meshes import along, cylinder

#: a key position the leg reaches no closer than this is refused (m)
REACH_TOL_M = 1e-3
#: a key's handle: the length of its arrows (m); the curve's samples drawn
KEY_HANDLE_M = 0.04
CURVE_SAMPLES = 48
GHOST_RGB = (40, 90, 230)
CURVE_RGB = (40, 90, 230)
#: the key positions on the curve (the chosen one's handle is drawn there too)
KEY_RGB = (10, 25, 110)
#: the group the Step panel's scene lives in, placed at the leg's section
ROOT = "/editors/step"


def centre_label(chain: Chain, j: int) -> str:
    return f"Centre {chain.joint_names[j]} ({'m' if chain.prismatic[j] else 'deg'})"


def gain_label(chain: Chain, j: int) -> str:
    return f"Gain {chain.joint_names[j]} (0–1)"


def step_array(chain: Chain, keys: list[KeyPosition]) -> tomlkit.items.Array:
    """`keys` as the file's `step = [{ foot_m = [...], centers = [...], gains = [...] }, ...]`, one key a
    line; centres in deg (m for prismatic joints), only where a key has its own."""
    arr = tomlkit.array()
    arr.multiline(True)
    for k in keys:
        t = tomlkit.inline_table()
        t["foot_m"] = [round(float(v), 5) for v in k.foot_m]
        if k.centers is not None:
            t["centers"] = [round(float(c if p else np.degrees(c)), 4) for c, p in zip(k.centers, chain.prismatic)]
        if k.gains is not None:
            t["gains"] = [round(float(g), 4) for g in k.gains]
        arr.append(t)
    return arr


def walked_keys(engine: Any) -> dict[str, list[KeyPosition]]:
    """Each leg's key positions in `engine`'s walk plan (its file's, else the default step's), by leg."""
    return {c.name: list(st.keys) for c, st in zip(engine.legs, engine.plan.steps)}


class StepPanel:
    """The Step folder and its handles over `editors` (their document, `apply` and message line);
    `keys` each leg's key positions the engine walks (used where the file gives the leg no step);
    `frame()` the latest frame (None: none yet), which the handles follow."""

    def __init__(self, server: viser.ViserServer, editors: Editors, keys: dict[str, list[KeyPosition]],
                 frame: Callable[[], Frame | None] = lambda: None):
        self.server, self.editors, self.defaults, self.frame = server, editors, keys, frame
        legs = editors.document.figure.leg_names
        self.root = server.scene.add_frame(ROOT, show_axes=False)
        self.ghost: Any = None
        self.curve: Any = None
        self.handles: list[Any] = []
        self.boxes: list[Any] = []
        self.shown = np.zeros((0, 3))          # the key positions the handles show (N, 3) m
        self.dragging = False
        self._lock = threading.RLock()
        with server.gui.add_folder("Step") as self.folder:
            server.gui.add_markdown("Key leg positions of a leg's step (dark dots on its curve): choose a key "
                                    "(Key) and drag its handle (m, in the leg's section); the leg follows in "
                                    "IK. Let go, the walking figure takes the step live, each leg at its next "
                                    "lift-off.")
            self.leg: Any = server.gui.add_dropdown("Step leg", options=legs, initial_value=legs[0])
            self.key: Any = server.gui.add_dropdown("Key", options=["1"], initial_value="1")
            self.add_key = server.gui.add_button("Add key")
            self.delete_key = server.gui.add_button("Delete key")
        self.leg.on_update(lambda _: self._leg_chosen())
        self.key.on_update(lambda _: self._key_chosen())
        self.add_key.on_click(lambda _: self.insert_key(int(self.key.value) - 1))
        self.delete_key.on_click(lambda _: self.remove_key(int(self.key.value) - 1))
        self.show()

    # -- what is shown -------------------------------------------------------------------------
    @property
    def chain(self) -> Chain:
        return self.editors.document.figure.chain(self.leg.value)

    def keys(self) -> list[KeyPosition]:
        """The chosen leg's key positions: the document's (its file's `step`, or inherited), else the
        engine's."""
        return list(self.chain.step_keys or self.defaults[self.leg.value])

    def where(self) -> np.ndarray:
        """(N, 3) the chosen leg's key positions in its section (m): what the handles show."""
        return np.asarray(self.chain.reference_in_parent, float) + np.array([k.foot_m for k in self.keys()])

    def show(self) -> None:
        """The chosen leg's handles, curve, key list and boxes, from the document."""
        with self._lock:              # from the page's callbacks and the display thread (refresh)
            self._show()

    def _show(self) -> None:
        for h in self.handles:
            h.remove()
        keys, chain = self.keys(), self.chain
        self.shown = self.where()
        self.handles = [self._handle(i, at) for i, at in enumerate(self.shown)]
        options = [str(i + 1) for i in range(len(keys))]
        chosen = self.key.value if self.key.value in options else options[0]
        self._boxes(chain)
        self.key.options = options
        self.key.value = chosen
        self._show_chosen()
        self._draw_curve(keys)
        self.pose_at(int(chosen) - 1, self.shown[int(chosen) - 1])

    def _show_chosen(self) -> None:
        """Only the chosen key's handle drawn (the others' stay where their keys are, undrawn)."""
        chosen = int(self.key.value) - 1 if self.key.value in self.key.options else 0
        for i, h in enumerate(self.handles):
            if h.visible != (i == chosen):
                h.visible = i == chosen

    def _leg_chosen(self) -> None:
        self.show()
        self.refresh()

    def _key_chosen(self) -> None:
        if self.key.value in self.key.options:
            i = int(self.key.value) - 1
            with self._lock:
                self._show_chosen()
            self._fill_boxes()
            self.pose_at(i, np.asarray(self.chain.reference_in_parent, float) + self.keys()[i].foot_m)

    def refresh(self) -> None:
        """Put the group at the chosen leg's section in the latest frame, and the handles where the
        document has the keys (its reference position edited, a copied leg's keys written), not while
        a key is dragged."""
        if self.dragging:
            return
        with self._lock:
            where = self.where()
            if where.shape != self.shown.shape or not np.allclose(where, self.shown):
                self._show()
        frame = self.frame()
        if frame is None:
            return
        fig = self.editors.document.figure
        T = np.asarray(frame.body_in_world, float) @ fig.section_poses(frame.q)[self.chain.parent]
        self.root.position = tuple(T[:3, 3])
        self.root.wxyz = tuple(vtf.SO3.from_matrix(T[:3, :3]).wxyz)

    def pose_at(self, i: int, foot: np.ndarray) -> tuple[np.ndarray, float]:
        """Draw the leg in IK with its foot at `foot` (3,) in its section, under key i's centre angles
        and gains (eq. 6); (q, residual m)."""
        chain, fig = self.chain, self.editors.document.figure
        k = self.keys()[i] if i < len(self.keys()) else KeyPosition(np.zeros(3))
        q, residual = solve_ik(chain, foot, fig.q_of(fig.reference_q, chain.name),
                               chain.center if k.centers is None else k.centers,
                               chain.gain if k.gains is None else k.gains)
        pts, _ = chain_points(chain, q[None])
        seg = link_segments(chain)
        wxyz, mid, length = along(pts[0][seg[:, 0]], pts[0][seg[:, 1]])
        radius = 0.25 * float(chain.foot_radius_m)
        scales = np.column_stack([np.full(len(seg), radius), np.full(len(seg), radius), length])
        if self.ghost is None or len(self.ghost.batched_positions) != len(seg):
            if self.ghost is not None:
                self.ghost.remove()
            v, f = cylinder()
            self.ghost = self.server.scene.add_batched_meshes_simple(
                f"{ROOT}/leg", v, f, batched_wxyzs=wxyz, batched_positions=mid, batched_scales=scales,
                batched_colors=np.tile(GHOST_RGB, (len(seg), 1)).astype(np.uint8), lod="off",
                cast_shadow=False, receive_shadow=False)
        else:
            with self.server.atomic():
                self.ghost.batched_positions, self.ghost.batched_wxyzs, self.ghost.batched_scales = mid, wxyz, scales
        return q, residual

    def _draw_curve(self, keys: list[KeyPosition]) -> None:
        """The step's curve through `keys` (blue dots) and the keys on it (dark dots): one point cloud."""
        chain = self.chain
        step = Step(keys, chain.center, chain.gain)
        pts = step.curve.value(np.linspace(0.0, step.curve.u_max, CURVE_SAMPLES)) + chain.reference_in_parent
        at = chain.reference_in_parent + np.array([k.foot_m for k in keys])
        colors = np.vstack([np.tile(CURVE_RGB, (len(pts), 1)), np.tile(KEY_RGB, (len(at), 1))]).astype(np.uint8)
        self.curve = self.server.scene.add_point_cloud(f"{ROOT}/curve", points=np.vstack([pts, at]).astype(float),
                                                       colors=colors, point_size=0.25 * float(chain.foot_radius_m),
                                                       point_shape="circle")

    def _handle(self, i: int, at: np.ndarray) -> Any:
        """Key i's handle at `at` (3,) in the section; dragged, the leg follows; let go, the step written."""
        handle = self.server.scene.add_transform_controls(
            f"{ROOT}/key/{i}", scale=KEY_HANDLE_M, disable_rotations=True, disable_sliders=True,
            position=np.asarray(at, float))
        where = [np.array(at, float)]

        def moved(event: Any) -> None:
            pos = np.array(handle.position, float)
            self.dragging = event.phase != "end"
            if self.key.value != str(i + 1):
                self.key.value = str(i + 1)
            if event.phase != "end":
                self.pose_at(i, pos)
                return
            if np.allclose(pos, where[0]):
                return
            if self.set_foot(i, pos):
                where[0] = pos
            else:
                handle.position = tuple(where[0])
                self.pose_at(i, where[0])
        handle.on_update(moved)
        return handle

    # -- the edits -----------------------------------------------------------------------------
    def set_foot(self, i: int, foot: np.ndarray) -> bool:
        """Key i's foot to `foot` (3,) in the section (m); whether accepted (a refusal shown)."""
        chain, keys = self.chain, self.keys()
        _, residual = self.pose_at(i, foot)
        if residual > REACH_TOL_M:
            self.editors.say(f"refused: {self._where(i, 'foot_m')}: the foot is out of the leg's reach "
                             f"({1000 * residual:.0f} mm short)")
            return False
        k = keys[i]
        keys[i] = KeyPosition(np.asarray(foot, float) - chain.reference_in_parent, k.centers, k.gains)
        return self._write(keys)

    def set_key(self, i: int, centers: np.ndarray | None = None, gains: np.ndarray | None = None) -> bool:
        """Key i's own centre angles (n,) rad/m or gains (n,); whether accepted."""
        keys = self.keys()
        k = keys[i]
        keys[i] = KeyPosition(k.foot_m, k.centers if centers is None else centers, k.gains if gains is None else gains)
        return self._write(keys)

    def insert_key(self, i: int) -> None:
        """A key added after key i, half-way to the next (after the last: between it and the one
        before), with the leg's own centre angles and gains, and chosen; refused, said."""
        keys = self.keys()
        j = min(i, len(keys) - 2)
        foot = 0.5 * (keys[j].foot_m + keys[j + 1].foot_m)
        if self.pose_at(j, self.chain.reference_in_parent + foot)[1] > REACH_TOL_M:
            self.editors.say(f"refused: {self._where(j + 1, 'foot_m')}: a key half-way is out of the leg's reach")
        elif self._write(keys[:j + 1] + [KeyPosition(foot)] + keys[j + 1:]):
            self.show()
            self.key.value = str(j + 2)

    def remove_key(self, i: int) -> None:
        """Key i removed (the loader keeps two at least: refused, said)."""
        keys = self.keys()
        if self._write(keys[:i] + keys[i + 1:]):
            self.show()
            self.key.value = str(max(i, 1))

    def _write(self, keys: list[KeyPosition]) -> bool:
        ok = self.editors.apply([(("chain", self.leg.value, "step"), step_array(self.chain, keys))])
        if ok:
            self.shown = self.where()
            self._draw_curve(self.keys())
        return ok

    def _where(self, i: int, key: str) -> str:
        """`file:line: chain[c].step[i].KEY` of the leg's key (the chain's line when it has no step yet)."""
        doc = self.editors.document
        names = [t.get("name") for t in doc.doc.get("chain", [])]
        c = names.index(self.leg.value)
        src = Source.parse(doc.text, str(doc.path))
        path = ("chain", c, "step", i, key)
        line = src.line(path) or src.line(path[:2])
        return f"{doc.path}{'' if line is None else f':{line}'}: chain[{c}].step[{i}].{key}"

    # -- the boxes -----------------------------------------------------------------------------
    def _boxes(self, chain: Chain) -> None:
        """One `Centre JOINT (deg)` and one `Gain JOINT (0–1)` box per joint of `chain`, for the chosen key."""
        for b in self.boxes:
            b.remove()
        self.boxes = []
        self._boxed: dict[str, float] = {}
        with self.folder:
            for j in range(chain.n):
                c = self.server.gui.add_number(centre_label(chain, j), initial_value=0.0, step=0.1)
                g = self.server.gui.add_number(gain_label(chain, j), initial_value=0.0, step=0.01)
                c.on_update(self._edited(j, "centre", c))
                g.on_update(self._edited(j, "gain", g))
                self.boxes += [c, g]
        self._fill_boxes()

    def _values(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Key i's centres (n,) as shown (deg, m for prismatic) and gains (n,): its own, else the leg's."""
        chain, k = self.chain, self.keys()[i]
        centers = chain.center if k.centers is None else k.centers
        shown = np.where(chain.prismatic, centers, np.degrees(centers))
        return np.round(shown, 4), np.round(chain.gain if k.gains is None else k.gains, 4)

    def _fill_boxes(self) -> None:
        centres, gains = self._values(int(self.key.value) - 1)
        for j, (c, g) in enumerate(zip(self.boxes[0::2], self.boxes[1::2])):
            for box, v in ((c, centres[j]), (g, gains[j])):
                self._boxed[box.label] = float(v)       # first: the update it makes is no edit
                box.value = float(v)

    def _edited(self, j: int, what: str, box: Any) -> Callable[[Any], None]:
        def changed(_: Any) -> None:
            if float(box.value) == self._boxed.get(box.label):
                return
            i = int(self.key.value) - 1
            centres, gains = self._values(i)
            chain = self.chain
            if what == "centre":
                centres[j] = float(box.value)
                ok = self.set_key(i, centers=np.where(chain.prismatic, centres, np.radians(centres)))
            else:
                gains[j] = float(box.value)
                ok = self.set_key(i, gains=gains)
            if ok:
                self._boxed[box.label] = float(box.value)
                self.pose_at(i, chain.reference_in_parent + self.keys()[i].foot_m)
            else:
                box.value = self._boxed[box.label]
        return changed
