"""Closed-loop steering (poda_hw.sim.steering): the engine re-anchored to the path as a measured pose
sees it. In process, without MuJoCo: the "measured" pose is the engine's own shown pose carried by a
fixed misplacement D (the figure standing 50 mm to the left and turned 5° from where the engine
thinks), so open loop it stays off the path and closed loop it must come onto it."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.locomotion.body import planar_pose
from poda_hw.locomotion.engine import Engine
from poda_hw.sim.steering import PoseSteering, moved_path, nearest_progress

#: the figure's misplacement against the engine's world: 50 mm to the left, turned 5° left
D = planar_pose(0.0, 0.05, 0.0, math.radians(5.0))
SECONDS = 6.0


@pytest.fixture(scope="module")
def engine() -> Engine:
    return Engine(load_figure("servo_quadruped"), gait="trot", path="straight:3")


def walk(engine: Engine, closed: bool, misplaced: np.ndarray = D, schedule=None):
    """(measured poses (n, 4, 4), joint angles (n, N), the steering or None) over SECONDS, the figure
    `misplaced` against the engine's world."""
    eng = copy.deepcopy(engine)
    steer = PoseSteering(eng, schedule=schedule) if closed else None
    poses, qs = [], []
    for f in eng.run(SECONDS):
        measured = misplaced @ f.body_in_world
        poses.append(measured)
        qs.append(f.q.copy())
        if steer is not None:
            steer.observe(f, measured)
    return np.array(poses), np.array(qs), steer


@pytest.mark.slow        # two 6 s walks of the engine: ~5 s
def test_closed_loop_brings_a_misplaced_figure_onto_the_path_smoothly(engine):
    open_p, open_q, _ = walk(engine, closed=False)
    closed_p, closed_q, steer = walk(engine, closed=True)
    assert steer is not None and steer.commands >= 4 and steer.refused == 0
    last = int(engine.gait.period_s * engine.rate_hz)           # the last gait period
    yaw = lambda P: np.degrees(np.arctan2(P[:, 1, 0], P[:, 0, 0]))  # noqa: E731
    # open loop: still 50 mm left of the straight path (y = 0), 5° off; closed: on it
    assert np.all(np.abs(open_p[-last:, 1, 3]) > 0.03) and np.all(np.abs(yaw(open_p[-last:])) > 4.0)
    assert np.max(np.abs(closed_p[-last:, 1, 3])) < 0.01
    assert abs(np.mean(yaw(closed_p[-last:]))) < 1.0
    # the re-anchors take effect smoothly: no joint's change per frame jumps (its second difference, where
    # a step in the angles would show) more than open loop does, +15 % for the correction's own motion
    jerk = lambda q: np.abs(np.diff(q, 2, axis=0)).max()  # noqa: E731
    assert jerk(closed_q) <= 1.15 * jerk(open_q)


@pytest.mark.slow        # three 6 s walks of the engine: ~7 s
def test_on_schedule_a_figure_behind_catches_up_gradually(engine):
    behind = planar_pose(-0.03, 0.0, 0.0, 0.0)                  # 30 mm behind the engine's body
    planned = copy.deepcopy(engine)
    plan = np.array([f.body_in_world[0, 3] for f in planned.run(SECONDS)])   # straight along x
    ref = copy.deepcopy(engine)                                 # its body's progress: the schedule
    late, _, _ = walk(engine, closed=True, misplaced=behind)
    kept, _, steer = walk(engine, closed=True, misplaced=behind,
                          schedule=lambda k: float(ref.body.progress(k, 1)[0]))
    assert steer is not None and steer.refused == 0
    last = int(engine.gait.period_s * engine.rate_hz)
    assert np.all(plan[-last:] - late[-last:, 0, 3] > 0.025)         # re-anchored only: still 30 mm late
    assert np.all(np.abs(plan[-last:] - kept[-last:, 0, 3]) < 0.008)  # on schedule: caught up
    # gradually: at most CATCH_UP_OF_SPEED (10 %) of the speed faster, so still late after a second
    one_s = int(engine.rate_hz)
    assert plan[one_s] - kept[one_s, 0, 3] > 0.03 - 0.15 * engine.gait.speed_mps * 1.0 - 0.005


def test_reanchors_reach_the_engine_once_a_gait_period_at_the_same_phase(engine):
    eng = copy.deepcopy(engine)
    at: list[int] = []
    command = eng.command

    def logged(**kwargs):
        at.append(eng.index)
        command(**kwargs)
    eng.command = logged
    steer = PoseSteering(eng)
    for f in eng.run(4.0):
        steer.observe(f, D @ f.body_in_world)
    period = int(round(eng.gait.period_s * eng.rate_hz))
    assert steer.commands == len(at) >= 3 and steer.refused == 0
    assert set(np.diff(at).tolist()) == {period}                 # a period apart: the same phase each time
    assert at[0] == period                                       # once the first window is seen


def test_a_reanchor_to_where_the_body_already_is_changes_no_frame(engine):
    a, b = copy.deepcopy(engine), copy.deepcopy(engine)
    for _ in a.run(1.3):
        pass
    for _ in b.run(1.3):
        pass
    b.command(path=b.path, path_progress_m=b.body.progress_m(b.index))
    for fa, fb in zip(a.run(2.0), b.run(2.0), strict=True):
        np.testing.assert_allclose(fb.q, fa.q, atol=1e-9)
        np.testing.assert_allclose(fb.body_in_world, fa.body_in_world, atol=1e-9)


@pytest.mark.parametrize("kwargs", [{"path_progress_m": 0.5}, {"path": "straight:3", "path_progress_m": math.nan}])
def test_a_bad_reanchor_is_refused_and_changes_nothing(engine, kwargs):
    a, b = copy.deepcopy(engine), copy.deepcopy(engine)
    with pytest.raises(PodaError, match="path_progress_m"):
        b.command(**kwargs)
    for fa, fb in zip(a.run(0.5), b.run(0.5), strict=True):
        np.testing.assert_array_equal(fb.q, fa.q)


def test_moved_path_is_the_same_curve_turned_and_shifted(engine):
    path = engine.path
    pivot, shift = np.array([0.4, -0.1]), np.array([0.02, 0.03])
    moved = moved_path(path, math.radians(30.0), pivot, shift)
    assert moved.length_m == pytest.approx(path.length_m, rel=1e-9)
    s = np.array([0.0, 0.7, 1.9])
    c, si = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    want = (path.position(s) - pivot) @ np.array([[c, -si], [si, c]]).T + pivot + shift
    np.testing.assert_allclose(moved.position(s), want, atol=1e-12)
    assert nearest_progress(moved, moved.position(1.234) + [0.0, 0.0], 1.1) == pytest.approx(1.234, abs=1e-3)
