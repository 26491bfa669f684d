"""Live changes are safe (issue 14, item 3).

The walk on the engine alone: random sequences of walk commands — a gait (the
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

Live sessions through the performer (poda_hw.live.performer, the live frame source): random sequences
of commands — gait, period, speed, turn, path, stop, start, the figure's postures (with or without
seconds) and, for a
figure with a chain that is not a leg, look (a point or release) — put in the performer's inbox at
random frames, the frames pulled from it, on every shipped figure. Its block check is the joint speed
limit: the shipped rig's servos (`SpeedCheck(Safety(rig, rate))`: servo_quadruped on dxl_quadruped,
hexapod on ax_hexapod), the engine's `joint_speed_rad_s` for the figures with no rig (LIMIT_RAD_S). On every frame
handed out, besides the invariants above (a posture's planted feet are its contact: they count for
slip; the body height may also be anywhere between standing and the figure's posture heights), no joint
moves faster than its limit: |Δq| · rate ≤ the servo's max_speed_rad_s on the angles the stream sends
(clamped to the rig's limits), or ≤ joint_speed_rad_s. The frames never end on their own (a walk the
check refuses comes to the performer's controlled stop), and a fair share of the commands take effect.

PODA_PROPERTY_EXAMPLES=N runs N sequences per figure and body model, and N live sessions per figure
(default 10: 150 in all, over the five shipped figures; 20 under PODA_FUZZ_FULL=1, tests/depth.py) —
e.g. `PODA_PROPERTY_EXAMPLES=500 pytest tests/test_live_property.py` for a longer run (the bench).
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from poda_hw.bridge.rig import load_rig
from poda_hw.bridge.safety import Safety
from poda_hw.errors import PodaError
from poda_hw.figure.loader import load_figure
from poda_hw.live.commands import Command
from poda_hw.live.inbox import Inbox
from poda_hw.live.performer import Performer, SpeedCheck
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.gait import NAMES, gait_pattern
from tests.depth import FULL

ROOT = Path(__file__).resolve().parents[1]
FIGURES = sorted(ROOT.glob("configs/figures/*.toml"))
#: the shipped rig of a figure (its servos' speeds are the session's limits)
RIGS = {"servo_quadruped": "dxl_quadruped", "hexapod": "ax_hexapod"}
EXAMPLES = int(os.environ.get("PODA_PROPERTY_EXAMPLES", "20" if FULL else "10"))
TOL_M = 1e-4
#: frames between commands, and walked after the last
GAP_FRAMES = (0, 220)
TAIL_FRAMES = 150
#: gait periods walked after the last command when the walk then turns (a steered turn, a curved path): its
#: yaw settles over several, and a turn that went out of reach did so 3–10 periods after its command
#: (docs/performance.md, "A turning walk's steady state")
TURN_TAIL_PERIODS = 12 if FULL else 4

#: the joint speed limit (rad/s) of a figure with no shipped rig, its engine's joint_speed_rad_s in a
#: session. Not the engine's default (3 rad/s): the walk is not planned under joint_speed_rad_s, and
#: every shipped figure's default walk is faster than that (peaks: biped 11.5, poda_quadruped 12.4,
#: insect14 5.8 rad/s), so a performer checking it refuses the first block and the stop too. A fast
#: hobby servo's speed (0.075 s / 60° ≈ 14 rad/s; insect14: 0.15 s / 60° ≈ 7 rad/s).
LIMIT_RAD_S = {"biped": 14.0, "poda_quadruped": 14.0, "insect14": 7.0}

_engines: dict[tuple[str, bool, float | None], Engine] = {}


def _engine(path: Path, kinematic: bool, limit_rad_s: float | None = None) -> Engine:
    """A fresh engine at frame 0 (a copy of one built once: the construction's pre-flight is slow),
    every joint's speed limit limit_rad_s (None: the engine's default)."""
    key = (str(path), kinematic, limit_rad_s)
    if key not in _engines:
        fig = load_figure(path)
        speeds = None if limit_rad_s is None else np.full(fig.n_joints, limit_rad_s)
        _engines[key] = Engine(fig, kinematic=kinematic, joint_speed_rad_s=speeds)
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


def _tail(eng: Engine, frames: int) -> int:
    """Frames to walk after the last command: `frames`, or TURN_TAIL_PERIODS gait periods when the walk turns."""
    if eng.turn_rate_dps == 0.0 and eng.plan.max_curvature_per_m == 0.0:
        return frames
    return max(frames, int(math.ceil(TURN_TAIL_PERIODS * eng.gait.period_s * eng.rate_hz)))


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
        _check_frames(eng, _tail(eng, TAIL_FRAMES), prev)
        assert eng.event_counts["unreachable"] == 0

    run()
    total = counts["taken"] + counts["refused"]
    assert counts["taken"] >= 0.25 * total, f"only {counts['taken']} of {total} commands took effect"


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="the long variant (2-4 s a figure): PODA_FUZZ_FULL=1")
@pytest.mark.parametrize("figure_path", FIGURES, ids=[p.stem for p in FIGURES])
def test_the_fastest_turn_taken_up_to_the_yaw_limit_stays_safe_long_after(figure_path):
    """The first turn taken of ±1, ±0.6, ±0.3, ±0.1 × the fastest the yaw follows at the figure's period
    (`WalkPlan.check_turn`), from frame 37 on the dynamics, walks 2 × TURN_TAIL_PERIODS periods with every
    frame safe and no 'unreachable' event (the hole: a turn taken, out of reach 25 s later)."""
    base = _engine(figure_path, False)
    most = math.degrees(base.plan.max_turn_per_period_rad) / base.gait.period_s / 1.01
    for w in most * np.array([1.0, -1.0, 0.6, -0.6, 0.3, -0.3, 0.1, -0.1]):
        eng = _engine(figure_path, False)
        prev = _check_frames(eng, 37, None)
        try:
            eng.command(turn_rate_dps=float(w))
        except PodaError:
            continue
        _check_frames(eng, int(2 * TURN_TAIL_PERIODS * eng.gait.period_s * eng.rate_hz), prev)
        assert eng.event_counts["unreachable"] == 0
        return
    pytest.fail("no turn taken")


# -- live sessions through the performer ---------------------------------------------------------------
#: commands in a session, frames between them (and after the last)
SESSION_COMMANDS = (1, 5)
SESSION_TAIL_FRAMES = 200
#: |Δq| · rate may exceed a limit by this factor (rounding)
SPEED_TOL = 1e-9


class _EngineSpeedCheck:
    """A performer block check (poda_hw.live.performer.Check) of the engine's joint speed limits
    `limit_rad_s` (n,) at `rate_hz`: the block q (T, n) joined to the frame before it."""

    def __init__(self, limit_rad_s: np.ndarray, rate_hz: float):
        self.limit_rad_s, self.rate_hz = limit_rad_s, rate_hz

    def __call__(self, q_before, q, k0):
        rows = q if q_before is None else np.vstack([q_before[None], q])
        over = np.abs(np.diff(rows, axis=0)) * self.rate_hz > self.limit_rad_s
        if not over.any():
            return None
        t, j = np.argwhere(over)[0]
        return f"joint {j} faster than {self.limit_rad_s[j]:.2f} rad/s at frame {k0 + t + (q_before is None)}"


class _Recorder:
    """The commands the performer took: (frame, source, json)."""

    def __init__(self):
        self.rows: list[tuple[int, str, str]] = []

    def add_command(self, k, source, text):
        self.rows.append((k, source, text))


def _session_commands(fig, v0: float, p0: float, aims: bool):
    """Commands (a list of `Command`, put in the inbox at once): the walk's (gait, period — within
    0.8..1.25 of the walk's p0 — speed, turn, both, path), stop, start, postures, look."""
    speed, turn = st.floats(0.0, 2.0 * max(v0, 0.01)), st.floats(-45.0, 45.0)
    paths = st.one_of(st.just("straight"), st.builds(lambda r: f"circle:{r:.2f}", st.floats(0.3, 3.0)),
                      st.builds(lambda r: f"eight:{r:.2f}", st.floats(0.5, 3.0)))
    walk = st.one_of(speed.map(lambda v: [Command.make("speed", v)]), turn.map(lambda w: [Command.make("turn", w)]),
                     st.tuples(speed, turn).map(lambda vw: [Command.make("speed", vw[0]), Command.make("turn", vw[1])]),
                     paths.map(lambda p: [Command.make("path", p)]))
    gait = st.sampled_from(_gaits(fig)) \
        .map(lambda g: [Command.make("gait", g)])
    period = st.floats(0.8, 1.25).map(lambda x: [Command.make("period", x * p0)])
    seconds = st.one_of(st.none(), st.floats(0.1, 3.0))
    posture = st.builds(lambda n, s: [Command.make("posture", n, s)], st.sampled_from(sorted(fig.postures)), seconds)
    kinds = [walk, gait, period, st.just([Command.make("stop")]), posture, st.just([Command.make("start")])]
    if aims:
        point = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0, 0.6))
        kinds.append(st.one_of(st.just([Command.make("look")]), point.map(lambda p: [Command.make("look", *p)])))
    return st.one_of(*kinds)


def _stop_and_start(eng: Engine) -> list[tuple[int, list[Command]]]:
    """A stop, and a start once standing."""
    stand_frames = int(np.ceil(eng.stop_time_bound_s() * eng.rate_hz)) + 10
    return [(20, [Command.make("stop")]), (stand_frames, [Command.make("start")])]


def _takeable_gait(path: Path, limit_rad_s: float | None, check) -> str | None:
    """Another gait the performer (its joint-speed `check` included) takes a second after a stop and a
    start, as `_must_take` plays it (insect14 has none: its pronk is out of reach)."""
    base = _engine(path, False, limit_rad_s)
    for g in _gaits(base.figure):
        if g == base.gait.name:
            continue
        lines: list[str] = []
        performer = Performer(_engine(path, False, limit_rad_s), inbox := Inbox(), check, say=lines.append)
        for gap, batch in [*_stop_and_start(base), (int(base.rate_hz), [Command.make("gait", g)]),
                           (SESSION_TAIL_FRAMES, [])]:
            for _ in range(gap):
                next(performer)
            for c in batch:
                inbox.put(c, "test")
        if not any(line.startswith("refused gait") for line in lines):
            return g
    return None


def _must_take(eng: Engine, other: str | None) -> list[tuple[int, list[Command]]]:
    """A session every figure's performer takes whole (the random ones need not play each kind): a stop,
    a start once standing, a change to another gait `other` (where there is one: `_takeable_gait`), a
    look where the figure aims."""
    out = _stop_and_start(eng)
    if other is not None:
        out.append((int(eng.rate_hz), [Command.make("gait", other)]))
    return out + ([(20, [Command.make("look", 0.5, 0.0, 0.3)])] if eng.aim.chains else [])


def _must_play(eng: Engine) -> list[tuple[int, list[Command]]]:
    """A session that plays (takes or refuses) a period and each posture of the figure, the kinds the
    test asserts were played, whatever the random sessions drew."""
    out = [(60, [Command.make("period", 1.1 * eng.gait.period_s)])]
    return out + [(60, [Command.make("posture", name, 1.0)]) for name in sorted(eng.figure.postures)]


class _Limits:
    """The joint speed invariant on frames handed out: on a rig the goal ticks its servos receive
    against their slew caps (bridge/safety.py: the servos' max speeds), else the engine's
    joint_speed_rad_s."""

    def __init__(self, eng: Engine, rig_name: str | None):
        if rig_name is None:
            self.joint = np.arange(eng.figure.n_joints)
            self.lo = np.full(len(self.joint), -np.inf)
            self.hi = np.full(len(self.joint), np.inf)
            self.limit = eng.joint_speed_rad_s
        else:
            rig = load_rig(ROOT / "configs" / "rigs" / f"{rig_name}.toml")
            self.safety = Safety(rig, eng.rate_hz)
        self.rig_name = rig_name
        self.rate_hz = eng.rate_hz

    def speed(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """The fastest joint between two frames, as a fraction of its limit: on a rig, what its servos
        receive — the goal ticks (the angles clamped to the rig's limits, rounded) per frame against
        each servo's slew cap (its max speed in ticks a frame); else |Δq| · rate against the engine's."""
        if self.rig_name is None:
            return float(np.max(np.abs(q1[self.joint] - q0[self.joint]) * self.rate_hz / self.limit))
        sf = self.safety

        def ticks(q):
            qs = np.clip(np.asarray(q)[sf.joint], sf.lo_rad, sf.hi_rad)
            return np.clip(np.rint(sf.rig.servo_ticks(qs)), sf.lo, sf.hi)
        return float(np.max(np.abs(ticks(q1) - ticks(q0)) / sf.cap))


def _posture_heights(fig) -> tuple[float, float]:
    """The lowest and highest body height offsets (m) of standing and the figure's postures."""
    h = [0.0] + [p.height_m for p in fig.postures.values()]
    return min(h), max(h)


def _check_frame(f, eng: Engine, prev, limits: _Limits, posture_m: tuple[float, float]):
    """Frame f (pulled from a performer whose engine is `eng`, after `prev`: the frame before or None)
    against the invariants."""
    assert np.all(f.feet_in_world[:, 2] >= eng.foot_radius - TOL_M), f"frame {f.index}: a foot underground"
    assert f.residual_m.max() <= TOL_M, f"frame {f.index}: IK residual {f.residual_m.max():.2e} m"
    lo, hi = eng.checked_height_m
    z = f.body_in_world[2, 3] - eng.height_m
    assert min(lo[0], posture_m[0]) - TOL_M <= z <= max(hi[0], posture_m[1]) + TOL_M, \
        f"frame {f.index}: body height {z:+.4f} m outside [{lo[0]:+.4f}, {hi[0]:+.4f}] and the postures'"
    if prev is None:
        return
    assert f.index == prev.index + 1
    held = prev.contact & f.contact
    slip = np.linalg.norm(f.feet_in_world[held] - prev.feet_in_world[held], axis=1)
    assert slip.size == 0 or slip.max() <= TOL_M, f"frame {f.index}: support slip {slip.max():.2e} m"
    fastest = limits.speed(prev.q, f.q)
    assert fastest <= 1 + SPEED_TOL, f"frame {f.index}: a joint at {fastest:.3f} × its speed limit"


@pytest.mark.slow
@pytest.mark.parametrize("figure_path", FIGURES, ids=[p.stem for p in FIGURES])
def test_random_live_sessions_through_the_performer_keep_every_frame_safe(figure_path):
    rig_name, limit_rad_s = RIGS.get(figure_path.stem), LIMIT_RAD_S.get(figure_path.stem)
    base = _engine(figure_path, False, limit_rad_s)
    fig = base.figure
    limits = _Limits(base, rig_name)
    check = (SpeedCheck(Safety(load_rig(ROOT / "configs" / "rigs" / f"{rig_name}.toml"), base.rate_hz))
             if rig_name is not None else _EngineSpeedCheck(base.joint_speed_rad_s, base.rate_hz))
    posture_m = _posture_heights(fig)
    counts: Counter[str] = Counter()
    kinds: Counter[str] = Counter()          # the kinds of the commands taken
    tried: Counter[str] = Counter()          # the kinds of the commands refused
    cmds = _session_commands(fig, base.gait.speed_mps, base.gait.period_s, bool(base.aim.chains))
    other = _takeable_gait(figure_path, limit_rad_s, check)
    sequences = st.lists(st.tuples(st.integers(*GAP_FRAMES), cmds),
                         min_size=SESSION_COMMANDS[0], max_size=SESSION_COMMANDS[1])

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(sequence=sequences)
    @example(sequence=_must_take(base, other))
    @example(sequence=_must_play(base))
    def run(sequence):
        eng, inbox, recorder, lines = _engine(figure_path, False, limit_rad_s), Inbox(), _Recorder(), []
        performer = Performer(eng, inbox, check, recorder=recorder, say=lines.append)
        prev = None
        for gap, batch in [*sequence, (SESSION_TAIL_FRAMES, [])]:
            for _ in range(gap):
                f = next(performer)      # StopIteration: the frames ended on their own (fails the test)
                _check_frame(f, performer.engine, prev, limits, posture_m)
                prev = f
            for c in batch:
                inbox.put(c, "test")
        taken = sum(source == "test" for _, source, _ in recorder.rows)
        assert taken + sum(line.startswith("refused") for line in lines) == sum(len(b) for _, b in sequence)
        assert all("\n" not in line for line in lines)
        counts["taken"] += taken
        kinds.update(json.loads(text)[0] for _, source, text in recorder.rows if source == "test")
        tried.update(line.split()[1] for line in lines if line.startswith("refused"))
        counts["refused"] += performer.refused
        counts["stopped by the performer"] += sum(source == "performer" for _, source, _ in recorder.rows)
        counts["sequences"] += 1

    run()
    total = counts["taken"] + counts["refused"]
    print(f"{figure_path.stem}: {dict(counts)}, taken: {dict(kinds)}, refused: {dict(tried)}")
    assert counts["taken"] >= 0.25 * total, f"only {counts['taken']} of {total} commands took effect"
    want = ({"stop", "start"} | ({"gait"} if other is not None else set())
            | ({"look"} if base.aim.chains else set()))
    assert want <= set(kinds), f"no {', '.join(sorted(want - set(kinds)))} took effect"
    played = {"posture", "period"}                # taken or refused (biped's periods: all refused)
    assert played <= set(kinds) | set(tried), f"no {', '.join(sorted(played - set(kinds) - set(tried)))} played"
