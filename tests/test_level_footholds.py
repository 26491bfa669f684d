"""The footholds and transfers of a pitching body (poda_hw.locomotion.footholds): the PODA animal's bound,
whose front section pitches ±6.6° with its bounce (eq. 12–13), walked by the engine (no physics)."""

import math

import numpy as np
import pytest

from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.footholds import level
from poda_hw.locomotion.plan import UNREACHABLE_M
from tests.conftest import shipped_figure


@pytest.fixture(scope="module")
def bound():
    """The shipped bound straight for two periods (0.8 s: every leg lifts twice): the engine, its frames."""
    eng = Engine(shipped_figure("poda_quadruped"), gait="bound", path="straight:3")
    return eng, list(eng.run(0.8))


def _hip_w(fig, frame, leg):
    T = frame.body_in_world @ fig.section_poses(frame.q)[leg.parent] @ leg.base
    return T[:3, 3], T


def test_level_is_the_heading_rotation_of_a_tilted_pose():
    T = np.eye(4)
    c, s = math.cos(0.7), math.sin(0.7)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    cp, sp = math.cos(0.3), math.sin(0.3)
    T[:3, :3] = Rz @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])      # heading 0.7, pitched 0.3
    np.testing.assert_allclose(level(T), Rz[:2, :2], atol=1e-15)
    np.testing.assert_allclose(level(np.stack([T, np.eye(4)])), np.stack([Rz[:2, :2], np.eye(2)]), atol=1e-15)


def test_a_foothold_is_the_reference_about_the_hip_whatever_the_section_s_pitch(bound):
    eng, frames = bound
    fig = eng.figure
    checked = 0
    for i, leg in enumerate(eng.legs):
        d_ref = leg.reference_in_parent[:2] - leg.base[:2, 3]
        for k in range(1, len(frames) - 1):
            cyc = eng.schedule.cycle_at(i, frames[k].t)
            if not frames[k].contact[i] or abs(frames[k].t - cyc.t_mid) > 1e-9:
                continue                                              # the leg's mid-stance frames
            hip, T = _hip_w(fig, frames[k], leg)
            pitch = math.degrees(math.asin(-T[2, 0]))
            d = level(T).T @ (frames[k].feet_in_world[i, :2] - hip[:2])
            np.testing.assert_allclose(d, d_ref, atol=1e-6)
            checked += abs(pitch) > 5                                 # pitched at mid-stance (the bounce)
    assert checked >= 2


def test_a_lifting_foot_starts_its_transfer_where_it_stood_and_every_frame_is_in_reach(bound):
    eng, frames = bound
    lifts = 0
    for k in range(1, len(frames)):
        for i in np.flatnonzero(frames[k - 1].contact & ~frames[k].contact):    # frame k: φ = 0
            before, first = frames[k - 1].feet_in_world[i], frames[k].feet_in_world[i]
            assert np.linalg.norm(first - before) < 1e-6                 # where it stood (it jumped 18–23 mm)
            lifts += 1
    assert lifts >= 6
    worst = max(float(f.residual_m.max()) for f in frames)
    assert worst <= UNREACHABLE_M                                     # 34 frames, 74 mm out before
