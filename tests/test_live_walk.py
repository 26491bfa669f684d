"""Live walk commands (Engine.command): a gait change takes the gait's own timing and keeps the speed
when it fits, every command is checked against the walk the body will really do, and a refused one
changes nothing."""

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError, UnreachableError
from poda_hw.locomotion.engine import Engine


def _run(eng, seconds):
    out = {k: [] for k in ("z", "feet", "q", "residual")}
    for f in eng.run(seconds):
        out["z"].append(f.body_in_world[2, 3])
        out["feet"].append(np.array(f.feet_in_world))
        out["q"].append(np.array(f.q))
        out["residual"].append(np.array(f.residual_m))
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.slow
def test_walk_to_trot_keeps_the_body_in_the_range_the_start_pre_flight_accepts():
    """Issue 14: walk 2 s, command trot, run 20 s. Before the fix the trot kept the walk's stroke and
    speed (a 3.1 s period), was checked against the walk's level body, and its bounce threw the body
    between -84 and +308 mm with feet below the ground."""
    fig = load_figure("servo_quadruped")
    eng = Engine(fig)
    walk_lo, walk_hi = eng.checked_height_m
    before = _run(eng, 2.0)
    v = eng.gait.speed_mps
    eng.command(gait="trot")
    assert eng.gait.period_s == pytest.approx(fig.gaits["trot"].period_s)     # [gaits.trot]'s own timing
    assert eng.gait.duty == pytest.approx(fig.gaits["trot"].duty)
    assert eng.gait.speed_mps == pytest.approx(v)                               # the speed is kept
    after = _run(eng, 20.0)
    fresh = Engine(fig, gait="trot")                      # what the pre-flight accepts for a trot
    trot_lo, trot_hi = fresh.checked_height_m
    z0 = eng.height_m
    assert np.all(before["z"] - z0 >= walk_lo[0] - 1e-4) and np.all(before["z"] - z0 <= walk_hi[0] + 1e-4)
    lo, hi = min(walk_lo[0], trot_lo[0]), max(walk_hi[0], trot_hi[0])
    assert np.all(after["z"] - z0 >= lo - 1e-4) and np.all(after["z"] - z0 <= hi + 1e-4)
    assert after["z"].min() - z0 < 0.5 * trot_lo[0]                   # it does trot (and bounce)
    for part in (before, after):
        assert np.all(part["feet"][:, :, 2] >= eng.foot_radius - 1e-4)
        assert part["residual"].max() <= 1e-4


@pytest.mark.slow
def test_a_kept_speed_the_new_gait_cannot_reach_comes_down_to_the_longest_stroke_that_fits():
    fig = load_figure("servo_quadruped")
    eng = Engine(fig, gait="trot")
    v_trot = eng.gait.speed_mps
    _run(eng, 1.0)
    eng.command(gait="walk")             # the trot's speed in a 2.5 s walk would need a 0.18 m stroke
    assert eng.gait.period_s == pytest.approx(fig.gaits["walk"].period_s)
    assert 0.3 * v_trot < eng.gait.speed_mps < v_trot
    assert eng.gait.stroke_m == pytest.approx(eng.gait.speed_mps * eng.gait.support_s)
    with pytest.raises(UnreachableError):
        eng.command(gait="trot", speed=10 * v_trot)          # a speed given with the gait is kept or refused


@pytest.fixture(scope="module")
def unchanged():
    """servo_quadruped's default walk: 0.7 s, then the 2 s after it."""
    eng = Engine(load_figure("servo_quadruped"))
    _run(eng, 0.7)
    return _run(eng, 2.0)


@pytest.mark.slow
@pytest.mark.parametrize("kw", [dict(gait="pronk"), dict(speed=30 * 0.03), dict(turn_rate_dps=25.0, speed=0.0)],
                         ids=["pronk-bounce", "speed", "turn-at-speed-0"])
def test_a_refused_command_changes_nothing(kw, unchanged):
    a = Engine(load_figure("servo_quadruped"))
    _run(a, 0.7)
    plan = a.plan
    with pytest.raises(PodaError) as err:
        a.command(**kw)
    assert "\n" not in str(err.value)
    assert a.plan is plan and a.turn_rate_dps == 0.0
    got = _run(a, 2.0)
    for key in got:
        np.testing.assert_allclose(got[key], unchanged[key], rtol=0, atol=1e-12)
