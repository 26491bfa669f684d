"""The 3D view: the figure of the latest frame drawn in a viser scene, at the display rate.

    view = View(server, figure)
    view.update(frame, outlook)   # from the display thread (Studio), never the frame loop

Each kind of solid is one batched mesh (meshes.py: one message a frame for all the links, all the
feet, ...), opaque (translucent boxes washed the whole picture out under SwiftShader). Drawn: a ground
grid; each section a box of its `size_m`; every chain's links as thin cylinders; each foot a sphere
of its radius (solid colour in support, pale in transfer); the footprints (where feet planted, the
last MAX_FOOTPRINTS); the support polygon on the ground; the body path behind (the last MAX_TRAIL
points); the centre of mass (the whole figure's at the frame's joint angles,
`geometry.frame_geometry`) as a dark ball and its projection on the ground as a dark disc; each leg in
transfer's upcoming foothold — where it lands, from the engine's `Outlook` (locomotion/outlook.py) —
as a magenta disc of its foot's radius on the ground. The camera follows the body (`follow`: a chase camera at
a fixed offset, looking at the ground under the body) or stays where the viewer put it.
"""

from __future__ import annotations

import collections

import numpy as np
import viser
import viser.transforms as vtf

from ..figure.model import Figure
from ..limb.clearance import link_segments
from ..locomotion.engine import Frame
from ..locomotion.outlook import Outlook
from .geometry import frame_geometry, support_polygon
from .meshes import along, box, cylinder, sphere

#: the footprints kept (planted feet, newest last) and the body path points kept
MAX_FOOTPRINTS = 400
MAX_TRAIL = 2000
#: the body path keeps a point every this far (m)
TRAIL_STEP_M = 0.005
SECTION_RGB = (90, 130, 200)
LINK_RGB = (40, 40, 40)
SUPPORT_RGB = (220, 60, 40)
TRANSFER_RGB = (240, 180, 160)
FOOTPRINT_RGB = (120, 120, 120)
POLYGON_RGB = (230, 150, 0)
TRAIL_RGB = (30, 150, 60)
COM_RGB = (20, 20, 20)
FOOTHOLD_RGB = (200, 0, 160)
#: where the camera starts, from the body, in the figure's largest section sizes
CAMERA_OFFSET = np.array([-2.5, -3.0, 1.8])


class View:
    """The scene of `figure` in `server`, moved to each frame given to `update`."""

    def __init__(self, server: viser.ViserServer, figure: Figure):
        self.server, self.figure = server, figure
        self.follow = False
        scene = server.scene
        scene.set_up_direction("+z")
        scale_m = float(np.max([s.size_m.max() for s in figure.sections]))
        scene.add_grid("/ground", width=40 * scale_m, height=40 * scale_m, cell_size=scale_m / 4, plane="xy",
                       infinite_grid=True, fade_distance=40 * scale_m, shadow_opacity=0.0)
        self.camera_offset_m = CAMERA_OFFSET * scale_m
        server.initial_camera.position = tuple(self.camera_offset_m)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        L = len(figure.legs)
        self.link_radius_m = 0.25 * float(min(c.foot_radius_m for c in figure.chains))
        self.n_links = sum(len(link_segments(c)) for c in figure.chains)
        self.sections = self._batch("/figure/sections", box(), len(figure.sections), SECTION_RGB,
                                    scales=np.array([s.size_m for s in figure.sections], dtype=float))
        self.links = self._batch("/figure/links", cylinder(), self.n_links, LINK_RGB)
        self.foot_radius_m = np.array([float(c.foot_radius_m) for c in figure.legs])
        self.feet = self._batch("/figure/feet", sphere(), L, SUPPORT_RGB, scales=self.foot_radius_m)
        self.support = self._batch("/ground/support", cylinder(6), L, POLYGON_RGB)
        self.footholds = self._batch("/ground/footholds", cylinder(16), L, FOOTHOLD_RGB)
        self.com = scene.add_icosphere("/figure/com", radius=2 * self.link_radius_m, color=COM_RGB)
        self.com_ground = scene.add_cylinder("/ground/com", radius=3 * self.link_radius_m, height=0.001,
                                             color=COM_RGB, radial_segments=16)
        self._planted: np.ndarray | None = None
        self.footprints: collections.deque[np.ndarray] = collections.deque(maxlen=MAX_FOOTPRINTS)
        self.trail: collections.deque[np.ndarray] = collections.deque(maxlen=MAX_TRAIL)
        #: per leg {touchdown frame: where the foot lands (3,)}, from the outlooks seen
        self.landings: list[dict[int, np.ndarray]] = [{} for _ in figure.legs]
        #: per leg, the upcoming foothold drawn (None: none, the leg supports or it is not known)
        self.shown_footholds: list[np.ndarray | None] = [None] * L
        self._outlook: Outlook | None = None
        self.frames_drawn = 0

    def _batch(self, name: str, mesh: tuple[np.ndarray, np.ndarray], n: int, rgb: tuple[int, int, int],
               opacity: float | None = None, scales: np.ndarray | None = None) -> viser.BatchedMeshHandle:
        """n instances of `mesh` (all at the origin until drawn), one handle."""
        return self.server.scene.add_batched_meshes_simple(
            name, mesh[0], mesh[1], batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            batched_positions=np.zeros((n, 3)), batched_scales=np.zeros((n, 3)) if scales is None else scales,
            batched_colors=np.tile(rgb, (n, 1)).astype(np.uint8), opacity=opacity, lod="off", side="double",
            cast_shadow=False, receive_shadow=False)

    def update(self, frame: Frame, outlook: Outlook | None = None) -> None:
        """Draw `frame`: the figure's poses, the ground marks, and the camera when it follows;
        `outlook` (the engine's newest) for the upcoming footholds."""
        g = frame_geometry(self.figure, frame)
        if outlook is not None and outlook is not self._outlook:
            self._learn(outlook)
        with self.server.atomic():
            P = g.section_poses
            self.sections.batched_positions = P[:, :3, 3]
            self.sections.batched_wxyzs = vtf.SO3.from_matrix(P[:, :3, :3]).wxyz
            _segments(self.links, g.links[:, 0], g.links[:, 1], self.link_radius_m)
            self.feet.batched_positions = g.feet
            self.feet.batched_colors = np.where(g.contact[:, None], SUPPORT_RGB, TRANSFER_RGB).astype(np.uint8)
            self._mark(g.feet, g.contact, frame)
            self.com.position = tuple(g.com)
            self.com_ground.position = (float(g.com[0]), float(g.com[1]), 0.0005)
            self.shown_footholds = self.upcoming(frame.index, g.contact)
            at = np.array([(h[0], h[1], 0.001) if h is not None else (0.0, 0.0, 0.0) for h in self.shown_footholds])
            shown = np.array([h is not None for h in self.shown_footholds])
            self.footholds.batched_positions = at
            self.footholds.batched_scales = np.column_stack([self.foot_radius_m * shown, self.foot_radius_m * shown,
                                                             np.full(len(at), 0.002) * shown])
        self.frames_drawn += 1

    def _learn(self, outlook: Outlook) -> None:
        """Keep `outlook`'s landings: for each leg it names, they replace those from its first one on
        (a live command re-plans what is not shown yet)."""
        self._outlook = outlook
        for leg in np.unique(outlook.landings[:, 0]).astype(int):
            rows = outlook.landings[outlook.landings[:, 0] == leg]
            first = int(rows[:, 1].min())
            kept = {k: p for k, p in self.landings[leg].items() if k < first}
            kept.update({int(r[1]): r[2:5].copy() for r in rows})
            self.landings[leg] = kept

    def upcoming(self, k: int, contact: np.ndarray) -> list[np.ndarray | None]:
        """Per leg, at frame k: where it lands next (3,) when it is in transfer and that is known,
        else None. Landings already passed are forgotten."""
        out: list[np.ndarray | None] = []
        for leg, (known, down) in enumerate(zip(self.landings, contact)):
            self.landings[leg] = known = {kk: p for kk, p in known.items() if kk > k}
            out.append(None if down or not known else known[min(known)])
        return out

    def _mark(self, feet: np.ndarray, contact: np.ndarray, frame: Frame) -> None:
        """The ground marks: footprints of feet newly planted, the support polygon, the body path."""
        scene = self.server.scene
        new = contact if self._planted is None else contact & ~self._planted
        self._planted = contact.copy()
        if new.any():
            self.footprints.extend(np.column_stack([feet[new, :2], np.full(int(new.sum()), 0.001)]))
            scene.add_point_cloud("/ground/footprints", points=np.array(self.footprints), colors=FOOTPRINT_RGB,
                                  point_size=0.01, point_shape="circle")
        poly = support_polygon(feet, contact) + [0.0, 0.0, 0.001]
        n = len(poly) if len(poly) >= 3 else 0          # its edges as thin cylinders (line widths fail in
        a = np.zeros((len(self.feet.batched_positions), 3))     # software WebGL: the lines cover the screen)
        b = a.copy()
        a[:n], b[:n] = poly[:n], np.roll(poly, -1, axis=0)[:n]
        _segments(self.support, a, b, self.link_radius_m)
        body = np.asarray(frame.body_in_world)[:3, 3]
        ground = np.array([body[0], body[1], 0.002])
        if not self.trail or np.linalg.norm(ground - self.trail[-1]) >= TRAIL_STEP_M:
            self.trail.append(ground)
            scene.add_point_cloud("/ground/path", points=np.array(self.trail), colors=TRAIL_RGB,
                                  point_size=self.link_radius_m, point_shape="circle")
        if self.follow:
            target = np.array([body[0], body[1], 0.0])
            for client in self.server.get_clients().values():
                client.camera.look_at = tuple(target)
                client.camera.position = tuple(target + self.camera_offset_m)


def _segments(handle: viser.BatchedMeshHandle, a: np.ndarray, b: np.ndarray, radius_m: float) -> None:
    """Put the batch's unit cylinders along the segments a → b (n, 3) m, `radius_m` thick (a zero-length
    segment draws nothing)."""
    wxyz, mid, length = along(a, b)
    handle.batched_positions = mid
    handle.batched_wxyzs = wxyz
    handle.batched_scales = np.column_stack([np.full(len(a), radius_m) * (length > 0),
                                             np.full(len(a), radius_m) * (length > 0), length])
