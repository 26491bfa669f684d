"""The live command vocabulary: every command validated when made, round-tripped through JSON, and the
inbox bounded and ordered."""

import math
import threading

import pytest

from poda_hw.errors import PodaError
from poda_hw.live.commands import KINDS, Command
from poda_hw.live.inbox import MAX_WAITING, Inbox

GOOD = [("speed", 0.1), ("turn", -30), ("gait", "trot"), ("period", 1.5), ("duty", 0.6), ("path", "circle:2"),
        ("posture", "sit"), ("posture", "sit", 2), ("posture", "sit", None), ("start",), ("stop",),
        ("estop",), ("look",), ("look", 1, 2, 0.3), ("figure", "[figure]\nname = 'x'\n")]
BAD = [("speed", math.nan), ("speed", math.inf), ("speed", -0.1), ("speed", "fast"), ("speed", True),
       ("speed", 10 ** 400), ("turn", 1e9), ("period", 0.0), ("gait", ""), ("gait", "x" * 65),
       ("gait", "a\x00b"), ("gait", 3), ("fly",), (None,), ("look", 1, 2), ("stop", 1), ("posture",),
       ("posture", "sit", -1), ("posture", "sit", 0), ("path", ""), ("duty", 0.0), ("duty", 1.0), ("duty", 1.5),
       ("figure", ""), ("figure", 3), ("figure", "#" * ((1 << 20) + 1))]


@pytest.mark.parametrize("args", GOOD, ids=str)
def test_a_valid_command_round_trips_through_json(args):
    c = Command.make(*args)
    assert c.kind == args[0] and Command.from_json(c.to_json()) == c
    assert all(isinstance(a, float) for a, given in zip(c.args, args[1:]) if isinstance(given, int | float))


@pytest.mark.parametrize("args", BAD, ids=str)
def test_a_malformed_command_is_refused_with_one_line_naming_it(args):
    with pytest.raises(PodaError) as e:
        Command.make(*args)
    assert "\n" not in str(e.value) and (str(args[0]) in str(e.value) or "unknown command" in str(e.value))


@pytest.mark.parametrize("text", ['["speed", NaN]', '["speed", 1e999]', "{}", "[]", "[[[[", '"stop"', "[" * 5000])
def test_json_that_is_not_a_command_is_refused(text):
    with pytest.raises(PodaError):
        Command.from_json(text)


def test_every_kind_has_a_valid_example():
    assert {a[0] for a in GOOD} == set(KINDS)


def test_the_inbox_keeps_order_counts_rejections_and_stays_bounded():
    box = Inbox()
    threads = [threading.Thread(target=lambda: [box.put(Command.make("speed", 0.01), "osc") for _ in range(100)])
               for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(box.take()) == 400 and box.take() == []
    for i in range(MAX_WAITING + 5):
        box.put(Command.make("turn", float(i % 700)), "osc")
    got = box.take()
    assert len(got) == MAX_WAITING and box.dropped == 5 and got[0].command.args == (5.0,)
    box.reject("osc", "/poda/speed: NaN")
    assert box.rejected_counts["osc"] == 1 and box.take() == []


def test_speed_0_is_the_controlled_stop_and_a_speed_walks_again():
    from poda_hw.live.commands import apply
    from poda_hw.locomotion.engine import Engine
    from tests.conftest import shipped_figure
    e = Engine(shipped_figure("servo_quadruped"), rate_hz=50)
    for _ in range(60):
        e.step()
    apply(e, Command.make("speed", 0.0))
    assert e.state().mode == "stopping"
    while not e.settled:
        e.step()
    apply(e, Command.make("speed", 0.02))
    assert e.state().mode in ("starting", "walking") and e.gait.speed_mps == 0.02
    x0 = e.step().body_in_world[0, 3]
    for _ in range(200):
        frame = e.step()
    assert frame.body_in_world[0, 3] > x0 + 0.01          # walking again


def test_duty_changes_the_duty_factor_keeping_the_period_and_speed_or_changes_nothing():
    import copy

    from poda_hw.live.commands import apply
    from poda_hw.locomotion.engine import Engine
    from tests.conftest import shipped_figure
    e = Engine(shipped_figure("servo_quadruped"), rate_hz=50)
    for _ in range(30):
        e.step()
    period_s, speed_mps = e.gait.period_s, e.gait.speed_mps
    apply(e, Command.make("duty", 0.8))
    assert e.gait.duty == pytest.approx(0.8) and e.gait.period_s == pytest.approx(period_s)
    assert e.gait.speed_mps == pytest.approx(speed_mps) and e.gait.name == "walk"
    before = copy.deepcopy(e)
    with pytest.raises(PodaError):
        apply(e, Command.make("duty", 0.01))                 # a stroke no leg reaches in so short a support
    assert e.gait.duty == pytest.approx(0.8)
    assert (e.step().q == before.step().q).all()              # refused: the engine exactly as it was
