"""How long a live command's walk-through must be (Engine.command's check of a change on a trial copy;
docs/performance.md, "How long a command's walk-through must be").

A change on a straight path with the body on it, facing along it and not turning — a speed, a straight
path, a refit there — is walked through until every leg has finished the support it is in, the transfer
from it, a support on a foothold planned under the new walk and the transfer from that one (the landing
after its second lift-off), from when the body's velocity has settled: its walk repeats itself from
there. Any other change keeps the length it had (1.25 periods of the old plan and 1.25 of the new; a
gait or period change its cross-fade, a new period and 1.25 old). The shortened walk-through must
refuse what the full one refused: commands the code before refused (the list below, with its
messages), and, on long walks of random commands, every command both checks judge.
"""

from __future__ import annotations

import copy
import math
import random

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.errors import PodaError, UnreachableError
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.footholds import Planted

TOL_M = 1e-4


def full_end(self: Engine, trial: Engine, c) -> int:
    """The walk-through's end frame before this change (the code's `_probe_end` then)."""
    old_p, new_p = self.gait.period_s, c.plan.gait.period_s
    span_s = (c.faded_s - self.index * self.dt + new_p if c.retimed else 1.25 * new_p) + 1.25 * old_p
    return self.index + int(math.ceil(span_s * self.rate_hz))


#: (figure, frame, command, message): commands the steady plan's check passed and the walk-through of the
#: code before refused (1.25 + 1.25 periods: 9cd51b2's `_probe`), with its message
REFUSED_BEFORE = [
    ("biped", 36, dict(speed=0.0184), "leg right: 0.2 mm out of reach 0.42 s into the change"),
    ("biped", 135, dict(speed=0.0128), "leg right: 0.4 mm out of reach 0.43 s into the change"),
    ("servo_quadruped", 104, dict(speed=0.0656), "leg front_right: 0.1 mm out of reach 2.09 s into the change"),
    ("servo_quadruped", 70, dict(speed=0.0747), "leg rear_right: 0.2 mm out of reach 1.63 s into the change"),
]


@pytest.mark.parametrize("name,frame,command,message", REFUSED_BEFORE,
                         ids=[f"{c[0]}-{c[1]}-{next(iter(c[2]))}" for c in REFUSED_BEFORE])
def test_a_command_the_full_walk_through_refused_is_still_refused_with_its_message(name, frame, command, message):
    eng = _walked(name, frame)
    plan = eng.plan
    with pytest.raises(UnreachableError, match=message.replace(".", r"\.")):
        eng.command(**command)
    assert eng.plan is plan


_base: dict[str, Engine] = {}


def _walked(name: str, frames: int) -> Engine:
    if name not in _base:
        _base[name] = Engine(load_figure(name))
    eng = copy.deepcopy(_base[name])
    for _ in range(frames):
        eng.step()
    return eng


def _changes(eng: Engine, k: int) -> list[list[tuple[int, str]]]:
    """Each leg's lift-offs and touchdowns at or after frame k in the blocks the engine has computed
    ahead: (frame, "lift" or "touch"), in order."""
    out: list[list[tuple[int, str]]] = [[] for _ in eng.legs]
    blocks = ([eng._block] if eng._block is not None else []) + eng._queued
    for b in blocks:
        for change in b.changes:
            if change.k >= k:
                out[change.leg].append((change.k, "lift" if isinstance(change.before, Planted) else "touch"))
    return out


@pytest.mark.parametrize("name", ["servo_quadruped", "poda_quadruped", "insect14"])
def test_a_speed_on_a_straight_path_is_walked_through_to_every_leg_s_second_landing_not_more(name, monkeypatch):
    """The kept walk-through (the engine's next blocks) holds, for every leg, the touchdown after its
    second lift-off after the command — the support it was in finished, a transfer, a support on a
    foothold planned under the new walk and the transfer from it — ends there, and before the full length."""
    eng = _walked(name, 40)
    k = eng.index
    ends: list[int] = []
    own = Engine._probe_end
    monkeypatch.setattr(Engine, "_probe_end", lambda self, trial, c: ends.append(own(self, trial, c)) or ends[-1])
    eng.command(speed=0.8 * eng.gait.speed_mps)
    end = ends[0]
    landed = []
    for leg in _changes(eng, k):
        lifts = [j for j, what in leg if what == "lift"]
        landed.append(next(j for j, what in leg if what == "touch" and j > lifts[1]))
    assert max(landed) == end - 1, (end, landed)                    # the last such landing is its last frame
    assert end < full_end(eng, eng, _Span(eng))


class _Span:
    """What `full_end` reads of a change: a speed's (not re-timed, the same period)."""

    def __init__(self, eng: Engine):
        self.plan, self.retimed, self.faded_s = eng.plan, False, 0.0


def test_a_turn_keeps_the_full_walk_through(monkeypatch):
    """A turn's yaw settles geometrically (each leg commits a share of the error at its mid-stance): no
    cycle of it repeats a checked one exactly, and servo_quadruped's turn of 23.5 deg/s from frame 100 is
    first refused 4.62 s in, in a leg's second cycle under it — the full length is kept. (The turn of
    −30.2 deg/s from frame 30 this test had, refused 5.88 s in, turns the body 76° a period: now refused
    before it is walked, `WalkPlan.check_turn`.)"""
    eng = _walked("servo_quadruped", 100)
    with pytest.raises(UnreachableError, match=r"leg front_right: 0\.2 mm out of reach 4\.62 s into the change"):
        eng.command(turn_rate_dps=23.5)


def _verdict(eng: Engine, kw: dict, end=None, monkeypatch=None) -> tuple[Engine, str | None]:
    """A copy of `eng` given the command (its walk-through ending at `end`: None, the engine's own) and
    why it was refused (None: taken)."""
    trial = copy.deepcopy(eng)
    try:
        if end is not None:
            with monkeypatch.context() as m:
                m.setattr(Engine, "_probe_end", end)
                trial.command(**kw)
        else:
            trial.command(**kw)
    except PodaError as e:
        return trial, str(e)
    return trial, None


def _safe_frames(eng: Engine, n: int) -> None:
    for _ in range(n):
        f = eng.step()
        assert f.residual_m.max() <= TOL_M, f"frame {f.index}: IK residual {f.residual_m.max():.2e} m"
        assert np.all(f.feet_in_world[:, 2] >= eng.foot_radius - TOL_M), f"frame {f.index}: a foot underground"


@pytest.mark.parametrize("name,seed", [("servo_quadruped", 1), ("biped", 2), ("hexapod", 3)])
def test_on_a_long_walk_the_shortened_walk_through_accepts_nothing_the_full_one_refuses(name, seed, monkeypatch):
    """Random speeds (now and then a straight path or a turn, which the shortened check walks through as
    long as the full one) at random frames: each judged by both walk-throughs, taken when the shortened
    one accepts it; every frame handed out stays in reach and above the ground, to three periods after
    the last."""
    rng = random.Random(seed)
    eng = _walked(name, 0)
    v0, P = eng.gait.speed_mps, eng.gait.period_s
    judged = refused = 0
    cut: list[bool] = []
    own = Engine._probe_end
    monkeypatch.setattr(Engine, "_probe_end", lambda self, trial, c: (
        end := own(self, trial, c), cut.append(end < full_end(self, trial, c)))[0])
    for _ in range(6):
        _safe_frames(eng, rng.randrange(0, int(P * eng.rate_hz)))
        r = rng.random()
        kw = dict(speed=rng.uniform(0.0, 2.0 * v0)) if r < 0.8 else (
            dict(path="straight") if r < 0.9 else dict(turn_rate_dps=rng.uniform(-20.0, 20.0)))
        _, full = _verdict(eng, kw, full_end, monkeypatch)
        taken, short = _verdict(eng, kw)
        assert not (short is None and full is not None), f"{kw}: the full walk-through refused it: {full}"
        judged += 1
        refused += short is not None
        if short is None:
            eng = taken
    _safe_frames(eng, int(3 * eng.gait.period_s * eng.rate_hz))
    assert judged - refused >= 2 and any(cut)          # and the shortened walk-through was shorter
