"""Figure edits a walking engine takes live (the live `figure` command, poda_hw/live/refigure.py; the
change path, poda_hw/locomotion/refit.py): a leg's step — its key leg positions with their centre
angles and gains — walked by each leg from its next lift-off (a transfer in flight keeps its step),
the frames then those of a fresh engine on the edited figure; new [dynamics] mass and forces from the
next frame, the motion continuous; new reference positions planning the footholds from each leg's
next lift-off; a refused edit leaves the frames exactly as they were; a performance with `figure`
commands re-runs to its recorded frames."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from poda_hw.bridge.recording import Recorder, load
from poda_hw.errors import PodaError
from poda_hw.live.commands import Command, apply
from poda_hw.live.inbox import Inbox
from poda_hw.live.performance import REPLAY_TOL, Performance, build_engine, check_rerun, engine_args
from poda_hw.live.performer import Performer
from poda_hw.live.refigure import loaded, not_live, refigure
from poda_hw.live.script import Cue, Script, run_script
from poda_hw.locomotion.engine import FADE_PERIODS, Engine
from tests.conftest import shipped_figure

RATE_HZ = 50.0
#: front_left's own step (its copies inherit it): higher, shorter, and the abduction's centre and
#: gain of its own at the apex
STEP = ('step = [{foot_m = [-0.028, 0.0, 0.0]}, {foot_m = [-0.015, 0.0, 0.03]}, '
        '{foot_m = [0.0, 0.004, 0.045], centers = [6.0, -35.0, 70.0], gains = [0.3, 0.1, 0.1]}, '
        '{foot_m = [0.015, 0.0, 0.03]}, {foot_m = [0.028, 0.0, 0.0]}]\n')
ANCHOR = "foot_radius_m = 0.012\n"


def with_step(text: str, step: str = STEP) -> str:
    """The figure text with `step` in front_left's [[chain]] (the first chain)."""
    assert text.count(ANCHOR) == 1
    return text.replace(ANCHOR, ANCHOR + step)


#: servo_quadruped's [dynamics] edited: a heavier body on weaker legs (the force cap of eq. 14 lower)
DYNAMICS = "\n[dynamics]\nmass_kg = 1.6\nmax_force_n = 1.2\n"


def moved_reference(text: str, ref: str = "[0.008, 0.030, -0.140]") -> str:
    """front_left's reference from its hip (its copies inherit it, mirrored) edited."""
    assert text.count("[0.0, 0.030, -0.140]") == 1
    return text.replace("[0.0, 0.030, -0.140]", ref)


@pytest.fixture(scope="module")
def walking():
    """servo_quadruped walking 2 s at 50 Hz (the edits are made on copies)."""
    engine = Engine(shipped_figure("servo_quadruped"), rate_hz=RATE_HZ)
    for _ in range(int(2 * RATE_HZ)):
        engine.step()
    return engine


def frames(engine: Engine, n: int) -> dict[str, np.ndarray]:
    fs = [engine.step() for _ in range(n)]
    return {"q": np.array([f.q for f in fs]), "feet": np.array([f.feet_in_world for f in fs]),
            "body": np.array([f.body_in_world for f in fs]), "contact": np.array([f.contact for f in fs])}


def boom(_frame) -> None:
    """A walk-through watcher that refuses (as the live frame source's servo-speed check does)."""
    raise PodaError("servo too fast")


def fresh_frames(text: str, k0: int, n: int) -> dict[str, np.ndarray]:
    """Frames k0 … k0 + n − 1 of a fresh engine on the figure `text`."""
    fresh = Engine(loaded(text, "quad.toml"), rate_hz=RATE_HZ)
    for _ in range(k0):
        fresh.step()
    return frames(fresh, n)


def assert_fresh_from(new: dict[str, np.ndarray], text: str, k0: int, done: int) -> None:
    """The frames `new` (from frame k0 on) from their `done`-th on are a fresh engine's on `text`."""
    n = len(new["q"])
    assert done < n - 10
    ref = fresh_frames(text, k0, n)
    for key in ("q", "feet", "body"):
        np.testing.assert_allclose(new[key][done:], ref[key][done:], atol=1e-9, rtol=0)


def assert_refused(source: Engine, edited: str, kw: dict, why: str) -> None:
    """`edited` refused on a copy of `source` (PodaError matching `why`), which then walks exactly as
    `source` would: its figure, steps, dynamics and legs the same, its next 40 frames array-equal."""
    engine, before = copy.deepcopy(source), copy.deepcopy(source)
    with pytest.raises(PodaError, match=why):
        refigure(engine, edited, **kw)
    assert engine.figure is source.figure and engine.plan.steps == source.plan.steps
    assert engine.dynamics == source.dynamics and engine.legs == source.legs
    a, b = frames(engine, 40), frames(before, 40)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_a_step_edit_is_walked_by_each_leg_from_its_next_lift_off(walking):
    engine, before = copy.deepcopy(walking), copy.deepcopy(walking)
    k0, text = engine.index, with_step(walking.figure.text)
    assert not_live(walking.figure.text, text) == []
    assert refigure(engine, text) is False                # no walk-through shown (no watch)
    assert engine.figure.text == text and engine.figure.chains is walking.figure.chains
    n = int(3 * engine.gait.period_s * RATE_HZ)
    new, old = frames(engine, n), frames(before, n)
    np.testing.assert_array_equal(new["body"], old["body"])                 # the body model is the same
    fig = engine.figure
    lift = []
    for i, leg in enumerate(fig.legs):
        up = np.flatnonzero(old["contact"][:-1, i] & ~old["contact"][1:, i]) + 1   # its lift-offs after k0
        j = int(up[0])
        lift.append(j)
        sl = fig.slices[leg.name]
        # until its next lift-off a leg walks as before (a transfer in flight keeps its step) ...
        np.testing.assert_array_equal(new["feet"][:j, i], old["feet"][:j, i])
        np.testing.assert_array_equal(new["q"][:j, sl], old["q"][:j, sl])
        # ... then its new step: higher (45 mm at the apex over the default's 28 mm)
        swing = slice(j, j + int(engine.gait.transfer_s * RATE_HZ))
        assert new["feet"][swing, i, 2].max() > old["feet"][swing, i, 2].max() + 0.01
    # once every leg has re-stepped and landed, the frames are a fresh engine's on the edited figure
    assert_fresh_from(new, text, k0, max(lift) + int(engine.gait.transfer_s * RATE_HZ) + 2)
    copy.deepcopy(engine).step()


def test_a_refused_edit_leaves_the_frames_exactly_as_they_were(walking):
    text = walking.figure.text
    high = with_step(text, STEP.replace("[0.0, 0.004, 0.045]", "[0.0, 0.004, 0.1]"))
    bad_gait = with_step(text).replace("period_s = 2.5", "period_s = 0.01", 1)
    limited = text.replace("limits_deg = [0, 150]", "limits_deg = [0, 140]", 1)

    cases = [(high, {}, r"leg front_left: the top of the step .* out of reach"),
             (with_step(text), {"watch": boom}, "servo too fast"),          # the walk-through refused
             (bad_gait, {}, r"gait period 0.01 s is under"),                 # the step taken, the gait not: both undone
             (limited, {}, r"figure: chain.front_left.joints changed; a walking engine takes only")]
    assert "period_s = 0.01" in bad_gait
    for edited, kw, why in cases:
        assert_refused(walking, edited, kw, why)


def test_a_leg_s_own_step_removed_is_refused_and_a_second_edit_is_taken(walking):
    engine = copy.deepcopy(walking)
    stepped = with_step(walking.figure.text)
    refigure(engine, stepped)
    engine.step()
    with pytest.raises(PodaError, match="chain front_left's step removed"):
        refigure(engine, walking.figure.text)
    lower = with_step(walking.figure.text, STEP.replace("0.045]", "0.035]"))
    apply(engine, Command.make("figure", lower))
    assert engine.plan.steps[0].height_m == pytest.approx(0.035, abs=1e-3)
    assert max(engine.step().residual_m.max() for _ in range(int(2 * engine.gait.period_s * RATE_HZ))) < 1e-4


def test_a_performance_with_figure_edits_reruns_to_its_recorded_frames(tmp_path):
    figure = shipped_figure("servo_quadruped")
    args = engine_args(rate_hz=RATE_HZ)
    rec = Recorder(figure.joint_names, figure.leg_names, RATE_HZ, figure.text,
                   {"figure": str(figure.source), "engine": args})
    stepped = with_step(figure.text)
    cues = [Cue(30, Command.make("figure", stepped)), Cue(70, Command.make("figure", stepped + DYNAMICS)),
            Cue(110, Command.make("figure", moved_reference(stepped + DYNAMICS)))]
    engine = build_engine(figure, args)
    for f in run_script(engine, Script(cues), 260, lambda k, c: rec.add_command(k, "test", c.command.to_json())):
        rec.add(f)
    assert engine.plan.steps[0].height_m == pytest.approx(0.045, abs=1e-3) and engine.dynamics.max_force_n == 1.2
    assert engine.legs[0].reference_in_parent[0] == pytest.approx(0.098)        # every edit taken
    rec.save(tmp_path / "p.npz", overwrite=True)
    rec.close()
    saved = load(tmp_path / "p.npz")
    _, dq = check_rerun(saved, Performance.of(saved, "p.npz"), "p.npz")
    assert dq <= REPLAY_TOL


def test_new_dynamics_are_walked_from_the_next_frame_continuously(walking):
    engine, before = copy.deepcopy(walking), copy.deepcopy(walking)
    k0, text = engine.index, walking.figure.text + DYNAMICS
    assert "[dynamics]" not in walking.figure.text and not_live(walking.figure.text, text) == []
    refigure(engine, text)
    assert engine.dynamics.max_force_n == 1.2 and engine.body.f_max.tolist() == [1.2] * 4
    n = int(5 * engine.gait.period_s * RATE_HZ)
    new, old = frames(engine, n), frames(before, n)
    p, p0 = new["body"][:, :3, 3], old["body"][:, :3, 3]
    np.testing.assert_array_equal(p[0], p0[0])                  # the state at the next frame kept ...
    assert 2e-4 < np.abs(p - p0).max() < 5e-3                   # ... the motion after it the new model's
    accel = np.abs(np.diff(p[:, :2], 2, axis=0)).max() * RATE_HZ ** 2
    assert accel <= np.abs(np.diff(p0[:, :2], 2, axis=0)).max() * RATE_HZ ** 2   # no jolt: within the old's
    # a fresh engine on the edited figure: the same walk, its body a constant few µm along the path
    # apart — eq. 14–15 track the path's velocity at the body's own progress, so the progress the old
    # forces made before the edit is kept
    ref = fresh_frames(text, k0, n)
    gap = np.linalg.norm(p - ref["body"][:, :3, 3], axis=1)[n // 2:]
    assert gap.max() < 2e-5 and np.ptp(gap) < 1e-7
    copy.deepcopy(engine).step()


def test_a_new_vertical_force_re_times_the_gait_walked_by_eq_13(walking):
    engine = copy.deepcopy(walking)
    g0 = engine.gait
    refigure(engine, walking.figure.text + "\n[dynamics]\nvertical_force_n = 3.0\n")
    g = engine.gait
    m_s, share_g = 0.85, 9.81 / 4                    # the body section's mass, a leg's share of g (4 legs on it)
    assert g.support_s == pytest.approx(g0.support_s)
    assert g.transfer_s == pytest.approx((3.0 / m_s - share_g) / share_g * g.support_s)      # eq. 13
    assert g.transfer_s != pytest.approx(g0.transfer_s, abs=1e-3)
    fs = [engine.step() for _ in range(int((engine.changed_until_s - engine.index * engine.dt + g.period_s) * RATE_HZ))]
    assert max(f.residual_m.max() for f in fs) < 1e-4
    copy.deepcopy(engine).step()


def test_a_new_gravity_cross_fades_the_bounce_to_the_same_rhythm_s(walking):
    engine, before = copy.deepcopy(walking), copy.deepcopy(walking)
    k0, text = engine.index, walking.figure.text + "\n[dynamics]\ngravity_mps2 = 3.7\n"
    refigure(engine, text)
    P = engine.gait.period_s
    n = int((FADE_PERIODS + 2) * P * RATE_HZ)
    new, old = frames(engine, n), frames(before, n)
    z, z0 = new["body"][:, 2, 3], old["body"][:, 2, 3]
    assert z[0] == z0[0]
    assert np.abs(np.diff(z, 2)).max() <= 1.5 * np.abs(np.diff(z0, 2)).max()        # no jolt in the fade
    faded = int(FADE_PERIODS * P * RATE_HZ) + 1
    bounce = lambda h: np.ptp(h[faded:] - h[faded:].mean())  # noqa: E731
    assert bounce(z) == pytest.approx(bounce(z0) * 3.7 / 9.81, rel=0.05)        # eq. 12: ∝ g
    ref = fresh_frames(text, k0, n)
    np.testing.assert_allclose(z[faded:], ref["body"][faded:, 2, 3], atol=1e-9)  # then a fresh engine's bounce
    copy.deepcopy(engine).step()


def test_dynamics_a_walking_engine_cannot_take_are_refused_as_they_were(walking):
    text = walking.figure.text

    stopping = copy.deepcopy(walking)
    stopping.stop()
    stopping.step()
    pacing = copy.deepcopy(walking)
    apply(pacing, Command.make("gait", "pace"))
    cases = [(pacing, text + "\n[dynamics]\ngravity_mps2 = 3.7\n", {}, r"a new gravity is taken only while walking"),
             (walking, text + "\n[dynamics]\nvertical_force_n = 1.0\n", {}, r"vertical-force 1 N cannot lift the body"),
             (walking, text + DYNAMICS, {"watch": boom}, "servo too fast"),
             (walking, (text + DYNAMICS).replace("period_s = 2.5", "period_s = 0.01", 1), {}, "under 4 frames"),
             (stopping, text + DYNAMICS, {}, "not taken while the figure is stopping or starting")]
    for source, edited, kw, why in cases:
        assert_refused(source, edited, kw, why)


def test_new_reference_positions_plan_the_footholds_from_each_leg_s_next_lift_off(walking):
    engine, before = copy.deepcopy(walking), copy.deepcopy(walking)
    k0, text = engine.index, moved_reference(walking.figure.text)
    assert not_live(walking.figure.text, text) == []
    refigure(engine, text)
    assert engine.legs[0].reference_in_parent[0] == pytest.approx(walking.legs[0].reference_in_parent[0] + 0.008)
    assert walking.legs[0].reference_in_parent[0] == pytest.approx(0.09)        # the shared chain untouched
    n = int(3 * engine.gait.period_s * RATE_HZ)
    new, old = frames(engine, n), frames(before, n)
    np.testing.assert_array_equal(new["body"], old["body"])
    landed = []
    for i in range(len(engine.legs)):
        up = int(np.flatnonzero(old["contact"][:-1, i] & ~old["contact"][1:, i])[0]) + 1
        down = up + int(np.flatnonzero(old["contact"][up:, i])[0])
        landed.append(down)
        np.testing.assert_array_equal(new["feet"][:up, i], old["feet"][:up, i])   # planted where it was (eq. 10)
        # its next foothold 8 mm further forward in the body's frame (eq. 11: the reference carried)
        R = old["body"][down, :3, :3]
        ahead = R.T @ (new["feet"][down, i] - old["feet"][down, i])
        np.testing.assert_allclose(ahead, [0.008, 0.0, 0.0], atol=1e-6)
    assert_fresh_from(new, text, k0, max(landed) + 2)
    c = copy.deepcopy(engine)              # a snapshot shares the new figure (no stale one copied)
    assert c.figure is engine.figure and c.bend.figure is engine.figure and c.aim.figure is engine.figure
    c.step()


def test_reference_positions_a_walking_engine_cannot_take_are_refused_as_they_were(walking):
    text = walking.figure.text

    pacing = copy.deepcopy(walking)
    apply(pacing, Command.make("gait", "pace"))
    assert any(g for _, g in pacing.sway.gains)                   # servo_quadruped sways in a pace
    cases = [(walking, moved_reference(text, "[0.0, 0.030, -0.130]"), {},
              r"chain.front_left.reference_from_hip_m's height changed"),
             (walking, moved_reference(text), {"watch": boom}, "servo too fast"),
             (walking, moved_reference(text).replace("period_s = 2.5", "period_s = 0.01", 1), {}, "under 4 frames"),
             (pacing, moved_reference(text), {}, "not taken while the body sways over its feet")]
    for source, edited, kw, why in cases:
        assert_refused(source, edited, kw, why)


def test_an_edit_of_several_changes_shows_its_watcher_one_walk_through(walking):
    """The frame source's checks ride on the last change's walk-through (the frames the engine will
    send, every change made), not on each: a step, a reference and the dynamics edited at once show
    the watcher frames k, k + 1, … once, in order, and the engine hands out those very frames."""
    engine = copy.deepcopy(walking)
    seen: list = []
    text = moved_reference(with_step(walking.figure.text)) + DYNAMICS
    assert refigure(engine, text, watch=seen.append, watch_s=1.0) is True
    k = walking.index
    assert [f.index for f in seen] == list(range(k, k + len(seen))) and len(seen) >= RATE_HZ
    for f in seen[:40]:
        g = engine.step()
        np.testing.assert_array_equal(g.q, f.q)
    # the performer (no rig: nothing of its own to refuse) takes it and records nothing refused
    lines: list[str] = []
    inbox = Inbox()
    performer = Performer(copy.deepcopy(walking), inbox, frames=60, say=lines.append)
    frames_out = iter(performer)
    next(frames_out)
    inbox.put(Command.make("figure", text), "studio")
    list(frames_out)
    assert performer.applied == 1 and lines == []
