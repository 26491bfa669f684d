"""The studio's Step panel and the handles where the body is, server side (no browser: the values and
drags set as the page would): a key leg position dragged writes the leg's `step` (the leg in IK at
it), one out of reach or a gain out of [0, 1] refused with its line and nothing changed, the centre
angles per key written in degrees, the saved file walks the new step; the reference handles follow
the body, the path's handles lie on the path walked; the slalom preset and speed keys sent (a bad key
refused); the Period and Duty boxes show a new gait's timing without sending it."""

from __future__ import annotations

import copy
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("tomlkit")

import viser  # noqa: E402
import viser.transforms as vtf  # noqa: E402

from poda_hw.figure.loader import load_figure, resolve_figure, resolve_shipped  # noqa: E402
from poda_hw.limb.clearance import chain_points  # noqa: E402
from poda_hw.live.commands import apply  # noqa: E402
from poda_hw.live.inbox import Inbox  # noqa: E402
from poda_hw.locomotion.engine import Engine  # noqa: E402
from poda_hw.locomotion.path import parse_path  # noqa: E402
from poda_hw.studio.document import FigureDocument  # noqa: E402
from poda_hw.studio.editors import SPEED_KEYS, Editors  # noqa: E402
from poda_hw.studio.panels import Panels  # noqa: E402
from poda_hw.studio.step import KEY_RGB, StepPanel, walked_keys  # noqa: E402
from tests.test_drive import run_cli  # noqa: E402

pytestmark = pytest.mark.studio

RATE_HZ = 50.0


def dragged(handle, position, phases=("start", "update", "end")) -> None:
    """A drag of `handle` to `position` (3,) as the page reports it (its update callbacks)."""
    for phase in phases:
        handle.position = tuple(position)
        for callback in handle._impl_aux.update_cb:
            callback(viser.TransformControlsEvent(None, None, handle, phase))


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """servo_quadruped (a copy) walked 1.5 s, and on one viser server its panels, its editors over the
    copy's document and the Step panel, their latest frame the engine's (settable); `state` the gait
    and timing the editors are told are walked."""
    path = tmp_path_factory.mktemp("step") / "quad.toml"
    shutil.copy(resolve_figure("servo_quadruped"), path)
    engine = Engine(load_figure(path), rate_hz=RATE_HZ)
    now = SimpleNamespace(frame=None, gait="walk", timing=(engine.gait.period_s, engine.gait.duty))
    for _ in range(int(1.5 * RATE_HZ)):
        now.frame = engine.step()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    inbox, lines = Inbox(), []
    panels = Panels(server, inbox, gaits=["walk", "trot"], postures=[], speed_mps=engine.gait.speed_mps,
                    period_s=engine.gait.period_s, duty=engine.gait.duty)
    panels.say = lines.append
    eds = Editors(server, inbox, FigureDocument.load(path), lines.append, gait=lambda: now.gait,
                  frame=lambda: now.frame, timing=lambda: now.timing, panels=panels)
    step = StepPanel(server, eds, walked_keys(engine), lambda: now.frame)
    yield SimpleNamespace(path=path, engine=engine, now=now, inbox=inbox, lines=lines, panels=panels,
                          editors=eds, step=step)
    server.stop()


def world(node) -> np.ndarray:
    """(4, 4) a scene frame's pose."""
    T = np.eye(4)
    T[:3, :3] = vtf.SO3(np.asarray(node.wxyz, float)).as_matrix()
    T[:3, 3] = node.position
    return T


def test_the_key_handles_are_the_walked_step_in_the_leg_s_section_which_they_follow(studio):
    step, engine, frame = studio.step, studio.engine, studio.now.frame
    chain = engine.figure.chain("front_left")
    keys = walked_keys(engine)["front_left"]
    assert len(step.handles) == len(keys) == 5                          # the default step's five
    for h, k in zip(step.handles, keys):
        np.testing.assert_allclose(h.position, chain.reference_in_parent + k.foot_m, atol=1e-9)
    assert step.key.value == "1" and [h.visible for h in step.handles] == [True, False, False, False, False]
    step.key.value = "3"                                  # only the chosen key's handle is drawn
    assert [h.visible for h in step.handles] == [False, False, True, False, False]
    step.key.value = "1"
    assert [h.visible for h in step.handles] == [True, False, False, False, False]
    dots = step.curve.points[-5:]                # the keys, dark, at the end of the curve's cloud
    np.testing.assert_allclose(dots, [chain.reference_in_parent + k.foot_m for k in keys], atol=2e-4)  # viser: float16
    assert (step.curve.colors[-5:] == KEY_RGB).all() and (step.curve.colors[:-5] != KEY_RGB).any(axis=1).all()
    step.refresh()
    section = np.asarray(frame.body_in_world) @ engine.figure.section_poses(frame.q)["body"]
    np.testing.assert_allclose(world(step.root), section, atol=1e-6)
    assert [b.label for b in step.boxes] == ["Centre abduct (deg)", "Gain abduct (0–1)", "Centre hip (deg)",
                                             "Gain hip (0–1)", "Centre knee (deg)", "Gain knee (0–1)"]
    assert [b.value for b in step.boxes] == pytest.approx([0.0, 0.2, -35.0, 0.1, 70.0, 0.1])


def test_a_key_dragged_moves_the_leg_in_ik_and_writes_the_step_an_engine_walks(studio):
    step, eds, lines, inbox = studio.step, studio.editors, studio.lines, studio.inbox
    chain = eds.document.figure.chain("front_left")
    apex = np.array(step.handles[2].position, float)
    higher = apex + [0.0, 0.0, 0.012]
    dragged(step.handles[2], higher, phases=("start", "update"))
    assert step.dragging and step.key.value == "3"
    q, residual = step.pose_at(2, higher)                               # the leg drawn there, in IK
    pts, _ = chain_points(chain, q[None])
    np.testing.assert_allclose(pts[0, -1], higher, atol=1e-4)
    np.testing.assert_allclose(step.ghost.batched_positions[-1], 0.5 * (pts[0, -3] + pts[0, -1]), atol=1e-9)
    dragged(step.handles[2], higher, phases=("end",))
    assert not step.dragging
    assert lines[-1].endswith(": taken live")                          # sent as the live figure command
    sent = [item.command for item in inbox.take()]
    assert [c.kind for c in sent] == ["figure"] and sent[0].args[0] == eds.document.text
    walking = copy.deepcopy(studio.engine)
    apply(walking, sent[0])                                            # the walking engine takes it
    assert walking.plan.steps[0].height_m == pytest.approx(0.040, abs=1e-3)
    keys = eds.document.figure.chain("front_left").step_keys
    np.testing.assert_allclose(keys[2].foot_m, [0.0, 0.0, 0.040], atol=1e-9)
    assert eds.document.get(("chain", "front_left", "step"))[2] == {"foot_m": [0.0, 0.0, 0.04]}
    # out of reach: refused with its line, the handle back, the document as it was
    before = eds.document.text
    dragged(step.handles[2], higher + [0.0, 0.0, 0.5])
    assert lines[-1].startswith(f"refused: {studio.path}:") and "chain[0].step[2].foot_m: the foot is out of " \
        "the leg's reach" in lines[-1]
    np.testing.assert_allclose(step.handles[2].position, higher, atol=1e-9)
    assert eds.document.text == before
    # an engine on the document walks the higher step: the foot's swing rises by the 12 mm
    heights = []
    for fig in (load_figure(resolve_figure("servo_quadruped")), eds.document.figure):
        e = Engine(fig, rate_hz=RATE_HZ, kinematic=True)
        z = np.array([e.step().feet_in_world[0, 2] for _ in range(int(2 * e.gait.period_s * RATE_HZ))])
        heights.append(z.max() - z.min())
    assert heights[1] - heights[0] == pytest.approx(0.012, abs=0.003)


def test_a_key_s_centre_and_gain_boxes_write_the_key_or_are_refused(studio):
    step, eds, lines = studio.step, studio.editors, studio.lines
    step.key.value = "1"
    gain = step.boxes[1]
    gain.value = 1.5
    assert lines[-1].startswith("refused: ") and "chain[0].step[0].gains: every gain must be in [0, 1]" in lines[-1]
    keys = eds.document.figure.chain("front_left").step_keys   # None: the library's step, no key written yet
    assert gain.value == pytest.approx(0.2) and (keys is None or keys[0].gains is None)
    step.boxes[0].value = 10.0                                        # Centre abduct (deg)
    assert lines[-1].endswith(": taken live")
    k = eds.document.figure.chain("front_left").step_keys[0]
    np.testing.assert_allclose(k.centers, np.radians([10.0, -35.0, 70.0]))
    assert eds.document.get(("chain", "front_left", "step"))[0]["centers"] == [10.0, -35.0, 70.0]
    # Save keeps it: poda check passes and the file's keys are the page's
    eds.save.value = True
    assert lines[-1].startswith("saved ")
    code, err = run_cli(["check", "-q", str(studio.path)])
    assert code == 0, err
    saved = load_figure(studio.path).chain("front_left").step_keys
    np.testing.assert_allclose(saved[0].centers, k.centers)
    # every key as the page has it (one the drag test moved too, when it ran first on this server)
    for in_file, in_page in zip(saved, eds.document.figure.chain("front_left").step_keys, strict=True):
        assert (in_file.foot_m is None) == (in_page.foot_m is None)
        if in_page.foot_m is not None:
            np.testing.assert_allclose(in_file.foot_m, in_page.foot_m)


def test_a_reference_position_edited_moves_the_key_handles_with_it(studio):
    step, eds = studio.step, studio.editors
    handle = eds.references["front_left"]
    before = np.array([h.position for h in step.handles])
    dragged(handle, np.array(handle.position) + [0.005, 0.0, 0.0], phases=("end",))
    assert "reference_from_hip_m" in studio.lines[-1]
    step.refresh()
    np.testing.assert_allclose(np.array([h.position for h in step.handles]), before + [0.005, 0.0, 0.0], atol=1e-6)
    dragged(handle, np.array(handle.position) - [0.005, 0.0, 0.0], phases=("end",))
    step.refresh()
    np.testing.assert_allclose(np.array([h.position for h in step.handles]), before, atol=1e-6)


def front_keys_written(studio) -> None:
    """front_left's keys written into the document (key 1 dragged 1 mm up and back), as the drag test
    leaves them: a test that needs them does not depend on running after it (xdist splits files)."""
    step, eds = studio.step, studio.editors
    if eds.document.figure.chain("front_left").step_keys is None:
        step.leg.value, step.key.value = "front_left", "1"
        at = np.array(step.handles[0].position)
        dragged(step.handles[0], at + [0.0, 0.0, 0.001])
        dragged(step.handles[0], at)
    assert eds.document.figure.chain("front_left").step_keys is not None


def test_keys_added_and_deleted_and_the_last_two_kept(studio):
    step, eds, lines = studio.step, studio.editors, studio.lines
    front_keys_written(studio)
    step.leg.value = "rear_left"                    # a copy of front_left: its keys inherited until written
    inherited = [k.foot_m for k in eds.document.figure.chain("rear_left").step_keys]
    step.key.value = "3"
    step.add_key.value = True                                          # the click
    keys = eds.document.figure.chain("rear_left").step_keys
    assert len(keys) == len(step.handles) == 6 and step.key.value == "4" and lines[-1].endswith(": taken live")
    np.testing.assert_allclose(keys[3].foot_m, 0.5 * (inherited[2] + inherited[3]))
    assert len(eds.document.figure.chain("front_left").step_keys) == 5          # its own, unchanged
    for n in (5, 4, 3, 2):
        step.delete_key.value = True
        assert len(eds.document.figure.chain("rear_left").step_keys) == len(step.handles) == n
    before = eds.document.text
    step.delete_key.value = True
    assert "chain[2].step: a step needs at least 2 key positions, got 1" in lines[-1]
    assert eds.document.text == before and len(step.handles) == 2
    eds.document = eds.document.edit(("chain", "rear_left", "step"), None)      # rear_left a copy again
    step.leg.value = "front_left"


def test_another_leg_chosen_shows_its_keys_in_its_section(studio):
    step, eds = studio.step, studio.editors
    front_keys_written(studio)
    step.leg.value = "rear_right"           # a mirror of rear_left, a copy of front_left: its step mirrored
    chain = eds.document.figure.chain("rear_right")
    front = eds.document.figure.chain("front_left").step_keys
    assert len(step.handles) == 5 and step.key.options == ("1", "2", "3", "4", "5")
    for h, k, f in zip(step.handles, chain.step_keys, front):
        np.testing.assert_allclose(k.foot_m, f.foot_m * [1.0, -1.0, 1.0])
        np.testing.assert_allclose(h.position, chain.reference_in_parent + k.foot_m, atol=1e-9)
    step.leg.value = "front_left"


def test_the_reference_handles_follow_the_body_and_the_path_handles_lie_on_the_path_walked(studio):
    eds, now, engine, inbox = studio.editors, studio.now, studio.engine, studio.inbox
    eds.refresh()
    np.testing.assert_allclose(world(eds.body_frame), now.frame.body_in_world, atol=1e-6)
    ref = engine.figure.chain("front_left").reference_in_parent   # body = root section: its own frame
    np.testing.assert_allclose(eds.references["front_left"].position, ref, atol=1e-9)
    inbox.take()
    dragged(eds.points[1], (0.5, 0.1, 0.0), phases=("end",))           # the path bends at its start
    (sent,) = [a.command for a in inbox.take()]
    walker = copy.deepcopy(engine)
    apply(walker, sent)
    walked = walker.path
    T = np.asarray(now.frame.body_in_world)
    for i in range(len(eds.points)):                                   # each point on the walked path
        at, _ = eds.point_in_world(i)
        s = np.linspace(0.0, walked.length_m, 4001)
        gap = np.min(np.linalg.norm(walked.position(s) - at[:2], axis=1))
        assert gap < 0.01, (i, gap)
    at0, _ = eds.point_in_world(0)
    assert np.linalg.norm(at0[:2] - T[:2, 3]) < 0.02                  # the first where the body was


def test_the_slalom_preset_and_speed_keys_are_sent_and_a_bad_key_refused(studio):
    eds, inbox, lines, engine = studio.editors, studio.inbox, studio.lines, studio.engine
    inbox.take()
    assert "slalom" in eds.presets.options
    eds.presets.value = "slalom"                                      # the click
    (sent,) = [a.command for a in inbox.take()]
    assert sent.args == (str(resolve_shipped("slalom", "paths")),)
    np.testing.assert_allclose(parse_path(sent.args[0]).speed_keys[:2], [[0.0, 0.05], [0.5, 0.15]])
    box = eds.speed_keys
    assert box.label == SPEED_KEYS
    box.value = "0,0.02; 0.4,0.05"
    (sent,) = [a.command for a in inbox.take()]
    assert sent.args[0].endswith("@0,0.02;0.4,0.05")
    walker = copy.deepcopy(engine)
    apply(walker, sent)
    np.testing.assert_allclose(walker.path.speed_keys, [[0.0, 0.02], [0.4, 0.05]])
    for bad, why in [("0.4,0.02;0.1,0.05", "strictly increasing"), ("0,fast", "s,v pairs"),
                     ("0,0.02;99,0.05", "must lie in")]:
        box.value = bad
        assert lines[-1].startswith("refused: path 'points:") and why in lines[-1], lines[-1]
        assert box.value == "0,0.02; 0.4,0.05" and inbox.take() == []


def test_the_period_and_duty_boxes_show_a_new_gait_s_timing_and_send_nothing(studio):
    panels, eds, now, inbox = studio.panels, studio.editors, studio.now, studio.inbox
    inbox.take()
    now.gait, now.timing = "trot", (1.25, 0.6)
    eds.refresh()
    assert (panels.period.value, panels.duty.value) == (1.25, 0.6) and inbox.take() == []
    panels.period.value = 1.5                                         # typed after it: sent as before
    assert [a.command.args for a in inbox.take()] == [(1.5,)]
    eds.refresh()                                                     # not yet taken: the box keeps it
    assert panels.period.value == 1.5
    now.timing = (1.5, 0.6)                                           # taken
    eds.refresh()
    now.gait, now.timing = "walk", (2.5, 0.75)                        # walk clicked: its own timing again
    eds.refresh()
    assert (panels.period.value, panels.duty.value) == (2.5, 0.75) and inbox.take() == []
