"""The benchmark's own parts: timing statistics, the wire-limit byte counts, and the peers built from
the DH chains giving the same feet and Jacobians as LegSolver (each peer skipped when not installed)."""

import importlib.metadata
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench.__main__ as bench_main  # noqa: E402
from bench import peers, stream_rate  # noqa: E402
from bench.timing import measure  # noqa: E402
from poda_hw import LegSolver, load_figure  # noqa: E402
from poda_hw.bridge.rig import load_rig  # noqa: E402


def _needs(module, version: tuple[int, ...] = ()):
    """Skip unless `module` is installed, at `version` or later (the bench extra's pin: pypot, in the
    clients extra, brings an older ikpy whose URDFLink takes no joint_type)."""
    if importlib.util.find_spec(module) is None:
        return pytest.mark.skipif(True, reason=f"{module} not installed")
    have = tuple(int(p) for p in importlib.metadata.version(module).split(".")[:len(version)] if p.isdigit())
    return pytest.mark.skipif(have < version, reason=f"{module} older than {'.'.join(map(str, version))} "
                                                     f"(pip install '.[bench]')")


@pytest.fixture(scope="module")
def legs():
    fig = load_figure("poda_quadruped")
    solver = LegSolver(fig, "numpy")
    rng = np.random.default_rng(0)
    q = np.clip(fig.reference_q + rng.normal(0, 0.3, fig.n_joints), fig.lower, fig.upper)
    return fig, solver, q


def test_measure_reports_a_median_within_its_runs():
    calls = []
    m = measure(lambda: calls.append(1), repeats=5, run_s=0.002)
    assert m["repeats"] == 5 and m["number"] >= 1
    assert m["min_s"] <= m["median_s"] <= m["max_s"]
    assert len(calls) >= 5 * m["number"]


@pytest.mark.dynamixel
@pytest.mark.parametrize("fast, replies, n_replies", [(True, 8 + 12 * 8, 1), (False, 12 * 15, 12)])
def test_wire_bytes_of_one_frame_are_protocol_2_sync_packets(fast, replies, n_replies):
    """12 servos, 4-byte goal and present position: sync write 10 + 4 + 12 × 5, the read 10 + 4 + 12,
    one Fast Sync Read reply of 8 + 12 × (4 + 4) bytes or 12 Sync Read statuses of 11 + 4 — as
    dynamixel_sdk exchanges them with the emulator, and as the driver estimates them."""
    rig = stream_rate.with_read(load_rig("dxl_quadruped"), fast)
    wb = stream_rate.wire_bytes(rig)
    assert wb == {"sync_write": 74, "read": 26, "replies": replies, "n_replies": n_replies}
    assert stream_rate.wire_limit(rig)["wire_limit_hz"] == pytest.approx(1e5 / (74 + 26 + replies))


@_needs("pinocchio")
def test_pinocchio_tree_gives_the_same_feet_and_jacobians(legs):
    fig, solver, q = legs
    feet, J = peers.PinocchioLegs(fig.legs, solver.joint_index).kinematics(q)
    np.testing.assert_allclose(feet, solver.feet(q), atol=1e-14)
    np.testing.assert_allclose(J, solver.jacobians(q), atol=1e-14)


@_needs("roboticstoolbox")
def test_roboticstoolbox_ets_gives_the_same_feet_and_jacobians(legs):
    fig, solver, q = legs
    feet, J = peers.RtbLegs(fig.legs).kinematics(q[solver.joint_index])
    np.testing.assert_allclose(feet, solver.feet(q), atol=1e-14)
    np.testing.assert_allclose(J, solver.jacobians(q), atol=1e-14)


@_needs("ikpy", (3, 3))
def test_ikpy_chain_gives_the_same_feet(legs):
    fig, solver, q = legs
    np.testing.assert_allclose(peers.IkpyLegs(fig.legs).feet(q[solver.joint_index]), solver.feet(q), atol=1e-14)


def test_best_of_takes_the_least_of_its_timings(monkeypatch):
    from bench import best_of
    ticks = iter([0.0, 3.0, 10.0, 11.0, 20.0, 22.0])            # timings of 3, 1 and 2 s
    monkeypatch.setattr(best_of.time, "perf_counter", lambda: next(ticks))
    assert best_of.best_s(lambda: None, 1, 3) == 1.0


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.dynamixel
def test_endless_bench_short_mode_samples_a_walk_stopped_by_sigint(tmp_path):
    from bench import endless
    from poda_hw.bridge.rig import resolve_rig
    # no bus watchdog: on a loaded test machine a > 100 ms stall would end the walk before the SIGINT
    rig = tmp_path / "dxl_quadruped.toml"
    rig.write_text(resolve_rig("dxl_quadruped").read_text().replace("watchdog_ms = 100", "watchdog_ms = 0"))
    r = endless.run(seconds=25.0, warmup_s=15.0, every_s=0.5, record=True, log=lambda *_: None, rig=str(rig))
    assert r["exit_code"] == 130 and int(r["frames"]) > 0 and r["recording_bytes"] > 0
    # the figures are the samples' (RSS may fall as well as rise: no sign is asserted on a short run)
    assert r["rss_at_warmup_bytes"] > 10 * 2**20 and r["rss_last_bytes"] > 10 * 2**20
    assert r["growth_bytes"] == r["rss_last_bytes"] - r["rss_at_warmup_bytes"]
    assert abs(r["growth_bytes"]) < 256 * 2**20 and r["flat"] == (abs(r["growth_bytes"]) < endless.FLAT_BYTES)


def test_the_physics_tables_merge_replaces_a_row_in_place_and_adds_a_new_loop_beside_its_twin():
    from bench.physics_table import merged

    def row(path: str, loop: str, v: int) -> dict:
        return {"figure": "f", "gait": "g", "path": path, "loop": loop, "v": v}
    old = [row("a", "open", 1), row("a", "closed", 2), row("b", "open", 3)]
    out = merged(old, [row("a", "closed", 20), row("b", "closed", 30), row("c", "open", 40)])
    assert [(r["path"], r["loop"], r["v"]) for r in out] == [
        ("a", "open", 1), ("a", "closed", 20), ("b", "closed", 30), ("b", "open", 3), ("c", "open", 40)]


def test_a_partial_bench_run_keeps_every_result_it_did_not_measure(tmp_path, monkeypatch):
    import json

    from bench import __main__ as bench_main
    from bench import ik_step
    shipped = json.loads((Path(bench_main.__file__).with_name("results.json")).read_text())
    out = tmp_path / "results.json"
    out.write_text(json.dumps({"machine": shipped["machine"], "repeats": 7, "ik": {"old": True},
                               "studio_rig": {"seen": 1}, "stream": shipped["stream"]}))
    monkeypatch.setattr(ik_step, "run", lambda *a, **k: shipped["ik"])
    assert bench_main.main(["--only", "ik", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["ik"] == shipped["ik"] and r["studio_rig"] == {"seen": 1} and r["stream"] == shipped["stream"]
    assert r["kept"] == ["stream", "studio_rig"]


def test_the_gait_trace_times_a_pairs_touchdowns_from_the_planned_one():
    from bench.gait_trace import onsets, pair_splits
    planned = np.zeros((40, 2), dtype=bool)
    planned[10:20] = True                                          # the pair planned down together at 10
    touch = np.zeros((40, 2), dtype=bool)
    touch[12:15, 0] = True                                         # the left foot lands at 12, the right at 9
    touch[9:11, 1] = True
    touch[16:18, 1] = True                                         # a bounce: its second landing not counted
    assert onsets(touch[:, 1]).tolist() == [9, 16]
    assert pair_splits(planned, touch, [(0, 1)]) == [3.0]
    assert pair_splits(planned, np.zeros_like(touch), [(0, 1)]) == []   # no landing: nothing to time


def test_results_json_is_strict_json_a_figure_not_measured_null():
    import json

    import numpy as np

    from bench import jsonout
    text = jsonout.dumps({"a": float("nan"), "b": [np.float64("inf"), np.float32(1.5), np.int64(3)],
                          "c": {"d": np.array([1.0, np.nan])}, "e": "x"})

    def refuse(name):
        raise ValueError(name)
    assert json.loads(text, parse_constant=refuse) == {"a": None, "b": [None, 1.5, 3], "c": {"d": [1.0, None]},
                                                       "e": "x"}
    shipped = (Path(jsonout.__file__).with_name("results.json")).read_text()
    json.loads(shipped, parse_constant=refuse)       # the committed results hold no NaN


def test_a_failing_section_is_named_and_the_results_are_still_written(tmp_path, monkeypatch, capsys):
    """`make bench` is not lost to one section's failure: the others run, the file names the failure,
    the exit status is 1."""
    def broken(*args, **kwargs):
        raise RuntimeError("the bus watchdog tripped")

    monkeypatch.setattr(bench_main.setup, "run", broken)
    out = tmp_path / "results.json"
    assert bench_main.main(["--only", "setup", "--out", str(out)]) == 1
    written = json.loads(out.read_text())
    assert written["failed"] == {"setup": "RuntimeError: the bus watchdog tripped"} and "setup" not in written
    assert "setup: RuntimeError: the bus watchdog tripped" in written["markdown"]
    assert "section setup failed" in capsys.readouterr().err
