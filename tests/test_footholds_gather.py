"""What a block's lift-offs and touchdowns gather at once (poda_hw.locomotion.footholds): the body poses and
the carried sections at any frames equal the frame-by-frame look-ups, and the pose between two frames is
the geodesic's (Rodrigues' formula): its ends, and halfway a turn and a translation halved."""

import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.limb.kinematics import pose
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.footholds import pose_between


@pytest.fixture(scope="module")
def turning():
    """The PODA animal on a circle (its rear section bent on the spine), a block and a bit walked."""
    e = Engine(load_figure("poda_quadruped"), path="circle:2.0")
    for _ in range(80):
        e.step()
    return e


def test_poses_and_sections_at_any_frames_equal_the_frame_by_frame_ones(turning):
    ks = np.random.default_rng(5).integers(-40, 400, 60)
    np.testing.assert_array_equal(turning.body.poses_at(ks), np.array([turning.body.pose(int(k)) for k in ks]))
    bend = turning.bend
    for section in ("rear", turning.figure.root.name):
        got = bend.offsets_at(ks[ks >= 0], section)
        np.testing.assert_array_equal(got, np.array([bend.offset(int(k), section) for k in ks[ks >= 0]]))
    assert np.ptp(bend.offsets_at(np.arange(80, 200), "rear")[:, 0, 1]) > 0.0       # bent, and the bend moves


def _as_lists(T):
    return np.asarray(T, dtype=float).tolist()


def test_pose_between_runs_along_the_geodesic_from_one_pose_to_the_other():
    A = pose([0.1, -0.2, 0.3], [0.2, -0.1, 0.4])
    turn = pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.6])                   # 0.6 rad about z, in the world
    B = turn @ A
    B[:3, 3] = [0.5, 0.2, 0.1]
    assert pose_between(_as_lists(A), _as_lists(B), 0.0) == _as_lists(A)
    np.testing.assert_allclose(pose_between(_as_lists(A), _as_lists(B), 1.0), B, atol=1e-12)
    half = np.array(pose_between(_as_lists(A), _as_lists(B), 0.5))
    np.testing.assert_allclose(half[:3, 3], [0.3, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(half[:3, :3], pose([0, 0, 0], [0, 0, 0.3])[:3, :3] @ A[:3, :3], atol=1e-12)
    np.testing.assert_allclose(half[3], [0.0, 0.0, 0.0, 1.0])
    R = half[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-12)
