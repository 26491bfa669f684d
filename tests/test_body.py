"""Body models in blocks: `poses(k0, n)` and `progress(k0, n)` against the per-frame answers, rewind,
forget, both kernel back ends, and the kinematic body on its path."""

import numpy as np
import pytest

from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.figure.model import Dynamics
from poda_hw.locomotion.body import FrameStore, KinematicBody
from poda_hw.locomotion.dynamics import DynamicBody
from poda_hw.locomotion.gait import named_gait
from poda_hw.locomotion.path import parse_path
from poda_hw.locomotion.schedule import Schedule

DT = 0.01
QUAD_NAMES = ["lf", "rf", "lh", "rh"]
QUAD = np.array([[0.1, 0.05, 0], [0.1, -0.05, 0], [-0.1, 0.05, 0], [-0.1, -0.05, 0]])
PATHS = ["circle:1.0", "straight:1.0", "configs/paths/slalom.toml"]


def _rear(x=-0.3):
    T = np.eye(4)
    T[0, 3] = x
    return T


def dynamic(path="circle:1.0", gait="walk", speed=0.2, legs=QUAD, names=QUAD_NAMES, backend=None):
    g = named_gait(gait, legs, names, speed_mps=speed, stroke_m=0.08)
    sections = np.array([0 if x > 0 else 1 for x in legs[:, 0]])
    return DynamicBody(parse_path(path, speed).with_backend(backend), Schedule(g, backend=backend), DT, 0.2,
                       Dynamics(), sections, [3.0, 2.0], [np.eye(4), _rear()], backend=backend)


def kinematic(path="circle:1.0", speed=0.2, backend=None):
    return KinematicBody(parse_path(path, speed).with_backend(backend), DT, 0.2, backend=backend)


def insect():
    xs = np.linspace(0.3, -0.3, 7)
    hips = np.array([[x, 0.05, 0] for x in xs] + [[x, -0.05, 0] for x in xs])
    names = [f"l{i}" for i in range(7)] + [f"r{i}" for i in range(7)]
    return dynamic("circle:1.0", "wave", 0.05, hips, names)


def blocks(body, k0, k1, size):
    return np.concatenate([body.poses(k, min(size, k1 - k)) for k in range(k0, k1, size)])


@pytest.mark.parametrize("make", [dynamic, kinematic])
@pytest.mark.parametrize("path", PATHS)
def test_blocks_equal_frames_in_any_order(make, path):
    one = make(path)
    frames = np.stack([one.pose(k) for k in range(-20, 700)])
    progress = np.array([one.progress_m(k) for k in range(-20, 700)])
    other = make(path)
    other.pose(450)                                             # far ahead first, then blocks of 37
    np.testing.assert_allclose(blocks(other, -20, 700, 37), frames, rtol=0, atol=1e-12)
    np.testing.assert_allclose(other.progress(-20, 720), progress, rtol=0, atol=1e-12)
    moving = progress[1:] < (np.inf if one.path.closed else one.path.length_m - 0.01)   # the end: at rest
    assert np.all(progress[:20] == 0) and np.all(np.diff(progress)[moving] >= -1e-12)
    if path.startswith("straight"):
        assert progress[-1] == pytest.approx(1.0, abs=1e-3)        # stopped at the end


def test_insect_blocks_equal_frames():
    one, other = insect(), insect()
    frames = np.stack([one.pose(k) for k in range(-5, 400)])
    np.testing.assert_allclose(blocks(other, -5, 400, 64), frames, rtol=0, atol=1e-12)


@pytest.mark.parametrize("make", [dynamic, kinematic])
def test_prefetched_poses_equal_the_frames_one_at_a_time(make):
    """`prefetch` (the footholds' start computes the poses before frame 0 at once) stores what `pose`
    computes frame by frame, in any order, repeats and frames ≥ 0 among them."""
    one, other = make(), make()
    ks = [-3, -250, 5, -3, -1, -120, 0]
    other.prefetch(ks)
    np.testing.assert_allclose(np.stack([other.pose(k) for k in ks]), np.stack([one.pose(k) for k in ks]),
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("make", [dynamic, kinematic])
def test_poses_is_a_fresh_array(make):
    body = make()
    P = body.poses(10, 5)
    P[:] = 0.0
    assert body.pose(12)[3, 3] == 1.0 and body.poses(10, 5)[2, 3, 3] == 1.0


@pytest.mark.parametrize("make", [dynamic, kinematic])
def test_rewind_without_a_change_recomputes_the_same(make):
    ref = make()
    expect = blocks(ref, 0, 500, 64)
    body = make()
    body.poses(0, 500)
    held = body.pose(300)
    held_copy = held.copy()
    body.rewind(150)
    np.testing.assert_array_equal(held, held_copy)              # views handed out keep their values
    np.testing.assert_allclose(blocks(body, 0, 500, 50), expect, rtol=0, atol=1e-12)


@pytest.mark.parametrize("make", [dynamic, kinematic])
def test_rewind_before_what_was_forgotten_starts_at_the_first_frame_kept(make):
    ref = make()
    expect = ref.poses(0, 3000)
    body = make()
    body.poses(0, 3000)
    body.forget_before(2000)
    body.rewind(100)
    np.testing.assert_allclose(body.poses(2500, 500), expect[2500:], rtol=0, atol=1e-12)


def test_rewind_after_a_speed_change_takes_the_new_path_from_there():
    body = kinematic("straight:3", 0.2)
    before = body.poses(0, 200)
    body.path = body.path.with_speed(0.4)
    body.rewind(100)
    after = body.poses(0, 200)
    np.testing.assert_array_equal(after[:101], before[:101])
    step = np.diff(after[:, 0, 3])
    assert step[150] == pytest.approx(0.4 * DT, rel=1e-9) and step[50] == pytest.approx(0.2 * DT, rel=1e-9)


@pytest.mark.parametrize("make", [dynamic, kinematic])
def test_forget_before_keeps_memory_flat_and_later_frames_exact(make):
    ref = make("circle:0.5")
    body = make("circle:0.5")
    sizes = []
    for k0 in range(0, 6000, 64):
        np.testing.assert_array_equal(body.poses(k0, 64), ref.poses(k0, 64))
        body.forget_before(k0 - 300)
        sizes.append(body._poses.n)
    assert max(sizes[20:]) <= 1000


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("make", [dynamic, kinematic])
@pytest.mark.parametrize("path", ["circle:1.0", "configs/paths/slalom.toml"])
def test_numpy_and_numba_back_ends_agree(make, path):
    fast, slow = make(path, backend="numba"), make(path, backend="numpy")
    assert (fast.kernels.name, fast.path.kernels.name, slow.kernels.name, slow.path.kernels.name) == \
        ("numba", "numba", "numpy", "numpy")
    expect = fast.poses(-10, 260), fast.progress(-10, 260)
    got = slow.poses(-10, 260), slow.progress(-10, 260)
    for a, b in zip(got, expect):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_kinematic_body_is_on_its_path_facing_along_it():
    body = kinematic("configs/paths/slalom.toml", 0.3)
    P = body.poses(0, 400)
    s = body.progress(0, 400)
    path = body.path
    np.testing.assert_allclose(P[:, :2, 3], path.position(s), atol=1e-12)
    np.testing.assert_allclose(np.arctan2(P[:, 1, 0], P[:, 0, 0]), path.heading(s), atol=1e-12)
    np.testing.assert_allclose(P[:, 2, 3], 0.2)
    np.testing.assert_allclose(np.diff(s), 0.3 * DT, rtol=1e-12)     # constant speed: RK2 is exact
    before = body.poses(-3, 3)                                      # before 0: back along the first tangent
    np.testing.assert_allclose(before[:, 0, 3], [-0.009, -0.006, -0.003], atol=1e-12)


def test_dynamic_body_follows_its_path_and_pitches_with_its_sections():
    body = dynamic("circle:1.0")
    P = body.poses(0, 3000)
    s = body.progress(0, 3000)
    far = np.linalg.norm(P[1000:, :2, 3] - body.path.position(s[1000:]), axis=1)
    assert far.max() < 0.02                                        # on the circle, within 2 cm
    z = body.section_heights(np.arange(3000) * DT)
    pitch = np.arcsin(-P[:, 2, 0])
    np.testing.assert_allclose(np.sin(pitch) * 0.3, z[:, 1] - z[:, 0], atol=1e-12)   # rear lower: nose up
    np.testing.assert_allclose(P[:, 2, 3], 0.2 + z[:, 0], atol=1e-12)


def test_section_heights_arrays_equal_scalars_and_centre_on_standing():
    body = dynamic()
    t = np.linspace(-2.0, 5.0, 301)
    z = body.section_heights(t)
    np.testing.assert_array_equal(z, np.array([body.section_heights(x) for x in t]))
    g = body.schedule.gait0
    tau = np.linspace(1.0, 1.0 + g.period_s, 4001)
    assert np.abs(np.trapezoid(body.section_heights(tau), tau, axis=0) / g.period_s).max() < 1e-6


def test_frame_store_rows_and_views():
    st = FrameStore(5, a=(), b=(2,))
    rows = st.append(3)
    rows["a"][:] = [1, 2, 3]
    rows["b"][:] = 7
    v = st.row("b", 6)
    st.append(200)                                  # growth: a new array, the old view unchanged
    assert st.top == 208 and st.row("a", 7) == 3 and np.all(v == 7)
    st.truncate(7)
    assert st.top == 7
    with pytest.raises(IndexError):
        st.rows("a", 4, 6)
