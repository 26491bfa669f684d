"""The PODA animal on a bend: the carried section heads where the path headed behind the root (the
bend grows over the distance walked onto a curve, never at once), the first frame's spine is bent as
its legs stand, and the footholds move with the whole figure's centre of mass
(poda_hw.locomotion.bend, poda_hw.locomotion.centred)."""

import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.path import BodyPath
from poda_hw.locomotion.spline import Spline


@pytest.fixture(scope="module")
def fig():
    return load_figure("poda_quadruped")


def _rear_yaw(eng, k):
    R = eng.bend.offset(k, "rear")
    return math.atan2(R[1, 0], R[0, 0])


def test_the_bend_is_the_paths_heading_behind_the_root(fig):
    eng = Engine(fig, path="circle:1.0", kinematic=True)
    back = eng.bend._carried["rear"].back_m
    assert back == pytest.approx(0.68)
    s = np.array([0.5, 2.0, 5.0])
    assert eng.bend.turn(s, back) == pytest.approx(np.full(3, -back), abs=1e-3)      # −κL on a circle
    # a straight run of 1 m, then a left circle of radius 1: the bend grows from 0 to −κL over the
    # rear section's distance, as the sections come onto the curve
    a = np.linspace(0.0, 2 * np.pi, 65)[:-1]
    pts = np.vstack([np.c_[np.linspace(-1.0, 0.0, 21)[:-1], np.zeros(20)], np.c_[np.sin(a), 1 - np.cos(a)]])
    path = BodyPath(Spline(pts, "catmull_rom"), speed_mps=0.1)
    eng2 = Engine(fig, path=path, kinematic=True)
    turn = eng2.bend.turn(np.array([0.5, 1.0, 1.0 + back / 2, 1.0 + back + 0.05]), back)
    assert abs(turn[0]) < 1e-3 and abs(turn[1]) < 0.05                 # on the straight: no bend
    assert -0.6 * back < turn[2] < -0.4 * back                          # half-way onto the curve: half
    assert turn[3] == pytest.approx(-back, abs=0.03)


def test_behind_an_open_paths_start_the_first_curvature_goes_on(fig):
    """A live path or a steering window starts where the body is, on the turn it was on."""
    a = np.linspace(0.0, np.pi, 33)
    arc = BodyPath(Spline(np.c_[np.sin(a), 1 - np.cos(a)], "catmull_rom"), speed_mps=0.1)
    eng = Engine(fig, path=arc, kinematic=True)
    kappa = float(arc.curvature(0.3))
    assert kappa == pytest.approx(1.0, abs=0.02)
    # (within the Catmull-Rom end segment's own tangent error, 3°)
    assert eng.bend.turn(np.array([0.0, 0.3]), 0.68) == pytest.approx(-kappa * 0.68 * np.ones(2), abs=0.1)


def test_the_first_frame_stands_on_a_bent_spine(fig):
    eng = Engine(fig, path="circle:1.0")
    f = eng.step()
    yaw = fig.chain("spine").center.copy()
    assert eng.connector_residual_m["spine"] < 1e-6                    # frame 0's spine reaches the bend
    assert abs(_rear_yaw(eng, 0)) > math.radians(30)
    assert np.abs(f.q[fig.slices["spine"]] - yaw).max() > math.radians(5)


def test_footholds_move_with_the_centre_of_mass_only_on_a_bend(fig):
    straight = Engine(fig, path="straight:3")
    c = straight.footholds.centred
    assert c.weights.sum() == pytest.approx(1.0)
    assert np.abs(c.offset(50)) == pytest.approx(np.zeros(2), abs=1e-12)   # straight: eq. 11 exactly
    circle = Engine(fig, path="circle:1.0").footholds.centred
    d = circle.offset(100)
    assert -0.025 < d[1] < -0.008                        # on the 1 m circle: 16 mm toward the outside
    # not a figure with a connector: never moved
    assert not Engine(load_figure("servo_quadruped"), path="circle:1.0").footholds.centred.active


@pytest.mark.slow
def test_the_circle_walk_stands_better_on_its_feet(fig):
    """The kinematic support margin (bench/support_margin.py) on the circle: the worst frame's
    centre of mass was 37 mm outside its three feet; with the footholds moved, 23 mm (27 mm with
    the feet 0.24 m apart instead of 0.18: the worst frame is then the start's)."""
    from bench.support_margin import run
    worst, _, _ = run("poda_quadruped", None, "circle:1.0", 2.5)
    assert worst > -0.030
