"""Schedule: support in blocks (eq. 9), cycle windows for the compiled kernels, across gait shifts."""

import numpy as np

from poda_hw.compiled.body_kernels import EPS_S
from poda_hw.locomotion.gait import named_gait
from poda_hw.locomotion.schedule import Schedule

QUAD_NAMES = ["lf", "rf", "lh", "rh"]
QUAD = np.array([[0.1, 0.05, 0], [0.1, -0.05, 0], [-0.1, 0.05, 0], [-0.1, -0.05, 0]])


def walk(**timing):
    return named_gait("walk", QUAD, QUAD_NAMES, speed_mps=0.2, stroke_m=0.08, **timing)


def by_cycles(sched, times):
    """Support from `cycle_at`, leg by leg: before lift-off or from touchdown on."""
    out = np.empty((len(times), sched.n_legs), dtype=bool)
    for j, t in enumerate(times):
        for i in range(sched.n_legs):
            c = sched.cycle_at(i, t)
            out[j, i] = t < c.t_lift - EPS_S or t >= c.t_touch - EPS_S
    return out


def test_support_block_is_eq_9_on_a_regular_schedule():
    g = walk()
    sched = Schedule(g)
    t = np.arange(-300, 500) * 0.01 + 0.003            # off the phase boundaries
    np.testing.assert_array_equal(sched.support_block(t), g.in_support(t))
    np.testing.assert_array_equal(sched.support_block(t[::-1]), g.in_support(t[::-1]))
    np.testing.assert_array_equal(sched.in_support(t[17]), g.in_support(t[17:18])[0])
    np.testing.assert_array_equal(sched.leg_support(2, t), g.in_support(t)[:, 2])


def test_support_block_follows_a_gait_shift():
    sched = Schedule(walk())
    t = np.arange(0, 1200) * 0.01
    sched.support_block(t[:400])                        # cached cycles from before the shift
    trot = named_gait("trot", QUAD, QUAD_NAMES, speed_mps=0.2, stroke_m=0.08)
    sched.shift(trot, 2.5)
    got = sched.support_block(t)
    np.testing.assert_array_equal(got, by_cycles(sched, t))
    late = t > 9.0                                      # in step with the trot by then: diagonal pairs
    np.testing.assert_array_equal(got[late][:, 0], got[late][:, 3])
    np.testing.assert_array_equal(got[late][:, 1], got[late][:, 2])


def test_cycles_window_rows_are_cycle_at():
    sched = Schedule(walk())
    sched.shift(walk(period_s=1.3), 1.0)
    cyc, cnt = sched.cycles_window(-1.0, 6.0)
    for i in range(4):
        rows = cyc[i, :cnt[i]]
        assert np.all(np.diff(rows[:, 0]) > 0) and np.allclose(rows[1:, 0], rows[:-1, 3])
        for t in np.linspace(-1.0, 6.0, 71):
            c = sched.cycle_at(i, t)
            r = np.searchsorted(rows[:, 0], t + EPS_S, side="right") - 1
            assert tuple(rows[r]) == (c.t_mid, c.t_lift, c.t_touch, c.t_next)
    assert sched.cycles_window(0.0, 5.0)[0] is cyc      # kept while it covers


def test_forget_before_keeps_the_answers_after():
    sched = Schedule(walk())
    t = np.arange(500, 900) * 0.01
    expect = by_cycles(sched, t)
    sched.forget_before(4.0)
    assert all(c[0].t_next >= 4.0 for c in sched._cycles)
    np.testing.assert_array_equal(sched.support_block(t), expect)


def test_support_block_empty():
    assert Schedule(walk()).support_block([]).shape == (0, 4)


def test_a_window_made_for_later_times_still_answers_for_earlier_ones():
    g = walk()
    sched = Schedule(g)
    sched.support_block(np.arange(0, 200) * 0.01)        # kept window from the first stored cycles on
    t = -np.arange(1, 401) * 0.01 + 0.003                # then the past, made backwards
    np.testing.assert_array_equal(sched.support_block(t), g.in_support(t))
