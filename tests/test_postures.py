"""Postures: the `[postures.NAME]` tables (figure/loader.py) and the moves (Engine.posture, locomotion.posture)."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.config.schema import Source
from poda_hw.errors import ConfigError, PodaError
from poda_hw.figure.loader import figure_from_source, resolve_figure
from poda_hw.locomotion.engine import Engine

SLIP_M = 1e-4
FIGURES = ["servo_quadruped", "poda_quadruped", "biped", "hexapod", "insect14"]


def _with(extra, name="servo_quadruped"):
    path = resolve_figure(name)
    return figure_from_source(Source.parse(path.read_text() + "\n" + extra, str(path)))


@pytest.mark.parametrize("extra,where,why", [
    ('[postures.x]\njoints = { "front_left.kneex" = 3 }', "postures.x.joints", "unknown joint 'front_left.kneex'"),
    ('[postures.x]\njoints = { "front_left.knee" = 200 }', "postures.x.joints", "outside the joint's limits [0, 150]"),
    ("[postures.x]\nheight = 0.2", "postures.x", "cannot keep its foot planted"),
    ("[postures.x]\nheight = 0.5\nheight_m = -0.01", "postures.x.height", "not both"),
    ("[postures.x]\npitch_deg = 95", "postures.x.pitch_deg", "must be in"),
])
def test_a_bad_posture_is_named_by_file_line_and_key(extra, where, why):
    with pytest.raises(ConfigError) as e:
        _with(extra)
    msg = str(e.value)
    line = msg.splitlines()[0]
    assert "servo_quadruped.toml:" in line and where in line and why in msg


def test_postures_load_with_their_legs_planted():
    fig = _with('[postures.wave]\njoints = { "front_left.hip" = -80, "front_left.knee" = 120 }\nseconds = 2')
    p = fig.postures["wave"]
    assert list(p.planted) == [False, True, True, True] and p.seconds == 2
    assert p.joints[fig.joint_names.index("front_left.knee")] == pytest.approx(np.radians(120))
    assert set(load_figure(resolve_figure("servo_quadruped")).postures) >= {"stand", "sit", "rest"}


def _watch(eng, n=None, until=None):
    """Run until `until()` (or n frames): (frames, worst slip, lowest foot, fastest joint rad/s)."""
    prev, slip, low, fastest, k = None, 0.0, 0.0, 0.0, 0
    while (n is None or k < n) and (until is None or not until()):
        f = eng.step()
        k += 1
        if prev is not None:
            both = prev.contact & f.contact
            if both.any():
                slip = max(slip, float(np.abs(f.feet_in_world[both] - prev.feet_in_world[both]).max()))
            fastest = max(fastest, float(np.max(np.abs(f.q - prev.q) / eng.joint_speed_rad_s)))
        low = min(low, float((f.feet_in_world[:, 2] - eng.foot_radius).min()))
        prev = f
        assert k < 5000
    return prev, slip, low, fastest * eng.rate_hz


@pytest.mark.slow
@pytest.mark.parametrize("name", FIGURES)
def test_rest_from_walking_then_sit_then_walk_off(name):
    eng = Engine(load_figure(resolve_figure(name)))
    _watch(eng, 100)
    bound, k0 = eng.rest_time_bound_s(), eng.index
    eng.rest()
    assert eng.state().mode == "posing" and eng.state().posture == "rest"
    _watch(eng, until=lambda: eng.settled)                 # the stop (the walk's own joint speeds)
    f, slip, low, fastest = _watch(eng, until=lambda: eng.posed)
    assert (eng.index - k0) * eng.dt <= bound
    assert slip <= SLIP_M and low >= -SLIP_M and fastest <= 1.0 + 1e-9
    rest = eng.figure.postures["rest"]
    assert f.body_in_world[2, 3] == pytest.approx(eng.height_m + rest.height_m, abs=1e-9)
    assert f.contact.all() and np.all(f.residual_m <= SLIP_M)
    eng.posture("sit", seconds=0.01)                       # too short: lengthened under the limits
    f, slip, low, fastest = _watch(eng, until=lambda: eng.posed)
    assert slip <= SLIP_M and low >= -SLIP_M and fastest <= 1.0 + 1e-9
    eng.start()
    assert eng.state().mode == "posing" and eng.state().posture is None     # back to standing first
    x0 = f.body_in_world[:2, 3].copy()
    f, slip, low, fastest = _watch(eng, 400)
    assert eng.state().mode == "walking"
    assert np.hypot(*(f.body_in_world[:2, 3] - x0)) > 0.5 * eng.gait.speed_mps
    assert slip <= SLIP_M and low >= -SLIP_M
    assert eng.event_counts["unreachable"] == 0


def test_a_refused_posture_changes_nothing():
    fig = load_figure(resolve_figure("servo_quadruped"))
    a, b = Engine(fig), Engine(fig)
    for e in (a, b):
        list(e.run(0.5))
    with pytest.raises(PodaError, match="no posture 'nope'.*stand, sit, rest"):
        a.posture("nope")
    with pytest.raises(PodaError, match="seconds"):
        a.posture("sit", seconds=float("nan"))
    for fa, fb in zip(a.run(3.0), b.run(3.0)):
        assert np.allclose(fa.q, fb.q, atol=1e-12) and np.allclose(fa.body_in_world, fb.body_in_world, atol=1e-12)


def test_joint_speed_limits_are_checked():
    fig = load_figure(resolve_figure("servo_quadruped"))
    with pytest.raises(PodaError, match="12 positive finite"):
        Engine(fig, joint_speed_rad_s=np.zeros(12))
    eng = Engine(fig, joint_speed_rad_s=np.full(12, 1.0))
    eng.posture("sit")
    _watch(eng, until=lambda: eng.settled)
    slow = _watch(eng, until=lambda: eng.posed)
    assert slow[3] <= 1.0 + 1e-9


@pytest.mark.slow
def test_a_move_along_which_the_ik_jumps_is_refused():
    """The PODA animal, its feet straight below its hips (0.18 m apart, as it shipped until its
    stance was widened; the forelegs' reference 55 mm behind the shoulder, as until session 12),
    lowered to 0.6 of its height: a hip changes IK solution on the way (once measured at 1.7× its
    speed limit in a single frame). With the shipped stance (0.24 m) no height it can reach makes a
    joint jump."""
    path = resolve_figure("poda_quadruped")
    text = path.read_text().replace("reference_from_hip_m = [-0.030, 0.03,", "reference_from_hip_m = [-0.055, 0.0,")
    text = text.replace("reference_from_hip_m = [0.021, 0.03,", "reference_from_hip_m = [0.021, 0.0,")
    assert text.count(", 0.0, -0.530]") == 2
    fig = figure_from_source(Source.parse(text + "\n[postures.low]\nheight = 0.6", str(path)))
    a, b = Engine(fig), Engine(fig)
    for e in (a, b):
        list(e.run(0.3))
    with pytest.raises(PodaError, match="posture low: joint .* would jump"):
        a.posture("low")
    for fa, fb in zip(a.run(1.0), b.run(1.0)):
        assert np.array_equal(fa.q, fb.q)
