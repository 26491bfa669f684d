"""A turn the body's yaw cannot follow is refused, naming the turn rate that works (issue 18's live
guarantee on turning walks; docs/performance.md, "A turning walk's steady state").

Under the dynamics (the paper's σ̈ equation, poda_hw.locomotion.dynamics "Rotation") each leg commits, at
its mid-stance, its share of the change to the desired yaw one gait period ahead, and that desired yaw
holds when the heading then is over 90° from the heading now (it was: from the yaw). servo_quadruped told
to turn −41.8 deg/s at frame 129 (105° a period of 2.5 s) was accepted — its walk-through of 2.5 periods
passed — and its yaw never settled: an 'unreachable' event 25 s later with no further command.
`WalkPlan.check_turn` refuses a turn of more than 60° a gait period (`plan.MAX_TURN_PER_PERIOD_RAD`) on
the dynamic body, at a command and at the start.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.plan import MAX_TURN_PER_PERIOD_RAD

TOL_M = 1e-4
_base: dict[tuple[str, bool], Engine] = {}


def _walked(name: str, frames: int, kinematic: bool = False) -> Engine:
    if (name, kinematic) not in _base:
        _base[name, kinematic] = Engine(load_figure(name), kinematic=kinematic)
    eng = copy.deepcopy(_base[name, kinematic])
    for _ in range(frames):
        eng.step()
    return eng


def test_the_turn_that_went_out_of_reach_25_s_later_is_refused_naming_the_rate_that_works():
    eng = _walked("servo_quadruped", 129)
    plan = eng.plan
    with pytest.raises(PodaError, match=r"turns the body 104° a gait period over 2 periods .* turn at most "
                                        r"23\.7 deg/s at this period \(a radius of at least 72\.1 mm at this "
                                        r"speed\)") as e:
        eng.command(turn_rate_dps=-41.8)
    assert "\n" not in str(e.value) and eng.plan is plan and eng.turn_rate_dps == 0.0
    for w in (-23.7, 23.7):                           # the rate named passes the turn's check
        eng._commanded_plan(eng.gait, None, w, eng.index)[0].check_turn()
    with pytest.raises(PodaError, match="follows at most 60° a period"):
        eng._commanded_plan(eng.gait, None, 24.2, eng.index)[0].check_turn()


def test_an_accepted_turn_at_the_limit_stays_in_reach_long_after():
    """−23.7 deg/s from frame 20 (59° a period) is taken; 12 periods after it every frame is in reach and
    above the ground and no 'unreachable' event is heard."""
    eng = _walked("servo_quadruped", 20)
    eng.command(turn_rate_dps=-23.7)
    assert eng.turn_rate_dps == -23.7
    for _ in range(int(12 * eng.gait.period_s * eng.rate_hz)):
        f = eng.step()
        assert f.residual_m.max() <= TOL_M, f"frame {f.index}: IK residual {f.residual_m.max():.2e} m"
        assert np.all(f.feet_in_world[:, 2] >= eng.foot_radius - TOL_M), f"frame {f.index}: a foot underground"
    assert eng.event_counts["unreachable"] == 0


def test_a_period_or_a_start_that_turns_too_far_a_period_is_refused_and_the_kinematic_body_has_no_limit():
    eng = _walked("servo_quadruped", 100)
    eng.command(turn_rate_dps=20.0)                         # 50° a period of 2.5 s
    plan = eng.plan
    with pytest.raises(PodaError, match=r"turns the body 80° a gait period over 2 periods .* turn at most 14\.8 deg/s"):
        eng.command(period=4.0)                            # 80° a period: refused, the turn kept
    assert eng.plan is plan and eng.turn_rate_dps == 20.0
    fig = load_figure("servo_quadruped")
    with pytest.raises(PodaError, match=r"a radius of at least 72\.\d mm at this speed"):
        Engine(fig, path="circle:0.05")                    # 86° a period
    kin = _walked("servo_quadruped", 0, kinematic=True)   # it faces along its path: no yaw law
    assert math.isinf(kin.plan.max_turn_per_period_rad)
    assert _walked("servo_quadruped", 0).plan.max_turn_per_period_rad == MAX_TURN_PER_PERIOD_RAD


def test_the_shipped_slalom_is_not_refused_its_bends_alternate_within_two_periods():
    """configs/paths/slalom.toml turns the PODA animal's walk and trot 93-95° within one period's travel but
    56-57° a period over two: the yaw's lag does not settle on bends that alternate (make bench's slalom rows
    were refused while the limit read one period)."""
    from pathlib import Path

    from poda_hw.locomotion.path import load_path_file
    slalom = Path(__file__).resolve().parents[1] / "configs" / "paths" / "slalom.toml"
    for gait in (None, "trot"):
        eng = Engine(load_figure("poda_quadruped"), gait=gait, path=load_path_file(slalom))
        for _ in range(300):
            eng.step()
        assert not eng.event_counts, (gait, dict(eng.event_counts))
