"""Kinematic locomotion (kinematic=True: the paper's kinematic model) measured from recordings: planted
feet, IK residual, mid-stance reference, achieved gait timing, functional dependencies, refusals before the
first frame (issue 3)."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.bridge.recording import achieved_timing, support_slip_m
from poda_hw.errors import PodaError, UnreachableError
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.gait import NAMES, gait_pattern
from tests.conftest import record
from tests.conftest import shipped_figure as figure

FIGURES = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]


def fitting(name):
    fig = figure(name)
    out = []
    for g in NAMES:
        try:
            gait_pattern(g, fig.hips_in_body(), fig.leg_names)
        except PodaError:
            continue
        out.append(g)
    return out


CASES = [(f, g, p) for f in FIGURES for g in fitting(f) for p in ("straight", "circle:1.0")]


def test_every_figure_has_fitting_gaits():
    assert {"walk", "trot", "pace", "canter", "gallop_transverse", "gallop_rotary", "bound", "pronk"} <= set(
        fitting("servo_quadruped"))
    assert {"tripod", "ripple", "wave"} <= set(fitting("hexapod"))
    assert "wave" in fitting("insect14") and "trot" not in fitting("insect14")
    assert {"walk", "run"} <= set(fitting("biped"))


@pytest.mark.parametrize("fig_name,gait,path", CASES, ids=[f"{f}-{g}-{p}" for f, g, p in CASES])
@pytest.mark.slow
def test_planted_feet_residual_and_timing(fig_name, gait, path):
    eng = Engine(figure(fig_name), gait=gait, path=path, kinematic=True)
    g = eng.gait
    a = record(eng, 2 * g.period_s + 0.2)
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-4          # ≤ 0.1 mm in the world
    assert a["residual"].max() <= 1e-4                                     # every target was reachable
    assert not [e for e in eng.events if e.kind == "unreachable"]
    duty, phase = achieved_timing(a["contact"], eng.rate_hz, g.period_s)
    frame = 1.0 / eng.rate_hz
    assert np.all(np.abs(duty - g.duty) * g.period_s <= frame + 1e-9)
    wrap = np.abs((phase - g.phase + 0.5) % 1.0 - 0.5)
    assert np.all(wrap * g.period_s <= frame + 1e-9)
    # feet touch down on the ground, at the foot radius
    td = a["contact"][1:] & ~a["contact"][:-1]
    radius = np.array([c.foot_radius_m for c in eng.legs])
    z = a["feet"][1:, :, 2]
    assert np.allclose(z[td], np.broadcast_to(radius, z.shape)[td], atol=1e-6)


@pytest.mark.parametrize("fig_name", FIGURES)
@pytest.mark.slow
def test_mid_stance_foot_sits_at_the_reference_position(fig_name):
    import copy

    from poda_hw.figure.model import SwaySpec
    fig = copy.copy(figure(fig_name))
    fig.sway = SwaySpec()          # the sway moves the body, never the feet (eq. 11: under the unswayed body)
    eng = Engine(fig, gait=fitting(fig_name)[0], path="straight", kinematic=True)
    g = eng.gait
    a = record(eng, 2 * g.period_s + 0.1)
    t = a["t"]
    for i, c in enumerate(eng.legs):
        state = g.leg_state(t)[:, i]
        mid = g.support_s / 2
        S = eng.section_in_root[c.parent]
        ref_in_body = S[:3, :3] @ c.reference_in_parent + S[:3, 3]
        for k in np.nonzero((state[:-1] <= mid) & (state[1:] > mid))[0]:
            w = (mid - state[k]) / (state[k + 1] - state[k])
            foot = [np.linalg.inv(a["body"][j]) @ np.append(a["feet"][j, i], 1.0) for j in (k, k + 1)]
            foot_in_body = (1 - w) * foot[0][:3] + w * foot[1][:3]
            assert np.linalg.norm(foot_in_body[:2] - ref_in_body[:2]) <= 1e-3, (c.name, k)


def test_functional_dependencies_follow_eq_7_and_8():
    fig = figure("servo_quadruped")
    base = Engine(fig, gait="trot", speed=0.1, stroke=0.05).gait
    assert base.support_s == pytest.approx(0.05 / 0.1)                     # eq. 7
    assert base.period_s == pytest.approx(base.support_s + base.transfer_s)  # eq. 8
    assert base.duty == pytest.approx(base.support_s / base.period_s)
    faster = Engine(fig, gait="trot", speed=0.2, stroke=0.05).gait
    assert faster.support_s == pytest.approx(base.support_s / 2)
    assert faster.period_s == pytest.approx(base.period_s / 2) and faster.duty == pytest.approx(base.duty)
    longer = Engine(fig, gait="trot", speed=0.1, stroke=0.06).gait
    assert longer.support_s == pytest.approx(0.6)
    by_period = Engine(fig, gait="trot", period=0.8, stroke=0.05).gait
    assert by_period.speed_mps == pytest.approx(0.05 / (by_period.duty * 0.8))


def test_body_follows_the_path_at_the_commanded_speed_facing_its_tangent():
    eng = Engine(figure("servo_quadruped"), gait="walk", path="circle:1.0", speed=0.1, kinematic=True)
    a = record(eng, 3.0)
    xy = a["body"][:, :2, 3]
    assert np.allclose(np.linalg.norm(xy - [0.0, 1.0], axis=1), 1.0, atol=1e-3)   # on the circle
    arc = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
    assert arc == pytest.approx(0.1 * (len(xy) - 1) / eng.rate_hz, rel=1e-3)
    heading = np.arctan2(a["body"][:, 1, 0], a["body"][:, 0, 0])
    motion = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    assert np.max(np.abs(np.angle(np.exp(1j * (heading - motion))))) < 1e-2


@pytest.mark.slow
def test_deterministic():
    fig = figure("hexapod")
    a = record(Engine(fig, gait="tripod", path="eight:1.0"), 1.0)
    b = record(Engine(fig, gait="tripod", path="eight:1.0"), 1.0)
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["body"], b["body"])


@pytest.mark.slow
def test_non_leg_chains_hold_their_centre_angles():
    fig = figure("poda_quadruped")
    a = record(Engine(fig, gait="walk"), 0.5)
    for c in fig.chains:
        if not c.is_leg:
            assert np.allclose(a["q"][:, fig.slices[c.name]], c.center)


def test_too_long_a_stroke_is_refused_before_any_frame_naming_the_leg():
    with pytest.raises(UnreachableError, match=r"leg front_left: the .* out of reach"):
        Engine(figure("servo_quadruped"), gait="walk", stroke=0.5)
    with pytest.raises(UnreachableError, match="step height"):
        Engine(figure("servo_quadruped"), gait="walk", step_height=0.3)


def test_gait_that_does_not_fit_is_refused():
    with pytest.raises(PodaError, match="quadruped"):
        Engine(figure("hexapod"), gait="trot")


def test_a_fast_transfer_beyond_the_figure_foot_speed_is_refused():
    fig = load_figure("servo_quadruped")
    fig.locomotion.max_foot_speed_mps = 0.05
    with pytest.raises(UnreachableError, match="max_foot_speed_mps"):
        Engine(fig, gait="trot", speed=0.3, stroke=0.05, kinematic=True)


def test_standing_still_keeps_feet_planted():
    eng = Engine(figure("servo_quadruped"), gait="walk", speed=0.0)
    a = record(eng, 1.5)
    assert np.allclose(a["body"][:, :3, 3], a["body"][0, :3, 3])
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-9


def test_speed_and_period_given_together_are_both_kept_and_the_stroke_follows_eq_7():
    eng = Engine(figure("servo_quadruped"), gait="walk", speed=0.03, period=3.0, kinematic=True)
    g = eng.gait
    assert g.period_s == pytest.approx(3.0) and g.speed_mps == pytest.approx(0.03)
    assert g.stroke_m == pytest.approx(0.03 * g.duty * 3.0)                  # stroke = speed × support
    with pytest.raises(UnreachableError):
        Engine(figure("servo_quadruped"), gait="walk", speed=0.2, period=3.0, kinematic=True)
