import math
from importlib import resources

import numpy as np
import pytest

from poda_hw.errors import ConfigError, PodaError
from poda_hw.locomotion.path import BodyPath, parse_path
from poda_hw.locomotion.spline import Spline


@pytest.mark.parametrize("spec", ["straight", "straight:3", "circle:0.5", "eight:1.2"])
def test_every_preset_starts_at_origin_heading_plus_x(spec):
    p = parse_path(spec)
    np.testing.assert_allclose(p.position(0.0), [0.0, 0.0], atol=1e-12)
    assert abs(p.heading(0.0)) < 1e-9


def test_straight_line_geometry_and_default_length():
    p = parse_path("straight:2.5")
    assert not p.closed and p.length_m == pytest.approx(2.5, rel=1e-14)
    s = np.linspace(0, 2.5, 11)
    np.testing.assert_allclose(p.position(s), np.c_[s, np.zeros_like(s)], atol=1e-12)
    np.testing.assert_allclose(p.curvature(s), 0.0, atol=1e-12)
    assert parse_path("straight").length_m >= 100.0


@pytest.mark.parametrize("radius", [0.3, 1.0, 4.0])
def test_circle_circumference_heading_and_curvature(radius):
    p = parse_path(f"circle:{radius}")
    assert p.closed
    assert p.length_m == pytest.approx(2 * math.pi * radius, rel=1e-6)
    s = np.linspace(0, p.length_m, 97)
    np.testing.assert_allclose(p.curvature(s), 1.0 / radius, rtol=1e-4)
    # centred at (0, R), counter-clockwise: heading = angle travelled = s / R
    pos = p.position(s)
    np.testing.assert_allclose(np.linalg.norm(pos - [0, radius], axis=1), radius, rtol=1e-6)
    expected = np.angle(np.exp(1j * s / radius))
    np.testing.assert_allclose(np.angle(np.exp(1j * (p.heading(s) - expected))), 0.0, atol=1e-5)
    # the tangent is perpendicular to the radius and of unit length
    t = p.tangent(s)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, pos - [0, radius]), 0.0, atol=1e-6 * radius)


def test_eight_closes_crosses_itself_and_turns_both_ways():
    r = 0.8
    p = parse_path(f"eight:{r}")
    assert p.closed
    assert p.length_m == pytest.approx(4 * math.pi * r, rel=1e-3)
    np.testing.assert_allclose(p.position(p.length_m), p.position(0.0), atol=1e-12)
    np.testing.assert_allclose(p.tangent(p.length_m - 1e-9), p.tangent(0.0), atol=1e-6)
    np.testing.assert_allclose(p.position(p.length_m / 2), [0.0, 0.0], atol=1e-9)  # the crossing
    k = p.curvature(np.linspace(0, p.length_m, 400))
    # each loop turns at 1/R; the sign flips smoothly over a few centimetres at the crossing
    assert np.median(k[:200]) == pytest.approx(1 / r, rel=1e-3)
    assert np.median(k[200:]) == pytest.approx(-1 / r, rel=1e-3)
    assert np.abs(k).max() < 1.2 / r
    y = p.position(np.array([0.25, 0.75]) * p.length_m)[:, 1]
    assert y[0] == pytest.approx(2 * r, rel=1e-3) and y[1] == pytest.approx(-2 * r, rel=1e-3)


def test_position_is_arclength_parametrised():
    p = parse_path("eight:1")
    s = np.linspace(0, p.length_m, 2001)
    steps = np.linalg.norm(np.diff(p.position(s), axis=0), axis=1)
    np.testing.assert_allclose(steps, s[1] - s[0], rtol=1e-5)
    h = 1e-6
    fd = (p.position(s[1:-1] + h) - p.position(s[1:-1] - h)) / (2 * h)
    np.testing.assert_allclose(fd, p.tangent(s[1:-1]), atol=1e-6)


def test_closed_path_wraps_and_open_path_clamps():
    c = parse_path("circle:1")
    np.testing.assert_allclose(c.position(0.3 + 3 * c.length_m), c.position(0.3), atol=1e-10)
    o = parse_path("straight:2")
    np.testing.assert_allclose(o.position(5.0), [2.0, 0.0], atol=1e-12)


def test_constant_speed_and_advance():
    p = parse_path("circle:1", speed_mps=0.2)
    assert p.speed(1.0) == 0.2
    s = 0.0
    for _ in range(100):
        s = p.advance(s, 0.01)
    assert s == pytest.approx(0.2, rel=1e-12)
    # closed paths keep counting laps
    assert p.advance(p.length_m - 0.01, 1.0) == pytest.approx(p.length_m + 0.19, rel=1e-12)


def test_open_path_stops_at_its_end():
    p = parse_path("straight:1", speed_mps=0.3)
    assert p.speed(1.0) == 0.0 and p.speed(0.99) == 0.3
    assert p.advance(0.95, 1.0) == pytest.approx(1.0)
    assert p.advance(1.0, 1.0) == 1.0


def test_piecewise_linear_speed_profile_and_rk2_integration():
    sp = Spline([[0.0, 0.0], [10.0, 0.0]])
    # v(s) = 0.1 + 0.1 s on [0, 2]: ds/dt = 0.1 (1 + s)  =>  s(t) = exp(0.1 t) - 1
    p = BodyPath(sp, speed_keys=[(0.0, 0.1), (2.0, 0.3)])
    assert p.speed(1.0) == pytest.approx(0.2)
    assert p.speed(5.0) == pytest.approx(0.3)  # held after the last key
    s, dt = 0.0, 0.01
    for _ in range(500):
        s = p.advance(s, dt)
    assert s == pytest.approx(math.exp(0.5) - 1, rel=1e-6)


def test_closed_speed_profile_interpolates_across_the_seam():
    c = parse_path("circle:1")
    L = c.length_m
    p = BodyPath(c.spline, speed_keys=[(0.0, 0.2), (0.5 * L, 0.4)])
    assert p.speed(0.75 * L) == pytest.approx(0.3)
    assert p.speed(L + 0.25 * L) == pytest.approx(0.3)


def test_path_without_speed_says_so():
    p = parse_path("circle:1")
    assert not p.has_speed
    with pytest.raises(PodaError, match="no speed"):
        p.speed(0.0)
    assert p.with_speed(0.1).speed(0.0) == 0.1


@pytest.mark.parametrize("spec, msg", [("circle:-1", "positive"), ("circle:abc", "not a number"),
                                       ("spiral:1", "unknown path"), ("", "non-empty"),
                                       ("eight:0", "positive"), ("straight:inf", "positive")])
def test_bad_specs_refused(spec, msg):
    with pytest.raises(PodaError, match=msg):
        parse_path(spec)


def test_a_points_spec_takes_speed_keys_checked_as_a_file_s():
    p = parse_path("points:0,0;1,0;2,0.5@0,0.02;0.5,0.08")
    np.testing.assert_array_equal(p.speed_keys, [[0.0, 0.02], [0.5, 0.08]])
    assert p.speed(0.25) == pytest.approx(0.05) and p.speed(1.5) == pytest.approx(0.08)
    assert parse_path("points:0,0;1,0").speed_keys is None
    for keys, msg in [("0.5,0.02;0.1,0.05", "strictly increasing"), ("0,x", "s,v pairs"),
                      ("0,0.1,3", "s,v pairs"), ("0,1e9", "at most"), ("0,0.1;9,0.1", "must lie in"),
                      ("0,-0.1", "v_mps >= 0")]:
        with pytest.raises(PodaError, match=msg):
            parse_path(f"points:0,0;1,0;2,0.5@{keys}")


def test_shipped_example_path_file_loads():
    f = resources.files("poda_hw.configs") / "paths" / "slalom.toml"
    p = parse_path(str(f))
    assert not p.closed and p.length_m > 3.0
    np.testing.assert_allclose(p.position(0.0), [0, 0], atol=1e-12)
    assert p.speed(0.0) == pytest.approx(0.05) and p.speed(p.length_m) == 0.0
    assert p.speed(p.length_m - 0.15) == pytest.approx(0.075)


def write(tmp_path, text):
    f = tmp_path / "p.toml"
    f.write_text(text)
    return str(f)


def test_path_file_anchor_moves_curve_to_origin_heading_plus_x(tmp_path):
    f = write(tmp_path, 'points = [[1.0, 1.0], [1.0, 3.0], [2.0, 4.0]]\nspeed_mps = 0.1\n')
    p = parse_path(f)
    np.testing.assert_allclose(p.position(0.0), [0, 0], atol=1e-12)
    assert abs(p.heading(0.0)) < 1e-12
    raw = parse_path(write(tmp_path, 'anchor = "none"\npoints = [[1.0, 1.0], [1.0, 3.0], [2.0, 4.0]]\n'))
    np.testing.assert_allclose(raw.position(0.0), [1, 1], atol=1e-12)
    assert raw.length_m == pytest.approx(p.length_m, rel=1e-12)


def test_closed_path_file_with_speed_keys(tmp_path):
    f = write(tmp_path, 'kind = "bspline"\nclosed = true\npoints = [[0,0],[1,0],[1,1],[0,1]]\n'
                        '[[speed]]\ns_m = 0.0\nv_mps = 0.1\n[[speed]]\ns_m = 1.0\nv_mps = 0.2\n')
    p = parse_path(f, speed_mps=None)
    assert p.closed and p.speed(0.5) == pytest.approx(0.15)
    assert parse_path(f, speed_mps=0.3).speed(0.5) == 0.3  # --speed replaces the profile


@pytest.mark.parametrize("text, where", [
    ('points = [[0,0]]\n', "p.toml:1: points:"),
    ('points = [[0,0],[1]]\n', "p.toml:1: points: must be a list of [x, y]"),
    ('kind = "nurbs"\npoints = [[0,0],[1,0]]\n', "p.toml:1: kind:"),
    ('points = [[0,0],[1,0]]\ncolour = 3\n', "p.toml:2: colour: unknown key"),
    ('points = [[0,0],[1,0]]\n[[speed]]\ns_m = 5.0\nv_mps = 0.1\n', "p.toml:3: speed[0].s_m: outside"),
    ('points = [[0,0],[1,0]]\n[[speed]]\ns_m = 0.5\nv_mps = 0.1\n[[speed]]\ns_m = 0.2\nv_mps = 0.1\n',
     "speed[1].s_m: key at s = 0.2 m is not after"),
    ('points = [[0,0],[1,0]]\n[[speed]]\nv_mps = -1\n', "give exactly one of s_m"),
    ('points = [[0,0],[1,0]]\nspeed_mps = 1\n[[speed]]\ns_m = 0\nv_mps = 1\n', "not both"),
    ('kind = "centripetal"\npoints = [[0,0],[0,0],[1,0]]\n', "coincide"),
    ('points = [[0,0],[1,0]\n', "not valid TOML"),
])
def test_path_file_errors_name_file_line_and_key(tmp_path, text, where):
    with pytest.raises(ConfigError) as e:
        parse_path(write(tmp_path, text))
    assert where in str(e.value)


def test_missing_path_file():
    with pytest.raises(ConfigError, match="no such file"):
        parse_path("/nonexistent/p.toml")
