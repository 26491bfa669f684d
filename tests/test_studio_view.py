"""The studio's view, server side: the centre of mass, the upcoming footholds (each transferring foot
lands where the view showed it would), the gait diagram (pale exactly where the engine's schedule has
a leg in transfer), the drive pad and keys (the same live commands as the sliders), and the token a
page beyond localhost must bring."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("viser")

from poda_hw.figure.loader import load_figure  # noqa: E402
from poda_hw.locomotion.engine import Engine, Frame  # noqa: E402
from poda_hw.locomotion.sway import section_masses  # noqa: E402
from poda_hw.studio import gaitdiagram  # noqa: E402
from poda_hw.studio.geometry import frame_geometry  # noqa: E402

pytestmark = pytest.mark.studio


@pytest.fixture(scope="module")
def figure():
    return load_figure("servo_quadruped")


@pytest.fixture(scope="module")
def server():
    import viser
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_the_centre_of_mass_is_the_whole_figure_s_at_the_frame_s_angles(figure):
    q = figure.center.copy()
    body = np.eye(4)
    body[:3, 3] = [0.3, -0.2, 0.1]
    frame = Frame(0.0, 0, body, q, np.zeros((len(figure.legs), 3)), np.ones(len(figure.legs), bool),
                  np.zeros(len(figure.legs)))
    poses = figure.section_poses(q)
    masses = section_masses(figure)                   # the sway's model, at the centre angles
    total = sum(m for m, _ in masses.values())
    want = sum(m * (poses[s][:3, :3] @ c + poses[s][:3, 3]) for s, (m, c) in masses.items()) / total
    assert np.allclose(frame_geometry(figure, frame).com, want + body[:3, 3], atol=1e-12)
    bent = q + 0.3                                    # the legs moved: the centre of mass moves with them
    moved = frame_geometry(figure, Frame(0.0, 0, body, bent, frame.feet_in_world, frame.contact,
                                         frame.residual_m)).com
    assert np.linalg.norm(moved - want - body[:3, 3]) > 1e-4


@pytest.mark.parametrize("name", ["poda_quadruped", "biped", "insect14", "mixed"])
def test_the_view_s_kinematics_draw_the_chains_points_and_sections_of_the_figure_s_own_kinematics(name):
    from poda_hw.limb.clearance import chain_points, link_segments
    from poda_hw.studio.geometry import Kinematics
    from tests.test_kernels import figure as kernels_figure  # "mixed": prismatic joints, a neck chain
    fig = kernels_figure(name)
    rng = np.random.default_rng(3)
    kinematics = Kinematics(fig)
    for _ in range(3):
        q = fig.reference_q + rng.normal(0, 0.3, fig.n_joints)
        body = np.eye(4)
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        body[:3, :3] = rotation * np.sign(np.linalg.det(rotation))      # a rotation (det +1)
        body[:3, 3] = rng.normal(size=3)
        frame = Frame(0.0, 0, body, q, np.zeros((len(fig.legs), 3)), np.ones(len(fig.legs), bool),
                      np.zeros(len(fig.legs)))
        g = kinematics.geometry(frame)
        in_root = fig.section_poses(q)
        assert np.allclose(g.section_poses, [body @ in_root[s.name] for s in fig.sections], atol=1e-12)
        want = []
        for c in fig.chains:                             # the chains' DH polylines, in the world
            pts, _ = chain_points(c, fig.q_of(q, c.name)[None])
            P = body @ in_root[c.parent]
            want.append((pts[0] @ P[:3, :3].T + P[:3, 3])[link_segments(c)])
        assert g.links.shape == np.concatenate(want).shape
        assert np.allclose(g.links, np.concatenate(want), atol=1e-12)
        assert np.allclose(g.com, frame_geometry(fig, frame).com, atol=1e-12)


@pytest.mark.slow
def test_each_transferring_foot_lands_where_the_view_said_and_the_diagram_follows_the_schedule(figure, server):
    from poda_hw.studio.view import View
    view = View(server, figure)
    engine = Engine(figure, gait="walk", path="straight:5", speed=0.04, rate_hz=50, kinematic=True,
                    block_frames=16)
    said: dict[int, np.ndarray] = {}                 # leg: the landing shown while in transfer
    landed, checked_columns = 0, 0
    prev = None
    for _ in range(200):
        frame = engine.step()
        outlook = engine.outlook()
        view.update(frame, outlook)
        shown = view.upcoming(frame.index, frame.contact)
        for leg, hold in enumerate(shown):
            if prev is not None and frame.contact[leg] and not prev[leg]:       # touchdown now
                assert leg in said, f"leg {leg} landed with no foothold shown"
                assert np.linalg.norm(frame.feet_in_world[leg] - said.pop(leg)) < 2e-3
                landed += 1
            elif not frame.contact[leg]:
                assert hold is not None and view.shown_footholds[leg] is not None
                said[leg] = hold
            else:
                assert hold is None and view.shown_footholds[leg] is None
        prev = np.array(frame.contact)
        if frame.index % 25 == 0:
            img = gaitdiagram.diagram(outlook, frame.t)
            times = gaitdiagram.column_times(frame.t, outlook.period_s)
            support = engine.schedule.support_block(times)
            for leg in range(len(figure.legs)):
                row = img[leg * gaitdiagram.ROW_PX]
                pale = np.all(row == gaitdiagram.TRANSFER_RGB, axis=1)
                dark = np.all(row == gaitdiagram.SUPPORT_RGB, axis=1)
                assert np.array_equal(pale, ~support[:, leg] & (pale | dark))
                assert np.array_equal(dark, support[:, leg] & (pale | dark))
                checked_columns += int((pale | dark).sum())
            assert np.all(img[:, gaitdiagram.WIDTH_PX // 2] == gaitdiagram.NOW_RGB)
    assert landed >= 6 and checked_columns > 8 * gaitdiagram.WIDTH_PX


def test_the_pad_and_the_keys_send_the_sliders_speed_and_turn_commands(server):
    from poda_hw.live.inbox import Inbox
    from poda_hw.studio.drivepad import KEYS
    from poda_hw.studio.panels import Panels
    inbox = Inbox()
    p = Panels(server, inbox, gaits=["walk"], postures=[], speed_mps=0.03, period_s=1.2, duty=0.75)

    def sent():
        return [(a.command.kind, *a.command.args) for a in inbox.take() if a.source == "studio"]
    p.pad.value = "0.060 +30"                          # what the pad's script writes when dragged
    assert sent() == [("speed", 0.06), ("turn", 30.0)] and (p.speed.value, p.turn.value) == (0.06, 30.0)
    p.pad.value = "fast left"
    assert p.message.content.startswith("refused: Pad 'fast left': give a speed") and not sent()
    assert p.pad.value == "0.060 +30"                  # the field put back
    p.pad.value = "0.5 0"                              # beyond the slider's top (0.12 m/s)
    assert "the speed goes 0..0.12 m/s" in p.message.content and not sent()
    p.key("faster")
    p.key("left")
    assert sent() == [("speed", 0.072), ("turn", 40.0)]
    assert p.pad.value == "0.072 +40" and "left:27.78%;top:40.00%" in p.pad_view.content   # the puck moved
    p.key("stop")
    p.key("estop")
    assert sent() == [("stop",), ("estop",)]
    assert [h.hotkey for h in p.keys] == [k[1] for k in KEYS] and len(p.keys) == 10


def test_beyond_localhost_the_page_and_its_websocket_are_refused_without_the_token(figure):
    import urllib.error
    import urllib.request

    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from poda_hw.live.inbox import Inbox
    from poda_hw.studio.server import Studio
    from poda_hw.studio.token import cookie_name, new_token
    token = new_token()
    studio = Studio(figure, Inbox(), lambda: "", gaits=["walk"], postures=[], speed_mps=0.03, period_s=1.2,
                    duty=0.75, host="0.0.0.0", port=0, token=token)
    try:
        assert studio.url == f"http://0.0.0.0:{studio.port}/?token={token}"
        base = f"127.0.0.1:{studio.port}"
        for path in ("/", "/index.html", f"/?token={token[:-1]}x"):
            with pytest.raises(urllib.error.HTTPError) as refused:
                urllib.request.urlopen(f"http://{base}{path}", timeout=10)
            assert refused.value.code == 403
        with urllib.request.urlopen(f"http://{base}/?token={token}", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
            cookie = page.headers["Set-Cookie"]
        assert cookie.startswith(f"{cookie_name(token)}={token};") and "HttpOnly" in cookie
        protocol = [f"viser-v{viser.__version__}"]
        with pytest.raises(InvalidStatus) as refused_ws:                  # no token: no handshake, no data
            connect(f"ws://{base}", subprotocols=protocol, open_timeout=10)
        assert refused_ws.value.response.status_code == 403
        with connect(f"ws://{base}", subprotocols=protocol, open_timeout=10,
                     additional_headers={"Cookie": cookie.split(";")[0]}) as ws:
            assert len(ws.recv(timeout=10)) > 0                           # with it: the scene comes
    finally:
        studio.close()


def test_the_page_is_served_with_its_webgl_asked_for_without_antialiasing_and_no_background_plane(figure):
    import gzip
    import urllib.error
    import urllib.request

    from poda_hw.live.inbox import Inbox
    from poda_hw.studio.page import SCRIPTS
    from poda_hw.studio.server import Studio
    studio = Studio(figure, Inbox(), lambda: "", gaits=["walk"], postures=[], speed_mps=0.03, period_s=1.2,
                    duty=0.75, port=0)
    script = SCRIPTS.encode()
    try:
        for path in ("/", "/index.html"):
            for encoding in ("gzip", "identity"):
                request = urllib.request.Request(studio.url + path, headers={"Accept-Encoding": encoding})
                with urllib.request.urlopen(request, timeout=10) as answer:
                    body = answer.read()
                    assert int(answer.headers["Content-Length"]) == len(body)
                    zipped = answer.headers["Content-Encoding"] == "gzip"
                assert zipped == (encoding == "gzip")
                html = gzip.decompress(body) if zipped else body
                head = html.index(b"<head>") + len(b"<head>")
                assert html[head:head + len(script)] == script        # before the page's own scripts
                assert html.count(b"antialias: false") == 1 and html.count(b"backgroundMaterial") == 2
        with pytest.raises(urllib.error.HTTPError) as missing:              # not a page: viser's answer
            urllib.request.urlopen(studio.url + "/missing.js", timeout=10)
        assert missing.value.code == 404
    finally:
        studio.close()


def test_the_unit_box_s_faces_have_their_own_corners_turned_outward():
    from poda_hw.studio.meshes import box
    v, f = box()
    assert v.shape == (24, 3) and f.shape == (12, 3) and np.abs(v).max() == 0.5
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    normal = np.cross(b - a, c - a)
    centre = (a + b + c) / 3
    assert np.all(np.einsum("ij,ij->i", normal, centre) > 0)               # counter-clockwise from outside
    for quad in np.split(np.arange(24), 6):       # each face's four corners: on one side only, used by it only
        on = np.isin(f, quad).all(axis=1)
        assert on.sum() == 2 and np.isin(f[~on], quad).sum() == 0
        assert (np.ptp(v[quad], axis=0) == 0).sum() == 1


def test_the_grid_moves_by_whole_cells_under_the_walking_body(figure, server):
    from poda_hw.studio.view import GRID_DOTS, View
    view = View(server, figure)
    cell = view.grid_cell_m
    assert len(view.grid.points) == GRID_DOTS ** 2 and np.allclose(view.grid.position, 0.0)
    feet, down = np.zeros((len(figure.legs), 3)), np.ones(len(figure.legs), bool)
    for k, x in enumerate([0.0, 0.4 * cell, 0.6 * cell, 3.3 * cell, -7.8 * cell]):
        body = np.eye(4)
        body[:3, 3] = [x, -2.4 * cell, 0.1]
        view.update(Frame(0.02 * k, k, body, figure.center.copy(), feet, down, np.zeros(len(figure.legs))))
        at = np.asarray(view.grid.position)
        assert np.allclose(at[:2] / cell, np.round(at[:2] / cell)) and at[2] == 0.0   # the dots stay put
        assert np.all(np.abs(at[:2] - body[:2, 3]) <= 0.5 * cell + 1e-12)             # under the body
    assert np.allclose(view.grid.position[:2], [-8 * cell, -2 * cell])
