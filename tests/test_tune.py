"""`poda tune`: the seeded search, the bar and score, the [gaits.NAME] walk settings it writes (and the
engine honours), the file written with its comments kept and a backup, the checks before a
preview — and, in physics, the servo quadruped's trot at the library's defaults (duty 0.5, 1 s: 80 %
of the distance) tuned until it meets the physics table's bar."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.cli import main
from poda_hw.cli._gaitwrite import with_gait, writable_target, write_gait
from poda_hw.errors import ConfigError, PodaError
from poda_hw.figure.loader import resolve_figure
from poda_hw.locomotion.engine import Engine

pytestmark = pytest.mark.sim

SQ = resolve_figure("servo_quadruped")


def library_trot(tmp_path: Path) -> Path:
    """The servo quadruped with its [gaits.trot] removed: the library's trot, duty 0.5 at 1 s."""
    import tomlkit
    doc = tomlkit.parse(SQ.read_text())
    del doc["gaits"]["trot"]
    out = tmp_path / "servo_quadruped.toml"
    out.write_text(tomlkit.dumps(doc))
    return out


def report(ratio=1.0, heading=1.0, path_heading=1.0, upright=0.99, fell=False) -> dict:
    return {"distance_m": ratio, "commanded_distance_m": 1.0, "heading_error_deg": heading,
            "path_heading_error_deg": path_heading, "min_upright": upright, "fell": fell}


# -- the search ---------------------------------------------------------------------------------
def test_latin_hypercube_puts_one_point_in_every_stratum_of_every_axis():
    from poda_hw.sim.search import latin_hypercube
    u = latin_hypercube(7, 3, np.random.default_rng(1))
    assert u.shape == (7, 3)
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 7).astype(int)) == list(range(7))


def test_search_is_deterministic_for_a_seed_and_adapts_its_step():
    from poda_hw.sim.search import GROW, SHRINK, SIGMA0, Search

    def run(seed):
        s = Search([0.5, 0.5], n_init=3, seed=seed)
        first = s.ask(10)
        s.tell(first, [None, 1.0, 2.0, 0.5])          # the start refused; the LHS's second point best
        assert np.array_equal(s.best, first[2]) and s.sigma == SIGMA0
        props = s.ask(10)
        s.tell(props, [0.0] * len(props))              # no better: the step shrinks
        assert s.sigma == pytest.approx(SIGMA0 * SHRINK)
        more = s.ask(2)
        s.tell(more, [3.0, None])                      # better: it grows
        assert s.sigma == pytest.approx(SIGMA0 * SHRINK * GROW) and np.array_equal(s.best, more[0])
        return np.array(first + props + more)
    a, b = run(3), run(3)
    assert np.array_equal(a, b) and not np.array_equal(a, run(4))
    assert np.array_equal(a[0], [0.5, 0.5]) and np.all((a >= 0) & (a <= 1))


def test_knobs_map_the_cube_onto_a_box_around_the_start():
    from poda_hw.sim.tune import space_around
    start = {"period_s": 1.0, "duty": 0.5, "stroke_m": 0.056, "step_height_m": 0.028, "step_lift": 0.2,
             "step_land": 0.2}
    space = space_around(start, own_steps=False)
    back = space.settings(space.unit(start))
    assert back == pytest.approx(start)
    assert space.settings(np.zeros(6))["period_s"] == pytest.approx(0.6)
    assert space.settings(np.ones(6))["duty"] == pytest.approx(0.75)
    assert [k.name for k in space_around(start, own_steps=True).knobs] == ["period_s", "duty", "stroke_m"]


def test_the_bar_is_the_physics_tables():
    from poda_hw.sim.tune import meets_bar, score
    assert meets_bar(report(0.9)) and not meets_bar(report(0.899))
    assert meets_bar(report(heading=10.0)) and not meets_bar(report(path_heading=10.1))
    assert not meets_bar(report(fell=True)) and not meets_bar(report(upright=0.8))
    assert score(report(1.0, 0.0, 0.0, 1.0)) == pytest.approx(1.0)
    assert score(report(0.8)) < score(report(1.0)) and score(report(1.3)) < score(report(1.05))
    assert score(report(), of_start_speed=0.6) == pytest.approx(score(report()) - 0.1)


def test_a_rerun_jitters_each_length_by_a_millimetre_and_the_rest_by_a_percent():
    from poda_hw.cli import tune as cli
    from poda_hw.sim.tune import CONFIRM, JITTER_M, JITTER_OF, LENGTH_KNOBS, RERUNS, jittered
    assert (cli.CONFIRM, cli.RERUNS) == (CONFIRM, RERUNS)                # --help's defaults are the search's
    s = {"period_s": 0.4, "duty": 0.6, "stroke_m": 0.236, "step_height_m": 0.118, "step_lift": 0.2,
         "step_land": 0.2}
    runs = [jittered(s, np.random.default_rng(7)) for _ in range(2)] + [jittered(s, np.random.default_rng(8))]
    assert runs[0] == runs[1] and runs[0] != runs[2]
    for r in runs:
        for k, v in s.items():
            bound = JITTER_M if k in LENGTH_KNOBS else JITTER_OF * v
            assert 0.0 < abs(r[k] - v) <= bound, k


def _fake_evaluate(walk, settings, start=False):
    """A preview's outcome read off the settings: `duty` is the distance ratio, and a candidate with
    stroke_m 0.2 falls once jittered (a chaotic one); the start is out of reach."""
    from poda_hw.sim.tune import Outcome
    fell = settings["stroke_m"] != pytest.approx(0.2, abs=1e-9) and abs(settings["stroke_m"] - 0.2) < 0.002
    return Outcome(settings, report=report(settings["duty"], fell=fell), out_of_reach="far" if start else None)


def test_the_winner_is_the_best_worst_rerun_and_never_an_out_of_reach_start(monkeypatch):
    from poda_hw.sim import tune as t
    monkeypatch.setattr(t, "evaluate", _fake_evaluate)
    walk = t.Walk("f.toml", "bound", "straight:3")
    base = {"period_s": 0.4, "stroke_m": 0.1, "step_height_m": 0.1, "step_lift": 0.2, "step_land": 0.2}
    wanted = [dict(base, duty=1.0), dict(base, duty=0.99, stroke_m=0.2), dict(base, duty=0.95), dict(base, duty=0.5)]
    outcomes = t._run(walk, wanted, None, lambda o: None, start_first=True)
    assert outcomes[0].out_of_reach and not outcomes[0].writable and outcomes[1].writable
    assert [o.settings["duty"] for o in t.ranked(outcomes)] == [0.99, 0.95, 0.5]     # one preview each
    t.confirm_best(walk, outcomes, 2, 3, seed=0, executor=None, done=lambda o: None)
    assert [len(o.reruns) for o in outcomes] == [0, 3, 3, 0]
    assert outcomes[1].passes and not outcomes[1].passes_every_run and outcomes[2].passes_every_run
    best = t.ranked(outcomes)
    assert [o.settings["duty"] for o in best] == [0.95, 0.99, 0.5]
    assert best[0].worst_merit == pytest.approx(min(o.merit for o in [best[0], *best[0].reruns]))


def test_the_start_is_the_shipped_gait_and_the_shipped_bound_is_in_reach():
    """The PODA bound as shipped (0.4 s): the tuner starts there. Until its footholds took the sections'
    level axes its swinging front legs left reach there and the tempo fit took 0.31 s; now its first
    periods are in reach, so the start and `poda preview`'s walk agree (an out-of-reach start: the
    test above)."""
    from poda_hw.locomotion.tempo import out_of_reach, walks
    from poda_hw.sim.tune import Walk, candidate_engine, start_settings
    walk = Walk(str(resolve_figure("poda_quadruped")), "bound", "straight:3")
    s = start_settings(walk)
    assert (s["period_s"], s["duty"], s["stroke_m"]) == pytest.approx((0.4, 0.6, 0.236))
    engine = candidate_engine(walk, s)
    assert walks(engine) and out_of_reach(engine) is None


def test_a_figures_own_gait_the_engine_refuses_starts_where_the_tempo_fit_takes_it(tmp_path):
    from poda_hw.sim.tune import Walk, start_settings
    p = tmp_path / "q.toml"
    p.write_text(SQ.read_text() + '\n[gaits.bound]\nbase = "bound"\nperiod_s = 1.0\n')   # out of reach at 1 s
    with pytest.raises(PodaError, match="out of reach"):
        Engine(load_figure(p), gait="bound")
    s = start_settings(Walk(str(p), "bound", "straight:3"))
    assert s["period_s"] < 1.0 and Engine(load_figure(p), gait="bound", period=s["period_s"]).gait.duty == s["duty"]


# -- [gaits.NAME] walk settings ---------------------------------------------------------------------
def test_a_gait_table_sets_the_stroke_step_height_and_lift_timing(tmp_path):
    p = tmp_path / "sq.toml"
    p.write_text(SQ.read_text().replace("duty = 0.6\nperiod_s = 0.95\n", "duty = 0.6\nperiod_s = 0.95\n"
                                        "stroke_m = 0.04\nstep_height_m = 0.02\nstep_lift = 0.1\n"))
    fig = load_figure(p)
    trot = Engine(fig, gait="trot")
    assert trot.stroke_m == pytest.approx(0.04) and trot.step_height_m == pytest.approx(0.02)
    keys = [k.foot_m for k in trot.plan.steps[0].keys]
    assert keys[1] == pytest.approx([-0.02 + 0.1 * 0.04, 0, 0.014])     # 10 % of the stroke after lift-off
    assert keys[3] == pytest.approx([0.02 - 0.2 * 0.04, 0, 0.014])      # the default 20 % before touchdown
    walk, default = Engine(fig, gait="walk"), Engine(load_figure(SQ), gait="walk")
    assert walk.stroke_m == default.stroke_m and walk.step_height_m == default.step_height_m
    assert [k.foot_m.tolist() for k in walk.plan.steps[0].keys] == \
        [k.foot_m.tolist() for k in default.plan.steps[0].keys]


def test_a_lift_timing_out_of_range_is_refused_naming_the_line(tmp_path):
    p = tmp_path / "sq.toml"
    p.write_text(SQ.read_text().replace("period_s = 0.95\n", "period_s = 0.95\nstep_land = 0.6\n"))
    with pytest.raises(ConfigError, match=r"sq.toml:\d+: gaits.trot.step_land"):
        load_figure(p)


# -- writing the winner ---------------------------------------------------------------------------
SETTINGS = {"period_s": 0.7461, "duty": 0.59339, "stroke_m": 0.0305, "step_height_m": 0.0148, "step_lift": 0.15,
            "step_land": 0.27}


def test_with_gait_keeps_comments_and_replaces_the_timing():
    text = SQ.read_text()
    out = with_gait(text.replace("period_s = 0.95\n", "period_s = 0.95\nspeed_mps = 0.1\n"), "trot", SETTINGS,
                    None, "tuned")
    data = tomllib.loads(out)
    assert data["gaits"]["trot"] == {"base": "trot", "period_s": 0.7461, "duty": 0.5934, "stroke_m": 0.0305,
                                     "step_height_m": 0.0148, "step_lift": 0.15, "step_land": 0.27}
    assert data["gaits"]["walk"] == {"base": "walk", "period_s": 2.5}
    for line in text.splitlines():
        if line.startswith("#"):
            assert line in out
    new = tomllib.loads(with_gait(text, "pace", SETTINGS, "pace", "tuned"))["gaits"]
    assert new["pace"]["base"] == "pace" and new["trot"]["duty"] == 0.6
    bare = with_gait("[figure]\nname = 'x'\n", "trot", {"duty": 0.6}, "trot", "c")
    assert tomllib.loads(bare)["gaits"] == {"trot": {"base": "trot", "duty": 0.6}}


def test_write_gait_keeps_a_backup_and_refuses_the_shipped_figures(tmp_path):
    p = library_trot(tmp_path)
    before = p.read_text()
    write_gait(p, p, "trot", SETTINGS, "trot", "tuned")
    assert Path(str(p) + ".bak").read_text() == before
    assert Engine(load_figure(p), gait="trot").gait.duty == pytest.approx(0.5934)
    with pytest.raises(PodaError, match="shipped figure: give --out"):
        writable_target("servo_quadruped", None)
    assert writable_target("servo_quadruped", str(tmp_path / "x.toml")) == (SQ, tmp_path / "x.toml")


def test_cli_refusals_are_one_line_before_any_search(tmp_path, capsys):
    assert main(["tune", "servo_quadruped", "--gait", "trot"]) == 1
    assert "shipped figure" in capsys.readouterr().err
    assert main(["tune", "insect14", "--gait", "wave", "--out", str(tmp_path / "i.toml")]) == 1
    err = capsys.readouterr().err
    assert "[locomotion] period_s = 1.5 overrides" in err and len(err.strip().splitlines()) == 1
    assert main(["tune", "servo_quadruped", "--gait", "trot", "--no-write", "--budget", "0"]) == 1
    assert "--budget" in capsys.readouterr().err


def test_the_progress_bar_is_one_redrawn_line_on_a_terminal_and_nothing_on_a_pipe():
    import io

    from poda_hw.sim.video import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True
    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        bar = Progress(4, "tune", stream=stream, log=False)
        for k in range(4):
            bar.update(1, f"{k + 1}/4, best 0.9")
        bar.close()
    assert pipe.getvalue() == ""
    text = tty.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n") and text.count("\r") == 4 and "4/4, best 0.9" in text


# -- the checks before a preview ------------------------------------------------------------------
def test_candidates_out_of_reach_too_slow_or_too_fast_for_the_servos_are_refused_unsimulated():
    from poda_hw.cli.tune import servo_refusal
    from poda_hw.sim.tune import Walk, candidate_engine, evaluate
    walk = Walk(str(SQ), "trot", "straight:3", distance_m=1.0, start_speed_mps=0.1)
    base = {"period_s": 1.0, "duty": 0.6, "stroke_m": 0.056, "step_height_m": 0.028, "step_lift": 0.2,
            "step_land": 0.2}
    far = evaluate(walk, dict(base, stroke_m=0.2))
    assert far.report is None and "out of reach" in far.refused
    slow = evaluate(walk, dict(base, period_s=2.0))
    assert slow.report is None and "under 50% of the start's" in slow.refused
    rig = str(SQ.parents[1] / "rigs" / "dxl_quadruped.toml")
    fast = candidate_engine(walk, dict(base, period_s=0.6))
    why = servo_refusal(rig, 1.0, fast)
    assert "needs 1.9" in why and "(dxl_quadruped's pre-flight)" in why
    assert servo_refusal(rig, 1.0, candidate_engine(walk, dict(base, period_s=0.95))) is None   # the figure's own


# -- in physics ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_tune_fixes_the_library_trot_of_the_servo_quadruped(tmp_path, capsys):
    """From duty 0.5 at 1 s (86 % of 1 m closed loop, 80 % open: the support exchange drags the feet,
    docs/mujoco.md "Why"), six closed-loop previews on two processes find settings that meet the bar,
    and again in a jittered re-run of the best; written, they walk so."""
    from poda_hw.sim.preview import physics_preview
    from poda_hw.sim.tune import meets_bar
    p = library_trot(tmp_path)
    assert main(["tune", str(p), "--gait", "trot", "--distance", "1", "--budget", "6", "--jobs", "2",
                 "--confirm", "1", "--reruns", "1"]) == 0
    got = capsys.readouterr()
    out = got.out
    assert got.err == ""                            # no progress bar on a pipe
    start = next(line for line in out.splitlines() if "(start)" in line)
    assert start.split("|")[9].strip() == "86" and start.rstrip().endswith("| no |")
    assert "closed loop" in out.splitlines()[0] and "and 1 re-runs" in out.splitlines()[0]
    assert "wrote [gaits.trot]" in out
    fig = load_figure(p)
    trot = tomllib.loads(p.read_text())["gaits"]["trot"]
    engine = Engine(fig, gait="trot")
    assert engine.gait.duty == pytest.approx(trot["duty"]) and engine.gait.period_s == pytest.approx(trot["period_s"])
    rep = physics_preview(engine, 1.0 / engine.gait.speed_mps, stop_when_fallen=True, closed_loop=True)
    assert meets_bar(rep.as_dict()), rep.lines()


def test_previews_are_closed_loop_unless_asked_open():
    from poda_hw.sim.tune import Walk, evaluate
    settings = {"period_s": 0.95, "duty": 0.6, "stroke_m": 0.056, "step_height_m": 0.028, "step_lift": 0.2,
                "step_land": 0.2}
    for closed, loop in ((True, "closed"), (False, "open")):
        o = evaluate(Walk(str(SQ), "trot", "straight:3", distance_m=0.1, closed_loop=closed), settings)
        assert o.report is not None and o.report["loop"] == loop


@pytest.mark.slow
def test_the_search_does_not_depend_on_the_number_of_processes():
    from concurrent.futures import ProcessPoolExecutor

    from poda_hw.sim.tune import Walk, tune
    walk = Walk(str(SQ), "trot", "straight:3", distance_m=0.3)
    _, alone = tune(walk, 3, seed=5, confirm=1, reruns=1)
    with ProcessPoolExecutor(2) as pool:
        _, pooled = tune(walk, 3, seed=5, executor=pool, confirm=1, reruns=1)
    assert [o.settings for o in alone] == [o.settings for o in pooled]
    assert [o.report for o in alone] == [o.report for o in pooled]
    again = [[(r.settings, r.report) for r in o.reruns] for o in alone]
    assert again == [[(r.settings, r.report) for r in o.reruns] for o in pooled] and sum(map(len, again)) == 1
