"""The engine computes frames in blocks (Engine's block_frames ahead, one compiled IK call per
block): the frames must not depend on the block size, also across live commands that land inside a
block (the block's leg plans are undone from the command's frame on)."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.locomotion.engine import BLOCK_FRAMES, Engine
from poda_hw.locomotion.footholds import Swinging

#: (figure, engine keywords, command at frame: (frame, keywords) or None)
CASES = [
    ("servo_quadruped", dict(path="circle:1.0"), (130, dict(speed=0.05))),
    ("hexapod", dict(gait="tripod", period=0.5), (65, dict(gait="wave"))),
    # the PODA animal's bound (duty 0.6, 0.4 s; its body pitches ±6.6°): until its footholds took the
    # sections' level axes its front legs were solved past their reach, which grew a rounding difference
    # of 1e-16 to 0.15 rad by frame 240 (the trot stood in for it here); now ≤ 1e-14 through frame 260
    ("poda_quadruped", dict(gait="bound", path="circle:1.0"), None),
    ("insect14", dict(kinematic=True), (70, dict(period=1.2))),
]


def frames(name, kw, command, block, n=260):
    eng = Engine(load_figure(name), **kw, block_frames=block)
    out = []
    for k in range(n):
        if command is not None and k == command[0]:
            eng.command(**command[1])
        f = eng.step()
        out.append((f.q, f.feet_in_world, f.body_in_world, f.contact))
    return out, list(eng.events)


@pytest.mark.parametrize("name,kw,command", CASES, ids=[c[0] for c in CASES])
@pytest.mark.slow
def test_frames_do_not_depend_on_the_block_size(name, kw, command):
    assert BLOCK_FRAMES == 64
    (one, ev1), (many, ev64) = frames(name, kw, command, 1), frames(name, kw, command, BLOCK_FRAMES)
    for k, (a, b) in enumerate(zip(one, many)):
        for x, y, what in zip(a, b, ("q", "feet", "body", "contact")):
            assert np.allclose(x, y, rtol=0, atol=1e-9), f"frame {k}: {what} differs by {np.abs(x - y).max()}"
    assert [(e.kind, e.index, e.leg) for e in ev1] == [(e.kind, e.index, e.leg) for e in ev64]



@pytest.mark.parametrize("name", ["poda_quadruped", "insect14"])
@pytest.mark.slow
def test_after_construction_the_schedule_still_answers_for_the_past(name):
    """The engine starts mid-stride (its legs' last lift-offs and touchdowns lie before frame 0); the
    cached cycle windows must then still give eq. 9's support for every earlier time."""
    eng = Engine(load_figure(name))
    from poda_hw.locomotion.schedule import Schedule
    t = -np.arange(1, 401) * eng.dt
    got = eng.schedule.support_block(t)
    want = np.array([Schedule(eng.gait).in_support(x) for x in t])      # a fresh schedule per time
    assert np.array_equal(got, want)


@pytest.mark.parametrize("name,kw", [("hexapod", dict(gait="tripod", period=0.5)), ("insect14", {}),
                                     ("servo_quadruped", dict(gait="trot", period=0.73))])
def test_each_transfer_is_planned_from_its_lift_off_to_the_frame_the_foot_lands(name, kw):
    eng = Engine(load_figure(name), **kw, block_frames=1)
    contact, plans = [], {}
    for k in range(300):
        f = eng.step()
        contact.append(f.contact)
        for i, state in enumerate(eng.footholds.states):
            if k and contact[-2][i] and not f.contact[i]:
                assert isinstance(state, Swinging)
                plans[(i, k)] = (state.k_lift, state.k_touch)
    contact = np.array(contact)
    checked = 0
    for (i, k), (k_lift, k_touch) in plans.items():
        landed = np.flatnonzero(contact[k:, i])
        if len(landed):
            assert (k_lift, k_touch) == (k, k + landed[0]), f"leg {i} lifting at frame {k}"
            checked += 1
    assert checked >= 10


def test_what_a_caller_does_to_a_frame_does_not_reach_the_engine():
    a, b = Engine(load_figure("poda_quadruped")), Engine(load_figure("poda_quadruped"))
    for _ in range(200):
        fa, fb = a.step(), b.step()
        np.testing.assert_array_equal(fa.q, fb.q)
        np.testing.assert_array_equal(fa.feet_in_world, fb.feet_in_world)
        for name in ("q", "body_in_world", "feet_in_world", "contact", "residual_m"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(fa, name)[...] = 0          # e.g. a consumer clamping in place
        with pytest.raises(ValueError, match="read-only"):
            a.q[:] = 0.0


@pytest.mark.parametrize("kinematic", [True, False], ids=["kinematic", "dynamics"])
def test_a_live_path_change_is_walked_from_where_the_body_is(kinematic):
    from poda_hw.bridge.recording import Recorder, support_slip_m
    fig = load_figure("servo_quadruped")
    eng = Engine(fig, gait="trot", path="straight:5", kinematic=kinematic)
    rec = Recorder(fig.joint_names, fig.leg_names, eng.rate_hz)
    for k in range(700):
        if k == 230:                                   # inside a block
            eng.command(path="circle:0.5")
        rec.add(eng.step())
    a = rec.arrays()
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-4       # planted feet stay planted
    body = a["body"]
    step = np.linalg.norm(np.diff(body[:, :2, 3], axis=0), axis=1)
    assert step[225:240].max() <= 1.05 * step[200:225].max()           # no jump where the path changes
    yaw = np.unwrap(np.arctan2(body[:, 1, 0], body[:, 0, 0]))
    assert abs(yaw[229]) < 0.01                                         # straight until then
    travelled = step[230:].sum()
    assert yaw[-1] - yaw[230] == pytest.approx(travelled / 0.5, rel=0.05)   # then the radius-0.5 circle, leftwards


def test_a_path_change_out_of_reach_is_refused_and_changes_nothing():
    from poda_hw.errors import UnreachableError
    fig = load_figure("servo_quadruped")
    a, b = Engine(fig, gait="trot", kinematic=True), Engine(fig, gait="trot", kinematic=True)
    for k in range(150):
        if k == 100:
            with pytest.raises(UnreachableError):
                a.command(path="circle:0.02")             # the outer legs would need a far longer stroke
        np.testing.assert_array_equal(a.step().q, b.step().q)


def test_a_refused_speed_keeps_the_walk_plan_and_the_frames():
    from poda_hw.errors import UnreachableError
    fig = load_figure("servo_quadruped")
    a, b = Engine(fig, gait="trot"), Engine(fig, gait="trot")
    for k in range(150):
        if k == 100:
            plan = a.plan
            with pytest.raises(UnreachableError, match="stroke"):
                a.command(speed=20 * a.gait.speed_mps)     # the stroke follows the speed (eq. 7): out of reach
            assert a.plan is plan and a.stroke_m == b.stroke_m
        np.testing.assert_array_equal(a.step().q, b.step().q)


#: commands the steady plan's check passes and the walk-through refuses (issue 18: a faster check keeps
#: refusing them): (figure, keywords, frame, message). The PODA animal's longer period fails only in the
#: body's cross-fade to the new bounce, over 8 s into the change: the walk-through must reach that far
#: (0.6 mm since its forelegs' reference stands 30 mm behind the shoulder, 2.x mm at 55 mm).
WALKED_REFUSALS = [
    ("servo_quadruped", dict(speed=0.0747), r"leg rear_right: 0\.\d mm out of reach 1\.63 s into the change"),
    ("servo_quadruped", dict(turn_rate_dps=20.0), r"leg front_right: 0\.\d mm out of reach 2\.27 s into the change"),
    ("poda_quadruped", dict(period=1.6), r"leg front_left: 0\.\d mm out of reach 8\.69 s into the change"),
]


@pytest.mark.parametrize("name,command,message", WALKED_REFUSALS,
                         ids=[f"{c[0]}-{next(iter(c[1]))}" for c in WALKED_REFUSALS])
def test_a_command_the_walk_through_refuses_is_refused_with_its_message_and_changes_nothing(name, command, message):
    from poda_hw.errors import UnreachableError
    fig = load_figure(name)
    a, b = Engine(fig), Engine(fig)
    for _ in range(70):
        a.step(), b.step()
    plan = a.plan
    with pytest.raises(UnreachableError, match=message + ".*the feet planted for the walk so far cannot follow it"):
        a.command(**command)
    assert a.plan is plan
    for _ in range(80):
        np.testing.assert_array_equal(a.step().q, b.step().q)


#: (figure, commands: (frame, keywords)): the second lands inside the first's kept walk-through
KEPT = [("poda_quadruped", [(70, dict(turn_rate_dps=8.0)), (110, dict(speed=0.29))]),
        ("servo_quadruped", [(40, dict(speed=0.05)), (100, dict(period=2.2))])]


@pytest.mark.parametrize("name,commands", KEPT, ids=[c[0] for c in KEPT])
@pytest.mark.slow
def test_the_walk_through_a_command_keeps_equals_the_frames_computed_again(name, commands):
    """A command's walk-through (Engine.command's check of the change) is kept and handed out; the
    same frames computed afresh (every block the walk-through left dropped, the legs' plans undone)
    are equal, also when a second command lands inside the first's kept frames."""
    fig = load_figure(name)
    kept, fresh = Engine(fig), Engine(fig)
    for k in range(260):
        for at, kw in commands:
            if k == at:
                kept.command(**kw)
                fresh.command(**kw)
                fresh._rewind_block()
        a, b = kept.step(), fresh.step()
        for x, y, what in ((a.q, b.q, "q"), (a.feet_in_world, b.feet_in_world, "feet"),
                           (a.contact, b.contact, "contact")):
            assert np.allclose(x, y, rtol=0, atol=1e-12), f"frame {k}: {what} differs by {np.abs(x - y).max()}"
    assert (kept.turn_rate_dps, kept.gait.speed_mps, kept.gait.period_s) == (fresh.turn_rate_dps, fresh.gait.speed_mps,
                                                                          fresh.gait.period_s)
