import numpy as np
import pytest

from poda_hw.errors import PodaError
from poda_hw.locomotion.spline import KINDS, ArcLength, Spline

RNG = np.random.default_rng(7)
PTS_3D = np.array([[0.0, 0.0, 0.0], [0.1, 0.05, 0.02], [0.25, 0.0, 0.08], [0.3, -0.1, 0.03],
                   [0.45, -0.05, 0.0]])


@pytest.mark.parametrize("kind", ["catmull_rom", "centripetal"])
@pytest.mark.parametrize("closed", [False, True])
def test_interpolating_kinds_pass_through_control_points(kind, closed):
    sp = Spline(PTS_3D, kind, closed=closed)
    np.testing.assert_allclose(sp.value(np.arange(len(PTS_3D))), PTS_3D, atol=1e-15)


def test_open_curves_start_and_end_at_end_points_for_every_kind():
    for kind in KINDS:
        sp = Spline(PTS_3D, kind)
        np.testing.assert_allclose(sp.value(0.0), PTS_3D[0], atol=1e-15)
        np.testing.assert_allclose(sp.value(sp.u_max), PTS_3D[-1], atol=1e-15)


def test_bspline_knot_is_weighted_average_and_does_not_interpolate():
    sp = Spline(PTS_3D, "bspline")
    np.testing.assert_allclose(sp.value(2.0), (PTS_3D[1] + 4 * PTS_3D[2] + PTS_3D[3]) / 6, atol=1e-15)
    assert np.linalg.norm(sp.value(2.0) - PTS_3D[2]) > 1e-3


def test_uniform_catmull_rom_tangent_is_half_the_chord_of_neighbours():
    sp = Spline(PTS_3D, "catmull_rom")
    np.testing.assert_allclose(sp.d1(2.0), 0.5 * (PTS_3D[3] - PTS_3D[1]), atol=1e-14)


def test_two_point_catmull_rom_is_a_uniform_line():
    sp = Spline([[0.0, 0.0], [2.0, 1.0]])
    u = np.linspace(0, 1, 11)
    np.testing.assert_allclose(sp.value(u), np.c_[2 * u, u], atol=1e-15)
    np.testing.assert_allclose(sp.d2(u), 0.0, atol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("closed", [False, True])
def test_derivatives_match_finite_differences(kind, closed):
    sp = Spline(PTS_3D, kind, closed=closed)
    h = 1e-6
    # stay off the knots, where the (C1) Catmull-Rom second derivative jumps
    u = np.array([0.13, 0.77, 1.5, 2.31, 3.9 if closed else 3.6])
    fd1 = (sp.value(u + h) - sp.value(u - h)) / (2 * h)
    fd2 = (sp.d1(u + h) - sp.d1(u - h)) / (2 * h)
    np.testing.assert_allclose(sp.d1(u), fd1, atol=1e-8)
    np.testing.assert_allclose(sp.d2(u), fd2, atol=1e-6)


def test_continuity_at_knots():
    for kind in KINDS:
        sp = Spline(PTS_3D, kind, closed=True)
        for k in range(sp.n_segments):
            lo, hi = k - 1e-12, k + 1e-12
            np.testing.assert_allclose(sp.value(lo), sp.value(hi), atol=1e-10)
            a, b = sp.d1(lo), sp.d1(hi)
            if kind == "centripetal":  # G1 in u: same direction, scaled by the knot spacing
                a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
            np.testing.assert_allclose(a, b, atol=1e-9)
        if kind == "bspline":  # C2
            for k in range(sp.n_segments):
                np.testing.assert_allclose(sp.d2(k - 1e-12), sp.d2(k + 1e-12), atol=1e-8)


def test_closed_spline_wraps():
    sp = Spline(PTS_3D, "bspline", closed=True)
    u = np.array([0.3, 1.7])
    np.testing.assert_allclose(sp.value(u + sp.u_max), sp.value(u), atol=1e-14)
    np.testing.assert_allclose(sp.value(u - 2 * sp.u_max), sp.value(u), atol=1e-14)


def test_vectorised_shapes():
    sp = Spline(PTS_3D)
    assert sp.value(0.5).shape == (3,)
    assert sp.value(np.zeros(7)).shape == (7, 3)
    assert sp.d2(np.zeros((2, 3))).shape == (2, 3, 3)


def test_centripetal_has_no_cusp_where_uniform_does():
    # A sharp close pair of points makes the uniform Catmull-Rom loop; the centripetal one does not.
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [1.1, 1.0], [2.0, 0.0]])
    u = np.linspace(1.0, 2.0, 2001)
    uni = Spline(pts, "catmull_rom").d1(u)
    cen = Spline(pts, "centripetal").d1(u)
    assert np.min(uni[:, 0]) < 0  # goes backwards: a loop
    assert np.min(cen[:, 0]) > 0


def test_bad_input_refused():
    with pytest.raises(PodaError):
        Spline([[0.0, 0.0]])
    with pytest.raises(PodaError):
        Spline([[0.0, 0.0], [1.0, 0.0]], closed=True)
    with pytest.raises(PodaError):
        Spline(PTS_3D, "hermite")
    with pytest.raises(PodaError):
        Spline([[0, 0], [1, 0], [1, 0], [2, 0]], "centripetal")
    with pytest.raises(PodaError):
        Spline([[0, 0], [np.nan, 0]])


def circle_points(radius, n):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[radius * np.cos(a), radius * np.sin(a)]


def test_arclength_of_straight_line_is_exact():
    sp = Spline([[0.0, 0.0, 0.0], [3.0, 4.0, 12.0]])
    al = ArcLength(sp)
    assert al.length == pytest.approx(13.0, rel=1e-14)
    np.testing.assert_allclose(al.s(np.array([0.0, 0.25, 1.0])), [0.0, 3.25, 13.0], rtol=1e-13)


def test_arclength_of_circle_approaches_circumference():
    r = 0.7
    sp = Spline(circle_points(r, 200), "catmull_rom", closed=True)
    assert ArcLength(sp).length == pytest.approx(2 * np.pi * r, rel=1e-6)


def test_arclength_matches_dense_polyline_and_is_additive():
    sp = Spline(PTS_3D, "centripetal")
    al = ArcLength(sp)
    u = np.linspace(0, sp.u_max, 400001)
    poly = np.linalg.norm(np.diff(sp.value(u), axis=0), axis=1).sum()
    assert al.length == pytest.approx(poly, rel=1e-9)
    # s(u) at an arbitrary u equals the polyline length up to u
    k = 250000
    assert al.s(u[k]) == pytest.approx(np.linalg.norm(np.diff(sp.value(u[:k + 1]), axis=0), axis=1).sum(),
                                       rel=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_u_of_s_inverts_s(kind):
    sp = Spline(PTS_3D, kind)
    al = ArcLength(sp)
    u = np.sort(RNG.uniform(0, sp.u_max, 300))
    np.testing.assert_allclose(al.u_of_s(al.s(u)), u, rtol=0, atol=1e-10)
    s = np.linspace(0, al.length, 101)
    np.testing.assert_allclose(al.s(al.u_of_s(s)), s, rtol=1e-9, atol=1e-12 * al.length)


def test_arclength_derivative_is_speed():
    sp = Spline(PTS_3D, "bspline")
    al = ArcLength(sp)
    u, h = np.array([0.4, 1.3, 2.9]), 1e-6
    np.testing.assert_allclose((al.s(u + h) - al.s(u - h)) / (2 * h),
                               np.linalg.norm(sp.d1(u), axis=1), rtol=1e-7)


def test_closed_arclength_wraps_and_open_clamps():
    closed = ArcLength(Spline(circle_points(1.0, 16), "bspline", closed=True))
    L = closed.length
    assert closed.u_of_s(0.3 * L + 2 * L) == pytest.approx(closed.u_of_s(0.3 * L), abs=1e-12)
    opened = ArcLength(Spline(PTS_3D))
    assert opened.u_of_s(opened.length * 2) == pytest.approx(opened.spline.u_max)
    assert opened.u_of_s(-1.0) == 0.0
