"""Live walk changes are safe (issue 14, item 3): random sequences of walk commands — a gait (the
figure's [gaits.NAME] and the library's gaits that fit it), a speed, a turn rate, a period, a path, or
a speed with a turn rate — at random frames, on every shipped figure, under the dynamics and on the
kinematic body. Every command takes effect or is refused (PodaError) and changes nothing; on every
frame:

- no foot below the ground: feet_in_world z ≥ foot_radius − 0.1 mm;
- no support slip: a foot in contact on consecutive frames moves ≤ 0.1 mm;
- IK residual ≤ 0.1 mm on every leg (the engine reports no "unreachable" event either);
- the body height is inside the range the engine's pre-flight accepted for the walk in force: the
  root section's height offset from standing (body_in_world z − engine.height_m) within
  `engine.checked_height_m` (the heights `WalkPlan.check` was given: the start's bounce over a
  period, or the last command taken's over its cross-fade and a period after), ± 0.1 mm.

A good share of the commands must take effect (a sequence that only refuses tests nothing).
PODA_PROPERTY_EXAMPLES=N runs N sequences per figure and body model (default 20: 200 in all) — e.g.
`PODA_PROPERTY_EXAMPLES=500 pytest tests/test_live_walk_property.py` for a longer run.
"""

from __future__ import annotations

import copy
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from poda_hw.errors import PodaError
from poda_hw.figure.loader import load_figure
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.gait import NAMES, gait_pattern

FIGURES = sorted(Path(__file__).resolve().parents[1].glob("configs/figures/*.toml"))
EXAMPLES = int(os.environ.get("PODA_PROPERTY_EXAMPLES", "20"))
TOL_M = 1e-4
#: frames between commands, and walked after the last
GAP_FRAMES = (0, 220)
TAIL_FRAMES = 150

_engines: dict[tuple[str, bool], Engine] = {}


def _engine(path: Path, kinematic: bool) -> Engine:
    """A fresh engine at frame 0 (a copy of one built once: the construction's pre-flight is slow)."""
    key = (str(path), kinematic)
    if key not in _engines:
        _engines[key] = Engine(load_figure(path), kinematic=kinematic)
    base = _engines[key]
    return copy.deepcopy(base, {id(x): x for x in (base.figure, base._solver, base._reach)})


def _fits(fig, name: str) -> bool:
    try:
        gait_pattern(name, fig.hips_in_body(), fig.leg_names)
    except PodaError:
        return False
    return True


def _gaits(fig) -> list[str]:
    """The figure's own gaits and the library's that fit it."""
    return sorted(set(fig.gaits) | {name for name in NAMES if _fits(fig, name)})


def _commands(gaits: list[str], v0: float):
    speed = st.floats(0.0, 2.0 * max(v0, 0.01))
    turn = st.floats(-45.0, 45.0)
    paths = st.one_of(st.just("straight"), st.builds(lambda r: f"circle:{r:.2f}", st.floats(0.3, 3.0)),
                      st.builds(lambda r: f"eight:{r:.2f}", st.floats(0.5, 3.0)))
    return st.one_of(st.builds(lambda g: dict(gait=g), st.sampled_from(gaits)),
                     st.builds(lambda v: dict(speed=v), speed),
                     st.builds(lambda w: dict(turn_rate_dps=w), turn),
                     st.builds(lambda v, w: dict(speed=v, turn_rate_dps=w), speed, turn),
                     st.builds(lambda p: dict(period=p), st.floats(0.3, 3.0)),
                     st.builds(lambda p: dict(path=p), paths))


def _check_frames(eng: Engine, n: int, prev):
    """Step n frames, asserting the frame properties; returns the last frame's (feet, contact)."""
    lo, hi = eng.checked_height_m
    for _ in range(n):
        f = eng.step()
        assert np.all(f.feet_in_world[:, 2] >= eng.foot_radius - TOL_M), f"frame {f.index}: a foot underground"
        assert f.residual_m.max() <= TOL_M, f"frame {f.index}: IK residual {f.residual_m.max():.2e} m"
        z = f.body_in_world[2, 3] - eng.height_m
        assert lo[0] - TOL_M <= z <= hi[0] + TOL_M, \
            f"frame {f.index}: body height {z:+.4f} m outside [{lo[0]:+.4f}, {hi[0]:+.4f}]"
        if prev is not None:
            feet0, contact0 = prev
            held = contact0 & f.contact
            slip = np.linalg.norm(f.feet_in_world[held] - feet0[held], axis=1)
            assert slip.size == 0 or slip.max() <= TOL_M, f"frame {f.index}: support slip {slip.max():.2e} m"
        prev = (np.array(f.feet_in_world), np.array(f.contact))
    return prev


@pytest.mark.slow
@pytest.mark.parametrize("kinematic", [False, True], ids=["dynamics", "kinematic"])
@pytest.mark.parametrize("figure_path", FIGURES, ids=[p.stem for p in FIGURES])
def test_random_live_commands_keep_every_frame_safe(figure_path, kinematic):
    base = _engine(figure_path, kinematic)
    counts: Counter[str] = Counter()
    cmds = _commands(_gaits(base.figure), base.gait.speed_mps)
    sequences = st.lists(st.tuples(st.integers(*GAP_FRAMES), cmds), min_size=1, max_size=3)

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(sequence=sequences)
    def run(sequence):
        eng = _engine(figure_path, kinematic)
        prev = None
        for gap, kw in sequence:
            prev = _check_frames(eng, gap, prev)
            plan = eng.plan
            try:
                eng.command(**kw)
                counts["taken"] += 1
            except PodaError as e:
                assert "\n" not in str(e) and eng.plan is plan
                counts["refused"] += 1
        _check_frames(eng, TAIL_FRAMES, prev)
        assert eng.event_counts["unreachable"] == 0

    run()
    total = counts["taken"] + counts["refused"]
    assert counts["taken"] >= 0.25 * total, f"only {counts['taken']} of {total} commands took effect"
