"""copy.deepcopy(engine) — the live frame source's snapshot before a command — goes on exactly as the
engine it was taken from would have, whatever that engine does after; it shares only what no frame
changes (the figure, the plan, the solvers' tables, the kernels)."""

import copy

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.locomotion.engine import Engine

SHIPPED = ["servo_quadruped", "hexapod", "insect14", "biped", "poda_quadruped"]


def frames(engine, n):
    out = []
    for _ in range(n):
        f = engine.step()
        out.append(np.concatenate([f.q, f.body_in_world.ravel(), f.feet_in_world.ravel(), f.residual_m]))
    return np.array(out)


@pytest.mark.parametrize("name", SHIPPED)
def test_a_snapshot_walks_on_as_the_untouched_engine(name):
    fig = load_figure(name)
    untouched, live = Engine(fig, path="circle:1.5"), Engine(fig, path="circle:1.5")
    frames(untouched, 90)
    frames(live, 90)                               # mid-block: the block computed ahead is in the copy
    snapshot = copy.deepcopy(live)
    for command, then in ((dict(speed=0.7 * live.gait.speed_mps), 20),   # the original goes on: the copy
                          (dict(gait="trot" if name != "biped" else "run"), 80),   # must not see it
                          (dict(path="straight:2.0"), 10)):
        try:
            live.command(**command)
        except PodaError:
            pass
        frames(live, then)
    np.testing.assert_allclose(frames(snapshot, 200), frames(untouched, 200), rtol=0, atol=1e-12)
    assert snapshot.events == untouched.events and snapshot.event_counts == untouched.event_counts


def test_a_snapshot_taken_then_commanded_is_independent_of_the_original():
    """Both ways: commanding the copy leaves the original as an untouched engine."""
    fig = load_figure("servo_quadruped")
    untouched, live = Engine(fig), Engine(fig)
    frames(untouched, 70)
    frames(live, 70)
    trial = copy.deepcopy(live)
    trial.command(period=1.2 * trial.gait.period_s)
    frames(trial, 100)
    np.testing.assert_allclose(frames(live, 150), frames(untouched, 150), rtol=0, atol=1e-12)


def test_the_copy_shares_the_figure_and_tables_not_the_state():
    fig = load_figure("hexapod")
    live = Engine(fig)
    frames(live, 10)
    snap = copy.deepcopy(live)
    assert snap.figure is fig and snap.plan is live.plan
    assert snap._solver.dh is live._solver.dh and snap._solver._wm is not live._solver._wm
    assert snap.body.kernels is live.body.kernels
    assert snap.schedule is not live.schedule and snap.footholds is not live.footholds
    assert snap.q is not live.q and np.array_equal(snap.q, live.q)


def test_the_copy_shares_the_values_no_frame_changes_and_they_are_read_only():
    """The legs' cycles, states, changes and the block computed ahead are never changed once made: a
    copy (the trial before every command) shares them instead of rebuilding hundreds of objects; their
    arrays are read-only, so sharing cannot leak a write from one engine to the other."""
    live = Engine(load_figure("hexapod"))
    frames(live, 70)                                 # mid-block: a block and its changes are held
    snap = copy.deepcopy(live)
    assert snap._block is live._block and snap._block.changes
    assert all(a is b for a, b in zip(snap.footholds.states, live.footholds.states))
    assert snap.schedule._cycles[0][-1] is live.schedule._cycles[0][-1]
    assert snap.footholds.states is not live.footholds.states
    assert all(a is not b for a, b in zip(snap.schedule._cycles, live.schedule._cycles))   # each leg's list its own
    for s in live.footholds.states:
        arrays = [s.foot_w] if hasattr(s, "foot_w") else [s.foothold_w, s.transfer.A, s.transfer.B]
        for a in arrays:
            with pytest.raises(ValueError, match="read-only"):
                a[0] = 0.0


def test_a_walk_given_a_command_in_every_block_forgets_its_past_as_one_without():
    """A command within every block hands the frames out of adopted blocks; the past the engine keeps (the
    body's stored poses) stays two periods and two frames, as without commands (it once grew by every frame:
    RSS +140 MiB over 10⁵ frames with a command every 100)."""
    eng = Engine(load_figure("servo_quadruped"))
    v = eng.gait.speed_mps
    commands = [dict(turn_rate_dps=8.0), dict(speed=0.9 * v), dict(turn_rate_dps=0.0), dict(speed=v)]
    past = []
    for k in range(6000):
        if k % 50 == 49:
            eng.command(**commands[(k // 50) % 4])
        eng.step()
        if k % 1000 == 999:
            past.append(eng.index - eng.body._poses.base)        # frames of the past stored
    assert max(past) <= 4 * eng._kept_frames(), past             # bounded (amortized drops), not growing
    assert past[-1] <= max(past[:3]), past
