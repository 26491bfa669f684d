"""The 3D view: the figure of the latest frame drawn in a viser scene, at the display rate.

    view = View(server, figure)
    view.update(frame, outlook)   # from the display thread (Studio), never the frame loop

Each kind of solid is one batched mesh (meshes.py): the boxes, the cylinders, the spheres — three
messages a frame — opaque (translucent boxes washed the whole picture out under SwiftShader), in
three.js's toon material (5 tones: lit without the standard material's specular term, which cost
SwiftShader a quarter of the view). Drawn: a ground grid (dots at its crossings, sent once, moved in
whole cells to stay under the body); each section a box of its `size_m`; every chain's links as
thin cylinders; each foot a sphere of its radius (solid colour in support, pale in transfer); the
footprints (where feet planted, the last MAX_FOOTPRINTS); the support polygon on the ground; the body
path behind (the last MAX_TRAIL points, sent PATH_HZ times a second); the centre of mass (the whole
figure's at the frame's joint angles, `geometry.Kinematics`) as a dark ball and its projection on
the ground as a dark disc; each leg in transfer's upcoming foothold — where it lands, from the
engine's `Outlook` (locomotion/outlook.py) — as a magenta disc of its foot's radius on the ground.
What this costs the page under SwiftShader, part by part: docs/studio.md, Benchmark. The camera
follows the body (`follow`: a chase camera at a fixed offset, looking at the ground under the body) or
stays where the viewer put it.
"""

from __future__ import annotations

import collections
import time

import numpy as np
import viser
import viser.transforms as vtf

from ..figure.model import Figure
from ..limb.clearance import link_segments
from ..locomotion.engine import Frame
from ..locomotion.outlook import Outlook
from .geometry import Kinematics, support_polygon
from .meshes import along, box, cylinder, sphere

#: the footprints kept (planted feet, newest last) and the body path points kept
MAX_FOOTPRINTS = 400
MAX_TRAIL = 1000
#: the body path keeps a point every this far (m), and is sent to the page at most this often (1/s):
#: 10 m of path in 1000 dots (2000 dots 5 mm apart and the footprints cost SwiftShader's page
#: ~6 ms of its ~33 a frame, docs/studio.md, Benchmark)
TRAIL_STEP_M = 0.01
PATH_HZ = 4.0
#: the ground grid's dots each way (its cells are half the figure's largest section size), and their
#: size in that size
GRID_DOTS = 41
GRID_DOT = 0.012
GRID_RGB = (150, 150, 150)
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
        self.kinematics = Kinematics(figure)
        self.follow = False
        scene = server.scene
        scene.set_up_direction("+z")
        # what SwiftShader (the headless browser's software WebGL) paid most for besides the infinite
        # grid (docs/studio.md, Benchmark): the image-based lighting of viser's default environment
        # map and the default light's cascaded shadow maps (more passes a frame); the lights stay,
        # and a hemisphere light lights the sides the environment map lit
        scene.configure_environment_map(None)
        scene.configure_default_lights(True, cast_shadow=False)
        scene.add_light_hemisphere("/light", sky_color=(255, 255, 255), ground_color=(150, 150, 150), intensity=1.5)
        scale_m = float(np.max([s.size_m.max() for s in figure.sections]))
        self.grid_cell_m = 0.5 * scale_m
        self.grid = self._grid(scale_m)
        self.camera_offset_m = CAMERA_OFFSET * scale_m
        server.initial_camera.position = tuple(self.camera_offset_m)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        L = len(figure.legs)
        self.link_radius_m = 0.25 * float(min(c.foot_radius_m for c in figure.chains))
        self.n_links = sum(len(link_segments(c)) for c in figure.chains)
        self.foot_radius_m = np.array([float(c.foot_radius_m) for c in figure.legs])
        self.sections = self._batch("/figure/sections", box(), np.tile(SECTION_RGB, (len(figure.sections), 1)),
                                    scales=np.array([s.size_m for s in figure.sections], dtype=float))
        # one batch of unit cylinders: the links, the support polygon's edges, the upcoming footholds
        # (discs) and the centre of mass's disc on the ground, in that order
        self.n_cylinders = self.n_links + 2 * L + 1
        self.cylinders = self._batch("/figure/cylinders", cylinder(12), np.vstack(
            [np.tile(LINK_RGB, (self.n_links, 1)), np.tile(POLYGON_RGB, (L, 1)), np.tile(FOOTHOLD_RGB, (L, 1)),
             [COM_RGB]]))
        # one batch of unit spheres: the feet, then the centre of mass
        self.spheres = self._batch("/figure/spheres", sphere(), np.vstack([np.tile(SUPPORT_RGB, (L, 1)), [COM_RGB]]),
                                   scales=np.append(self.foot_radius_m, 2 * self.link_radius_m))
        self._coloured: np.ndarray | None = None         # the contact the spheres' colours show
        # the ground marks' point clouds, made once: their points are replaced (a point cloud added
        # again costs the page a shader compilation, hundreds of ms under SwiftShader)
        self.footprints_cloud = scene.add_point_cloud("/ground/footprints", points=np.zeros((1, 3)),
                                                      colors=FOOTPRINT_RGB, point_size=0.01, point_shape="circle",
                                                      point_shading="flat", visible=False)
        self.path_cloud = scene.add_point_cloud("/ground/path", points=np.zeros((1, 3)), colors=TRAIL_RGB,
                                                point_size=self.link_radius_m, point_shape="circle",
                                                point_shading="flat", visible=False)
        self._path_due, self._trail_added, self._path_sent = 0.0, 0, 0
        self._planted: np.ndarray | None = None
        self.footprints: collections.deque[np.ndarray] = collections.deque(maxlen=MAX_FOOTPRINTS)
        self.trail: collections.deque[np.ndarray] = collections.deque(maxlen=MAX_TRAIL)
        #: per leg {touchdown frame: where the foot lands (3,)}, from the outlooks seen
        self.landings: list[dict[int, np.ndarray]] = [{} for _ in figure.legs]
        #: per leg, the upcoming foothold drawn (None: none, the leg supports or it is not known)
        self.shown_footholds: list[np.ndarray | None] = [None] * L
        self._outlook: Outlook | None = None
        self.frames_drawn = 0

    def _grid(self, scale_m: float) -> viser.PointCloudHandle:
        """The ground grid: a dot at every crossing of lines `grid_cell_m` apart, GRID_DOTS each way
        about the node's position (one point cloud, sent once; `_mark` moves it by whole cells under the
        body, so the dots stay where they are on the ground). Under SwiftShader viser's infinite grid
        (a shader over every pixel of the ground) cost the page 110 ms a frame, a mesh of thin quads as
        lines 30 ms more than 81 × 81 dots, which cost 12–35 ms; 41 × 41 flat dots cost 7, viser's
        line segments through them 14 (Benchmark)."""
        ticks = (np.arange(GRID_DOTS) - GRID_DOTS // 2) * self.grid_cell_m
        x, y = np.meshgrid(ticks, ticks)
        return self.server.scene.add_point_cloud(
            "/ground/grid", points=np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)]), colors=GRID_RGB,
            point_size=GRID_DOT * scale_m, point_shape="square", point_shading="flat")

    def _batch(self, name: str, mesh: tuple[np.ndarray, np.ndarray], rgb: np.ndarray,
               scales: np.ndarray | None = None) -> viser.BatchedMeshHandle:
        """len(rgb) instances of `mesh` coloured `rgb` (n, 3), one handle, at the origin until `update`
        moves them, `scales` (n, 3) or (n,) (default 0: not drawn until then)."""
        n = len(rgb)
        return self.server.scene.add_batched_meshes_simple(
            name, mesh[0], mesh[1], batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            batched_positions=np.zeros((n, 3)),
            batched_scales=np.zeros((n, 3)) if scales is None else scales,
            batched_colors=np.asarray(rgb).astype(np.uint8), lod="off", side="double", material="toon5",
            cast_shadow=False, receive_shadow=False)

    def update(self, frame: Frame, outlook: Outlook | None = None) -> None:
        """Draw `frame`: the figure's poses, the ground marks, and the camera when it follows;
        `outlook` (the engine's newest) for the upcoming footholds. Three batched meshes move (the
        spheres' colours sent only when a foot's contact changed)."""
        g = self.kinematics.geometry(frame)
        if outlook is not None and outlook is not self._outlook:
            self._learn(outlook)
        L, nl = len(g.feet), self.n_links
        self.shown_footholds = self.upcoming(frame.index, g.contact)
        a, b = np.zeros((self.n_cylinders, 3)), np.zeros((self.n_cylinders, 3))
        a[:nl], b[:nl] = g.links[:, 0], g.links[:, 1]
        poly = support_polygon(g.feet, g.contact) + [0.0, 0.0, 0.001]
        n = len(poly) if len(poly) >= 3 else 0     # its edges as thin cylinders (line widths fail in software
        a[nl:nl + n], b[nl:nl + n] = poly[:n], np.roll(poly, -1, axis=0)[:n]     # WebGL: they cover the screen)
        wxyz, mid, length = along(a, b)
        radius = np.full(self.n_cylinders, self.link_radius_m) * (length > 0)
        discs = nl + L + np.arange(L + 1)          # the footholds, then the centre of mass's disc
        shown = np.array([h is not None for h in self.shown_footholds] + [True])
        mid[discs] = [(h[0], h[1], 0.001) if h is not None else (0.0, 0.0, 0.0) for h in self.shown_footholds] \
            + [(float(g.com[0]), float(g.com[1]), 0.0005)]
        radius[discs] = np.append(self.foot_radius_m, 3 * self.link_radius_m) * shown
        length[discs] = 0.002 * shown
        with self.server.atomic():
            P = g.section_poses
            self.sections.batched_positions = P[:, :3, 3]
            self.sections.batched_wxyzs = vtf.SO3.from_matrix(P[:, :3, :3]).wxyz
            self.cylinders.batched_positions = mid
            self.cylinders.batched_wxyzs = wxyz
            self.cylinders.batched_scales = np.column_stack([radius, radius, length])
            self.spheres.batched_positions = np.vstack([g.feet, g.com])
            if self._coloured is None or not np.array_equal(self._coloured, g.contact):
                self._coloured = g.contact.copy()
                self.spheres.batched_colors = np.vstack(
                    [np.where(g.contact[:, None], SUPPORT_RGB, TRANSFER_RGB), [COM_RGB]]).astype(np.uint8)
            self._mark(g.feet, g.contact, frame)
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
        """The ground marks — the footprints of feet newly planted, the body path (at most PATH_HZ
        times a second), the grid moved by whole cells under the body — and the camera when it follows."""
        new = contact if self._planted is None else contact & ~self._planted
        self._planted = contact.copy()
        if new.any():
            self.footprints.extend(np.column_stack([feet[new, :2], np.full(int(new.sum()), 0.001)]))
            self.footprints_cloud.points = np.array(self.footprints)
            self.footprints_cloud.visible = True
        body = np.asarray(frame.body_in_world)[:3, 3]
        ground = np.array([body[0], body[1], 0.002])
        centre = np.round(body[:2] / self.grid_cell_m) * self.grid_cell_m
        if not np.allclose(centre, self.grid.position[:2]):
            self.grid.position = (float(centre[0]), float(centre[1]), 0.0)
        if not self.trail or np.linalg.norm(ground - self.trail[-1]) >= TRAIL_STEP_M:
            self.trail.append(ground)
            self._trail_added += 1
        now = time.monotonic()
        if now >= self._path_due and self._trail_added != self._path_sent:
            self._path_due, self._path_sent = now + 1.0 / PATH_HZ, self._trail_added
            self.path_cloud.points = np.array(self.trail)
            self.path_cloud.visible = True
        if self.follow:
            target = np.array([body[0], body[1], 0.0])
            for client in self.server.get_clients().values():
                client.camera.look_at = tuple(target)
                client.camera.position = tuple(target + self.camera_offset_m)
