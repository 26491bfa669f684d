"""The closed loop's cadence in physics (sim/steering.py EVERY_OF_PERIOD, docs/mujoco.md "The
re-anchors' cadence"): the biped's circle, the row that re-anchoring every half gait period failed."""

from __future__ import annotations

import pytest

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine
from poda_hw.sim.preview import physics_preview


@pytest.mark.slow        # 1.2 m of the biped's circle in MuJoCo: ~5 s (~20 s on two busy CPUs)
def test_the_biped_walks_the_circle_closed_loop_on_heading():
    """1.2 m of circle:1.0 closed loop (the table's row, shortened): re-anchored once a gait period it
    keeps within 10° of the engine's heading and the path's tangent (measured 4.0° / 3.6°, 100 %);
    every half period the re-anchors alternated between its stance feet and it ended 17.7° off."""
    eng = Engine(load_figure("biped"), path="circle:1.0")
    rep = physics_preview(eng, 1.2 / eng.gait.speed_mps, closed_loop=True, stop_when_fallen=True)
    assert rep.reanchors >= 10 and rep.reanchors_refused == 0
    assert rep.distance_ratio >= 0.9 and not rep.fell and rep.min_upright > 0.8
    assert max(rep.heading_error_deg, rep.path_heading_error_deg) <= 10
