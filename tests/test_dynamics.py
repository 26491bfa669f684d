"""PODA's dynamics measured from recordings (issue 4): ballistic flight at −g, horizontal acceleration
within the legs' force limit (eq. 14–15), force-limited starts, yaw that follows turns (σ̈ equation),
pitch from body sections."""

import numpy as np
import pytest

from poda_hw.bridge.recording import Recorder, support_slip_m
from poda_hw.errors import UnreachableError
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.gait import named_gait
from tests.conftest import record
from tests.conftest import shipped_figure as figure


def second_difference(x, dt):
    return (x[2:] - 2 * x[1:-1] + x[:-2]) / dt ** 2


@pytest.mark.parametrize("fig_name,gait,period", [("servo_quadruped", "pronk", 0.25),
                                                   ("servo_quadruped", "bound", 0.3),
                                                   ("biped", "run", 0.4)])
def test_in_flight_the_body_falls_at_g_and_does_not_accelerate_horizontally(fig_name, gait, period):
    eng = Engine(figure(fig_name), gait=gait, path="straight", period=period)
    a = record(eng, 3 * period + 0.5)
    dt = 1.0 / eng.rate_hz
    flight = ~a["contact"].any(axis=1)
    # frames k-1, k, k+1 all in flight: the second difference is the acceleration exactly
    inner = flight[2:] & flight[1:-1] & flight[:-2]
    assert inner.sum() >= 3, "this gait should have flight phases"
    az = second_difference(a["body"][:, 2, 3], dt)[inner]
    assert np.all(np.abs(az + eng.dynamics.gravity_mps2) <= 0.01 * eng.dynamics.gravity_mps2)
    axy = second_difference(a["body"][:, :2, 3], dt)[inner]
    assert np.abs(axy).max() <= 1e-6
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-4


@pytest.mark.parametrize("gait", ["walk", "trot"])
def test_horizontal_acceleration_stays_within_the_force_limit(gait):
    eng = Engine(figure("servo_quadruped"), gait=gait, path="circle:1.0", period=0.8)
    a = record(eng, 3.0)
    dt = 1.0 / eng.rate_hz
    body = eng.body
    cap = np.array([body.f_max[c].sum() for c in a["contact"]]) / body.mass          # eq. 14, per frame
    acc = np.linalg.norm(second_difference(a["body"][:, :2, 3], dt), axis=1)         # mean of frames k-1, k
    bound = np.maximum(cap[:-2], cap[1:-1])
    assert np.all(acc <= 1.01 * bound + 1e-9)


def test_a_start_from_rest_takes_the_time_the_force_limit_implies():
    eng = Engine(figure("servo_quadruped"), gait="trot", path="straight", period=0.8, speed=0.3)
    a = record(eng, 3.0)
    dt = 1.0 / eng.rate_hz
    speed = np.linalg.norm(np.diff(a["body"][:, :2, 3], axis=0), axis=1) / dt
    v = eng.gait.speed_mps
    assert speed[0] < 0.2 * v                                   # at rest, not at speed in one frame
    k95 = int(np.argmax(speed >= 0.95 * v))
    assert k95 > 1
    cap_all = eng.body.f_max.sum() / eng.body.mass              # the most the legs can ever give
    assert k95 * dt >= 0.95 * v / cap_all * 0.99
    mean_cap = np.mean([eng.body.f_max[c].sum() for c in a["contact"][:k95]]) / eng.body.mass
    assert k95 * dt <= 1.5 * v / mean_cap + 2 * dt             # and no slower than the limit implies


@pytest.mark.parametrize("gait,period", [("trot", 0.5), ("gallop_rotary", 0.3), ("gallop_transverse", 0.3)])
def test_on_a_circle_the_body_faces_its_direction_of_motion(gait, period):
    eng = Engine(figure("servo_quadruped"), gait=gait, path="circle:1.0", period=period)
    a = record(eng, 4.0)
    body = a["body"]
    yaw = np.arctan2(body[:, 1, 0], body[:, 0, 0])
    v = np.diff(body[:, :2, 3], axis=0)
    motion = np.arctan2(v[:, 1], v[:, 0])
    err = np.degrees(np.abs((yaw[1:] - motion + np.pi) % (2 * np.pi) - np.pi))
    after_first_cycle = int(round(eng.gait.period_s * eng.rate_hz))
    assert err[after_first_cycle:].max() <= 10.0
    turned = np.unwrap(yaw)[-1] - yaw[0]
    assert turned > 0.5                                         # it really turned


@pytest.mark.slow
def test_poda_animal_bound_pitches_and_the_spine_joins_the_sections():
    fig = figure("poda_quadruped")
    eng = Engine(fig, gait="bound", path="straight", period=0.4)
    a = record(eng, 2.0)
    pitch = np.degrees(np.arcsin(np.clip(-a["body"][:, 2, 0], -1, 1)))
    assert pitch.max() - pitch.min() > 5.0
    spine = fig.chain("spine")
    q_spine = a["q"][:, fig.slices["spine"]]
    want = fig.section_poses(fig.reference_q)["rear"]
    for q in q_spine[::20]:
        got = spine.forward(q) @ spine.child_in_end
        assert np.linalg.norm(got[:3, 3] - want[:3, 3]) <= 1e-3
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-4


@pytest.mark.slow
def test_walk_in_opposed_phases_is_smooth_and_a_pronk_bounces():
    walk = record(Engine(figure("servo_quadruped"), gait="walk", period=0.5), 2.0)
    pronk = record(Engine(figure("servo_quadruped"), gait="pronk", period=0.25), 2.0)
    z_walk, z_pronk = walk["body"][:, 2, 3], pronk["body"][:, 2, 3]
    assert np.ptp(z_walk) < 0.2 * np.ptp(z_pronk)


def test_a_bounce_the_legs_cannot_follow_is_refused_before_any_frame():
    with pytest.raises(UnreachableError, match="bounce grows with the period"):
        Engine(figure("servo_quadruped"), gait="pronk", period=1.0)


def test_kinematic_mode_keeps_the_standing_height():
    a = record(Engine(figure("servo_quadruped"), gait="pronk", period=1.0, kinematic=True), 1.0)
    assert np.ptp(a["body"][:, 2, 3]) == 0.0


def test_a_live_speed_change_is_force_limited_and_keeps_feet_planted():
    eng = Engine(figure("servo_quadruped"), gait="trot", path="circle:1.0", period=0.8)
    first = record(eng, 3.0)
    v0 = eng.gait.speed_mps
    eng.command(speed=1.5 * v0)
    assert eng.gait.period_s == pytest.approx(0.8) and eng.gait.stroke_m == pytest.approx(1.5 * v0 * eng.gait.support_s)
    second = record(eng, 3.0)
    body = np.concatenate([first["body"], second["body"]])
    speed = np.linalg.norm(np.diff(body[:, :2, 3], axis=0), axis=1) * eng.rate_hz
    assert speed[-50:].mean() == pytest.approx(1.5 * v0, rel=0.05)
    cap = eng.body.f_max.sum() / eng.body.mass
    assert np.abs(np.diff(speed)).max() * eng.rate_hz <= 1.01 * cap
    feet = np.concatenate([first["feet"], second["feet"]])
    contact = np.concatenate([first["contact"], second["contact"]])
    assert support_slip_m(feet, contact).max() <= 1e-4


def test_a_live_speed_change_out_of_reach_is_refused_and_changes_nothing():
    eng = Engine(figure("servo_quadruped"), gait="walk", period=1.0)
    record(eng, 0.5)
    before = eng.gait
    with pytest.raises(UnreachableError):
        eng.command(speed=20 * before.speed_mps)
    assert eng.gait is before


@pytest.mark.parametrize("kinematic", [False, True], ids=["dynamics", "kinematic"])
def test_gait_shift_walk_trot_walk_by_phase_shifts(kinematic):
    from poda_hw.bridge.recording import achieved_timing
    eng = Engine(figure("servo_quadruped"), gait="walk", path="straight", period=1.0, kinematic=kinematic)
    parts = [record(eng, 4.0)]
    # the library's trot (duty 0.5: its diagonal pairs' pushes cancel, the body stays level), not the
    # figure's own duty-0.6 trot, whose overlapping supports make the body bounce
    fig = eng.figure
    eng.command(gait=named_gait("trot", fig.hips_in_body(), fig.leg_names))
    trot = eng.gait
    parts.append(record(eng, 8.0))
    eng.command(gait="walk")
    parts.append(record(eng, 6.0))
    feet = np.concatenate([p["feet"] for p in parts])
    contact = np.concatenate([p["contact"] for p in parts])
    q = np.concatenate([p["q"] for p in parts])
    body = np.concatenate([p["body"] for p in parts])
    assert support_slip_m(feet, contact).max() <= 1e-4
    assert max(p["residual"].max() for p in parts) <= 1e-4
    # after the shift the legs step in the trot's rhythm: diagonal pairs together
    late = parts[1]["contact"][-int(2 * trot.period_s * 100):]
    assert np.array_equal(late[:, 0], late[:, 3]) and np.array_equal(late[:, 1], late[:, 2])
    duty, _ = achieved_timing(late, 100.0, trot.period_s)
    assert np.allclose(duty, trot.duty, atol=0.02)
    # joint speeds change smoothly through both transitions (no step larger than in steady walking x 4)
    qd = np.diff(q, axis=0) * 100
    jump = np.abs(np.diff(qd, axis=0)).max(axis=1)
    steady = jump[50:390].max()
    assert jump.max() <= 4 * steady
    # and the body is not thrown: walk and trot are level, and so is the cross-fade between them
    assert np.ptp(body[:, 2, 3]) <= 1e-3


def test_yaw_follows_the_circle_when_mid_stances_fall_on_frame_boundaries():
    # the servo quadruped's walk at P = 2 s (duty 0.75): every mid-stance is exactly on a frame
    eng = Engine(figure("servo_quadruped"), gait="walk", path="circle:1.0", period=2.0)
    a = record(eng, 12.0)
    body = a["body"]
    yaw = np.unwrap(np.arctan2(body[:, 1, 0], body[:, 0, 0]))
    v = np.diff(body[:, :2, 3], axis=0)
    motion = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    after_first_cycle = int(round(eng.gait.period_s * eng.rate_hz))
    assert np.degrees(np.abs(yaw[1:] - motion))[after_first_cycle:].max() <= 10.0
    assert yaw[-1] - yaw[0] > 0.3


@pytest.mark.parametrize("fig_name", ["poda_quadruped", "servo_quadruped"])
def test_on_a_circle_the_yaw_has_no_steady_lag_behind_the_motion(fig_name):
    # the legs' mid-stances before frame 0 commit no turn (the figure stood): committed, their pushes
    # were lost and only their restores integrated, a lasting yaw-rate deficit — on the 1 m circle a
    # steady lag of 8.9° (PODA's walk) and 2.3° (the servo quadruped's) behind the velocity's heading
    eng = Engine(figure(fig_name), path="circle:1.0")
    per = int(round(eng.gait.period_s * eng.rate_hz))
    ks = range(3 * per, 5 * per)
    err = [(eng.body.yaw(k) - np.arctan2(*eng.body.velocity(k)[::-1]) + np.pi) % (2 * np.pi) - np.pi for k in ks]
    assert abs(np.degrees(np.mean(err))) <= 0.5
    assert eng.body.yaw(5 * per) - eng.body.yaw(3 * per) > 0.1          # it turns


@pytest.mark.parametrize("degrees_a_period", [70.0, 88.0])
def test_a_turn_of_up_to_90_degrees_a_period_settles_facing_the_motion(degrees_a_period):
    """The desired yaw a period ahead is judged against the heading now, not the yaw: judged against the
    yaw, a turn of 70° a gait period lagging ~20° at a commit passed 90° and held there, losing the turn's
    feed-forward, and the yaw settled 72° behind the motion (88° a period: 91°) — the servo quadruped's
    walk on the circle that turns it so far, the body model alone (docs/performance.md, "A turning walk's
    steady state")."""
    from poda_hw.locomotion.dynamics import DynamicBody
    from poda_hw.locomotion.path import parse_path
    from poda_hw.locomotion.schedule import Schedule
    eng = Engine(figure("servo_quadruped"))
    g = eng.gait
    radius_m = g.speed_mps * g.period_s / np.radians(degrees_a_period)
    path = parse_path(f"circle:{radius_m:.5f}").with_speed(g.speed_mps)
    body = DynamicBody.for_walk(eng.figure, eng.dynamics, path, Schedule(g), eng.dt, eng.height_m)
    per = int(round(g.period_s * eng.rate_hz))
    ks = range(10 * per, 13 * per, 5)
    err = [(body.yaw(k) - np.arctan2(*body.velocity(k)[::-1]) + np.pi) % (2 * np.pi) - np.pi for k in ks]
    assert np.degrees(np.abs(err)).max() <= 1.0
    turned = body.yaw(13 * per) - body.yaw(10 * per)            # the circle's 3 periods (its body ~2 % faster)
    assert 3 * np.radians(degrees_a_period) <= turned <= 1.05 * 3 * np.radians(degrees_a_period)


@pytest.mark.parametrize("kinematic", [False, True], ids=["dynamics", "kinematic"])
def test_the_spine_bends_with_the_turn_and_joins_the_sections_by_ik(kinematic):
    fig = figure("poda_quadruped")
    eng = Engine(fig, gait="bound", path="circle:1.0", period=0.4, kinematic=kinematic)
    spine = fig.chain("spine")
    worst = 0.0
    rec = Recorder(fig.joint_names, fig.leg_names, eng.rate_hz)
    for frame in eng.run(2.0):
        rec.add(frame)
        got = spine.forward(fig.q_of(frame.q, "spine")) @ spine.child_in_end
        want = eng.bend.offset(frame.index, "rear")          # where the rear section (and its legs) are
        worst = max(worst, np.linalg.norm(got[:3, 3] - want[:3, 3]))
    a = rec.arrays()
    assert worst <= 1e-3 and eng.connector_residual_m["spine"] <= 1e-3
    assert not [e for e in eng.events if e.kind == "connector"]
    # on the radius-1 circle the rear heads where the path was 0.68 m behind: ~39° of yaw over the spine
    yaw_joints = np.flatnonzero(np.abs(spine.frames(spine.center)[:-1, 2, 2]) > 0.9)
    bend = np.degrees(np.sum(a["q"][-1, fig.slices["spine"]][yaw_joints] - spine.center[yaw_joints]))
    assert bend == pytest.approx(-np.degrees(0.68), abs=2.0)
    assert support_slip_m(a["feet"], a["contact"]).max() <= 1e-4


def test_a_given_vertical_force_sets_the_transfer_by_eq_13():
    from dataclasses import replace

    from poda_hw.errors import PodaError
    fig = figure("servo_quadruped")
    m, g, n = sum(s.mass_kg for s in fig.sections), 9.81, 4
    F = 1.5 * m * g / n                                       # 1.5 × each leg's share of the weight
    eng = Engine(fig, gait="trot", speed=0.1, dynamics=replace(fig.dynamics, vertical_force_n=F))
    a = F / m - g / n
    assert eng.gait.transfer_s == pytest.approx(a / (g / n) * eng.gait.support_s)   # eq. 13
    assert eng.gait.support_s == pytest.approx(eng.gait.stroke_m / 0.1)            # eq. 7 kept
    with pytest.raises(PodaError, match="vertical-force"):
        Engine(fig, gait="trot", speed=0.1, dynamics=replace(fig.dynamics, vertical_force_n=0.5 * m * g / n))


def test_at_the_end_of_an_open_path_the_body_stops_there_facing_on():
    # force-limited, it brakes before the end (it cannot stop in one frame) and settles at it; stepping
    # in place it neither creeps past the end nor turns round when it sways back
    eng = Engine(figure("poda_quadruped"), path="straight:1")
    frames = list(eng.run(20.0))
    body = np.array([f.body_in_world for f in frames])
    yaw = np.degrees(np.arctan2(body[:, 1, 0], body[:, 0, 0]))
    assert np.abs(yaw).max() <= 1.0
    assert abs(body[-1, 0, 3] - 1.0) <= 0.01 and abs(body[-500, 0, 3] - body[-1, 0, 3]) <= 1e-3
    assert max(f.residual_m.max() for f in frames) <= 1e-4
