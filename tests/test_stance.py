"""The controlled stop and the walk off again (Engine.stop / Engine.start, locomotion.stance)."""

import copy

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError
from poda_hw.figure.loader import resolve_figure
from poda_hw.locomotion.engine import Engine
from tests.depth import FULL

SLIP_M = 1e-4          # support slip, as the walk's own (issue 14)
REF_M = 1e-3           # feet at their reference positions once settled
GROUND_M = 1e-4
#: the random sessions' seeds per figure: 0-2 by default (both body models: seeds 0 and 2 draw the
#: kinematic body, 1 the dynamics), 0-6 under PODA_FUZZ_FULL=1 (tests/depth.py); the sessions that once
#: failed are kept as tests of their own (test_a_second_stop_soon_after_a_start_..., seed 6)
SESSION_SEEDS = range(7) if FULL else range(3)


def _figure(name):
    return load_figure(resolve_figure(name))


class Watch:
    """Frames of an engine with the worst support slip and the lowest foot seen."""

    def __init__(self, eng):
        self.eng, self.prev = eng, None
        self.slip = self.low = 0.0

    def step(self):
        f = self.eng.step()
        if self.prev is not None:
            both = self.prev.contact & f.contact
            if both.any():
                self.slip = max(self.slip, float(np.abs(f.feet_in_world[both] - self.prev.feet_in_world[both]).max()))
        self.low = min(self.low, float((f.feet_in_world[:, 2] - self.eng.foot_radius).min()))
        self.prev = f
        return f

    def run(self, n):
        for _ in range(n):
            self.step()
        return self.prev


def _reference_error(eng, f):
    """Largest horizontal distance (m) of a foot from its reference under the body of frame f (moved
    with the centre of mass on a bend, poda_hw.locomotion.centred, as eq. 11's footholds are), the
    body's sway taken out (poda_hw.locomotion.sway: it moves the body, never the feet — the biped's
    walk sways its centre of mass over the feet's centroid when it stands)."""
    T = f.body_in_world.copy()
    T[:3, 3] -= T[:3, :2] @ eng.sway.offsets(f.index, 1)[0]
    shift = T[:2, :2] @ eng.footholds.centred.offset(f.index)
    errs = []
    for i, c in enumerate(eng.legs):
        S = T @ eng.bend.offset(f.index, c.parent)
        ref = S[:2, :3] @ c.reference_in_parent + S[:2, 3] + shift
        errs.append(np.linalg.norm(ref - f.feet_in_world[i, :2]))
    return max(errs)


CASES = [(name, {}) for name in ("servo_quadruped", "poda_quadruped", "biped", "hexapod", "insect14")] + [
    ("servo_quadruped", {"gait": "trot"}), ("poda_quadruped", {"gait": "trot"}), ("biped", {"gait": "wave"}),
    ("servo_quadruped", {"path": "circle"}), ("poda_quadruped", {"path": "circle"}),
    ("servo_quadruped", {"kinematic": True}), ("biped", {"kinematic": True, "path": "circle"}),
]


@pytest.mark.parametrize("name,kw", [pytest.param(n, kw, id=f"{n}-{'-'.join(f'{k}={v}' for k, v in kw.items())}",
                                                  marks=() if j == 0 else pytest.mark.slow)
                                     for j, (n, kw) in enumerate(CASES)])
def test_stop_settles_within_its_bound_and_walks_off_again(name, kw):
    eng = Engine(_figure(name), **kw)
    w = Watch(eng)
    w.run(150)
    bound = eng.stop_time_bound_s()
    eng.stop()
    k0 = eng.index
    while not eng.settled:
        w.step()
        assert (eng.index - k0) * eng.dt <= bound, f"not settled within the bound {bound:.2f} s"
    assert eng.stop_time_bound_s() == 0.0
    f = w.run(30)
    assert f.contact.all()
    assert _reference_error(eng, f) <= REF_M
    T = f.body_in_world
    assert abs(T[2, 3] - eng.height_m) < 1e-9                       # the bounce faded: standing height
    assert np.allclose(w.run(10).body_in_world, T, atol=1e-12)      # at rest
    assert w.slip <= SLIP_M and w.low >= -GROUND_M
    eng.start()
    assert not eng.stopping
    stepping = [not w.step().contact.all() for _ in range(300)]
    assert any(stepping)                                           # the legs walk again
    assert np.hypot(*(w.prev.body_in_world[:2, 3] - T[:2, 3])) > 0.5 * eng.gait.speed_mps
    assert w.slip <= SLIP_M and w.low >= -GROUND_M
    assert eng.event_counts["unreachable"] == 0


def _frames(eng, n):
    return [(f.q.copy(), f.body_in_world.copy()) for f in eng.run(n * eng.dt)]


def _same(a, b):
    return all(np.allclose(x[0], y[0], atol=1e-12) and np.allclose(x[1], y[1], atol=1e-12) for x, y in zip(a, b))


def test_stop_and_start_are_idempotent_and_deepcopy_keeps_working():
    fig = _figure("servo_quadruped")
    a, b = Engine(fig), Engine(fig)
    _frames(a, 77), _frames(b, 77)
    a.start()                                                     # walking: nothing to do
    assert _same(_frames(a, 50), _frames(b, 50))
    a.stop(), b.stop()
    _frames(a, 20), _frames(b, 20)
    a.stop()                                                      # already stopping: nothing to do
    c, d = copy.deepcopy(a), copy.deepcopy(b)
    assert _same(_frames(a, 40), _frames(b, 40))
    assert _same(_frames(c, 40), _frames(d, 40))
    a.start(), b.start()
    a.start()
    assert _same(_frames(a, 400), _frames(b, 400))


def test_start_while_stopping_waits_until_settled():
    eng = Engine(_figure("poda_quadruped"))
    w = Watch(eng)
    w.run(120)
    eng.stop()
    w.run(10)
    eng.start()
    assert not eng.stopping and not eng.settled
    w.run(400)
    assert w.slip <= SLIP_M and w.low >= -GROUND_M
    assert eng.event_counts["unreachable"] == 0


def test_state_follows_the_stop_and_the_start():
    eng = Engine(_figure("servo_quadruped"))
    _frames(eng, 10)
    s = eng.state()
    assert (s.mode, s.gait, s.posture, s.turn_rate_dps) == ("walking", eng.gait.name, None, 0.0)
    assert s.speed_mps == eng.gait.speed_mps > 0
    eng.stop()
    assert eng.state().mode == "stopping" and eng.state().speed_mps == 0.0
    while not eng.settled:
        eng.step()
    assert eng.state().mode == "standing"
    eng.start()
    assert eng.state().mode == "walking" and eng.state().speed_mps == eng.gait.speed_mps


def _random_session(name, seed, n_ops=8):
    """Stops, starts, postures, speed changes (and look-ats on a figure with a neck) at random frames:
    (worst support slip, lowest foot)."""
    fig = _figure(name)
    rng = np.random.default_rng(seed)
    eng = Engine(fig, kinematic=bool(rng.integers(2)))
    ops = ["stop", "start", "rest", "sit", "stand", "speed"] + (["look", "unlook"] if eng.aim.chains else [])
    w = Watch(eng)
    for _ in range(n_ops):
        w.run(int(rng.integers(1, 250)))
        op = ops[int(rng.integers(len(ops)))]
        if op in ("stop", "start", "rest"):
            getattr(eng, op)()
        elif op in ("sit", "stand"):
            eng.posture(op)
        elif op == "speed":
            eng.command(speed=float(rng.uniform(0.3, 1.0)) * eng.gait.speed_mps)
        else:
            eng.look_at([3.0, 1.0, 0.5] if op == "look" else None)
    w.run(200)
    return w.slip, w.low


@pytest.mark.slow
@pytest.mark.parametrize("name,seed", [(n, s) for n in ("servo_quadruped", "poda_quadruped", "hexapod")
                                       for s in SESSION_SEEDS])
def test_random_sessions_never_slip_nor_sink(name, seed):
    slip, low = _random_session(name, seed)
    assert slip <= SLIP_M and low >= -GROUND_M


@pytest.mark.slow
def test_a_second_stop_soon_after_a_start_keeps_the_frames_it_needs():
    """A posture asked shortly after walking off again (seed 6 once asked the walking model for frames
    from before it took over)."""
    eng = Engine(_figure("poda_quadruped"))
    w = Watch(eng)
    w.run(135)
    eng.posture("stand")
    w.run(270)
    eng.start()
    w.run(160)
    eng.posture("sit")
    w.run(300)
    assert w.slip <= SLIP_M and w.low >= -GROUND_M


@pytest.mark.parametrize("kinematic", [False, True], ids=["dynamics", "kinematic"])
def test_a_start_right_after_a_stop_keeps_the_frames_before_the_stop(kinematic):
    """poda_quadruped's spine bend is computed in chunks from a multiple of the block: after a stop at
    frame 1 and a start, the next block asks the body for frame 0 again — the model that walked before
    the stop must still answer it (it once raised IndexError "frames 0..0 are not stored", the walking
    model having been restarted in place), also after a second stop and start."""
    eng = Engine(_figure("poda_quadruped"), kinematic=kinematic)
    w = Watch(eng)
    w.step()
    eng.stop()
    eng.start()
    w.run(80)
    eng.stop()
    eng.start()
    w.run(400)
    assert w.slip <= SLIP_M and w.low >= -GROUND_M
    assert eng.event_counts["unreachable"] == 0
    assert np.hypot(*w.prev.body_in_world[:2, 3]) > 0.5 * eng.gait.speed_mps      # it walked off


@pytest.mark.parametrize("name,before,command", [("biped", 27, {"path": "straight"}), ("hexapod", 0, {"speed": 0.0}),
                                                 ("hexapod", 10, {"speed": 0.05})])
def test_a_walk_commanded_while_stopping_is_checked_for_the_bounce_a_start_brings_back(name, before, command):
    """A walk command taken while stopping was checked against the stop's fading heights; `start`
    then brought the walk's bounce back, ~0.5 mm above `checked_height_m` (biped at frame 227,
    hexapod at 182). The heights checked now hold the walk's, so the body stays inside them."""
    eng = Engine(_figure(name))
    eng.stop()
    w = Watch(eng)
    w.run(before)
    eng.command(**command)
    eng.start()
    lo, hi = eng.checked_height_m
    for _ in range(600):
        z = w.step().body_in_world[2, 3] - eng.height_m
        assert lo[0] - 1e-9 <= z <= hi[0] + 1e-9, f"frame {w.prev.index}: body height {z * 1000:+.2f} mm"
    assert w.slip <= SLIP_M and w.low >= -GROUND_M


def test_a_speed_the_walk_cannot_reach_is_refused_while_stopping_as_while_walking():
    """biped at 0.125 m/s: out of the legs' reach under its bounce — refused when walking, and now also
    while stopping (it was taken against the stop's fading heights, and walked after a start)."""
    walking, stopping = Engine(_figure("biped")), Engine(_figure("biped"))
    stopping.stop()
    _frames(walking, 27), _frames(stopping, 27)
    for eng in (walking, stopping):
        plan = eng.plan
        with pytest.raises(PodaError, match="out of reach"):
            eng.command(speed=0.125)
        assert eng.plan is plan


def test_a_gait_change_while_starting_turns_nothing_before_the_walk_resumes():
    """servo_quadruped: stop, a speed (start), a path and then a gait while still starting (the live
    session shrunk by the property test): the gait change moved a leg's mid-stance before the first
    frame the walking model computes, whose yaw then asked for the body's velocity there — IndexError
    "body velocity asked outside the computed frames", not a PodaError."""
    eng = Engine(_figure("servo_quadruped"))
    eng.stop()
    eng.command(speed=1e-4)
    eng.start()
    eng.command(path="straight")
    eng.command(gait="trot")
    w = Watch(eng)
    w.run(600)
    assert w.slip <= SLIP_M and w.low >= -GROUND_M
    assert eng.gait.name == "trot" and eng.event_counts["unreachable"] == 0
