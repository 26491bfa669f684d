import numpy as np
import pytest

from poda_hw.config.schema import Source
from poda_hw.errors import ConfigError, PodaError
from poda_hw.locomotion.gait import NAMES, Gait, GaitError, gait_from_table, gait_pattern, named_gait

# Hips (body frame, x forward, y left), deliberately not in front-to-back order.
QUAD_NAMES = ["rh", "lf", "rf", "lh"]
QUAD = np.array([[-0.1, -0.05, 0], [0.1, 0.05, 0], [0.1, -0.05, 0], [-0.1, 0.05, 0]])
HEX_NAMES = ["l1", "l2", "l3", "r1", "r2", "r3"]
HEX = np.array([[0.1, 0.05, 0], [0.0, 0.06, 0], [-0.1, 0.05, 0],
                [0.1, -0.05, 0], [0.0, -0.06, 0], [-0.1, -0.05, 0]])
BIPED_NAMES = ["right", "left"]
BIPED = np.array([[0.0, -0.08, 0.0], [0.0, 0.08, 0.0]])


def footfall(phase):
    """Touch-down time of each leg as a fraction of the cycle: phi = (1 - R) mod 1."""
    return np.mod(1.0 - np.asarray(phase), 1.0)


def lag(phase, names, a, b):
    """Footfall of leg b after leg a, fraction of the cycle in [0, 1)."""
    f = footfall(phase)
    return np.mod(f[names.index(b)] - f[names.index(a)], 1.0)


# --- functional dependencies (eq. 7-8) ------------------------------------------------------------

def test_solve_from_stroke_speed_duty():
    g = Gait.solve([0.0, 0.5], stroke_m=0.1, speed_mps=0.2, duty=0.6)
    assert g.support_s == pytest.approx(0.5)          # eq. 7
    assert g.period_s == pytest.approx(0.5 / 0.6)     # duty = support / P
    assert g.transfer_s == pytest.approx(g.period_s - g.support_s)  # eq. 8


@pytest.mark.parametrize("given", [
    dict(period_s=1.2, duty=0.75, speed_mps=0.1),
    dict(support_s=0.9, transfer_s=0.3, stroke_m=0.09),
    dict(transfer_s=0.3, duty=0.75, speed_mps=0.1),
    dict(period_s=1.2, transfer_s=0.3, stroke_m=0.09),
    dict(support_s=0.9, duty=0.75, speed_mps=0.1),
    dict(stroke_m=0.09, speed_mps=0.1, period_s=1.2),
    dict(leg_speed_mps=0.5, transfer_arclength_m=0.15, duty=0.75, stroke_m=0.09),
])
def test_any_determining_set_gives_the_same_gait(given):
    g = Gait.solve(np.zeros(4), **given)
    assert (g.period_s, g.duty, g.support_s, g.transfer_s, g.stroke_m, g.speed_mps) == pytest.approx(
        (1.2, 0.75, 0.9, 0.3, 0.09, 0.1))


def test_leg_speed_follows_from_transfer_arclength():
    g = Gait.solve([0.0], period_s=1.0, duty=0.5, speed_mps=0.1, transfer_arclength_m=0.2)
    assert g.leg_speed_mps == pytest.approx(0.2 / 0.5)
    assert Gait.solve([0.0], period_s=1.0, duty=0.5, speed_mps=0.1).leg_speed_mps is None


def test_consistent_overdetermined_set_accepted():
    g = Gait.solve([0.0], period_s=1.0, duty=0.5, support_s=0.5, transfer_s=0.5, stroke_m=0.05,
                   speed_mps=0.1)
    assert g.duty == 0.5


@pytest.mark.parametrize("given, names", [
    (dict(stroke_m=0.1, speed_mps=0.2, duty=0.6, period_s=3.0), {"stroke_m", "speed_mps", "duty", "period_s"}),
    (dict(period_s=1.0, support_s=0.5, transfer_s=0.6, speed_mps=0.1), {"period_s", "support_s", "transfer_s"}),
    (dict(duty=0.5, support_s=0.5, period_s=2.0, speed_mps=0.1), {"duty", "support_s", "period_s"}),
])
def test_inconsistent_set_refused_naming_parameters(given, names):
    with pytest.raises(GaitError, match="inconsistent") as e:
        Gait.solve([0.0], **given)
    assert set(e.value.params) == names
    for n in names:
        assert n in str(e.value)


@pytest.mark.parametrize("given, name", [
    (dict(duty=1.0, period_s=1, speed_mps=0.1), "duty"),
    (dict(duty=0.0, period_s=1, speed_mps=0.1), "duty"),
    (dict(duty=0.5, period_s=-1, speed_mps=0.1), "period_s"),
    (dict(duty=0.5, period_s=1, speed_mps=-0.1), "speed_mps"),
    (dict(duty=0.5, period_s=1, stroke_m=-0.1), "stroke_m"),
    (dict(duty=0.5, transfer_s=0.0, speed_mps=0.1), "transfer_s"),
])
def test_impossible_values_refused_naming_parameter(given, name):
    with pytest.raises(GaitError) as e:
        Gait.solve([0.0], **given)
    assert e.value.params == (name,) and name in str(e.value)


def test_support_longer_than_period_is_impossible():
    with pytest.raises(GaitError, match="duty") as e:
        Gait.solve([0.0], stroke_m=0.1, speed_mps=0.1, period_s=0.5)
    assert set(e.value.params) == {"stroke_m", "speed_mps", "period_s"}


def test_underdetermined_refused():
    with pytest.raises(GaitError, match="under-determined"):
        Gait.solve([0.0], duty=0.5, period_s=1.0)
    with pytest.raises(GaitError, match="under-determined"):
        Gait.solve([0.0], stroke_m=0.1, speed_mps=0.1)


def test_leg_speed_without_arclength_refused():
    with pytest.raises(GaitError, match="transfer_arclength_m"):
        Gait.solve([0.0], leg_speed_mps=0.3, duty=0.5, speed_mps=0.1)


def test_unknown_parameter_refused():
    with pytest.raises(GaitError, match="unknown"):
        Gait.solve([0.0], duty=0.5, period=1.0, speed_mps=0.1)


def test_standing_still():
    g = Gait.solve([0.0, 0.5], speed_mps=0.0, period_s=1.0, duty=0.6)
    assert g.stroke_m == 0.0 and g.support_s == pytest.approx(0.6)
    with pytest.raises(GaitError, match="standing still") as e:
        Gait.solve([0.0], speed_mps=0.0, stroke_m=0.1, duty=0.6)
    assert set(e.value.params) == {"speed_mps", "stroke_m"}
    with pytest.raises(GaitError, match="speed_mps=0"):
        Gait.solve([0.0], speed_mps=0.0, stroke_m=0.0, duty=0.6)  # no timing: underdetermined


def test_direct_construction_checks_relations():
    with pytest.raises(GaitError, match="inconsistent"):
        Gait(name="x", phase=[0.0], duty=0.5, period_s=1.0, support_s=0.5, transfer_s=0.5,
             stroke_m=0.2, speed_mps=0.1)
    with pytest.raises(GaitError, match="phase"):
        Gait.solve([0.0, 1.0], duty=0.5, period_s=1.0, speed_mps=0.1)


BASE = Gait.solve([0.0, 0.5], stroke_m=0.1, speed_mps=0.2, duty=0.6)


def test_double_speed_keeps_stroke_and_duty():
    g = BASE.with_(speed_mps=0.4)
    assert g.stroke_m == pytest.approx(0.1) and g.duty == pytest.approx(0.6)
    assert g.support_s == pytest.approx(BASE.support_s / 2)   # eq. 7
    assert g.period_s == pytest.approx(BASE.period_s / 2)     # duty held
    assert g.transfer_s == pytest.approx(BASE.transfer_s / 2)  # eq. 8


def test_new_stroke_keeps_speed_and_duty():
    g = BASE.with_(stroke_m=0.15)
    assert g.speed_mps == pytest.approx(0.2) and g.duty == pytest.approx(0.6)
    assert g.support_s == pytest.approx(0.75) and g.period_s == pytest.approx(1.25)


def test_new_period_keeps_speed_and_duty_so_stroke_follows():
    g = BASE.with_(period_s=2.0)
    assert g.speed_mps == pytest.approx(0.2) and g.duty == pytest.approx(0.6)
    assert g.support_s == pytest.approx(1.2) and g.stroke_m == pytest.approx(0.24)


def test_new_duty_keeps_speed_and_stroke():
    g = BASE.with_(duty=0.75)
    assert g.support_s == pytest.approx(BASE.support_s) and g.period_s == pytest.approx(0.5 / 0.75)


def test_with_explicit_keep_order():
    g = BASE.with_(keep=("period_s", "duty"), speed_mps=0.4)
    assert g.period_s == pytest.approx(BASE.period_s) and g.stroke_m == pytest.approx(0.2)


def test_with_changes_are_checked():
    with pytest.raises(GaitError, match="inconsistent"):
        BASE.with_(support_s=1.0, duty=0.5, period_s=1.0)
    with pytest.raises(GaitError):
        BASE.with_(duty=1.5)


def test_stop_and_restart_keeps_the_rhythm():
    still = BASE.with_(speed_mps=0.0)
    assert still.stroke_m == 0.0 and still.period_s == pytest.approx(BASE.period_s)
    again = still.with_(speed_mps=0.2)
    assert again.period_s == pytest.approx(BASE.period_s) and again.stroke_m == pytest.approx(0.1)


def test_new_arclength_changes_leg_speed_only():
    g = BASE.with_(transfer_arclength_m=0.2)
    assert g.leg_speed_mps == pytest.approx(0.2 / BASE.transfer_s)
    assert g.period_s == pytest.approx(BASE.period_s)
    h = g.with_(leg_speed_mps=2 * g.leg_speed_mps)
    assert h.transfer_s == pytest.approx(g.transfer_s / 2) and h.duty == pytest.approx(0.6)


# --- leg state (eq. 9) ----------------------------------------------------------------------------

GAIT = Gait.solve([0.0, 0.25, 0.5, 0.8], period_s=2.0, duty=0.6, speed_mps=0.1)


def test_leg_state_is_eq_9():
    np.testing.assert_allclose(GAIT.leg_state(0.0), GAIT.phase * 2.0)
    np.testing.assert_allclose(GAIT.leg_state(0.7), np.mod(GAIT.phase * 2.0 + 0.7, 2.0))
    assert GAIT.leg_state(np.zeros(5)).shape == (5, 4)
    np.testing.assert_allclose(GAIT.phase_of(3.0), np.mod(GAIT.phase + 1.5, 1.0))


def test_placement_at_state_zero_and_liftoff_at_support():
    t = np.arange(0, 4.0, 0.01)
    sup = GAIT.in_support(t)  # (T, 4)
    st = GAIT.leg_state(t)
    for leg in range(4):
        down = np.flatnonzero(~sup[:-1, leg] & sup[1:, leg]) + 1  # first support frame
        up = np.flatnonzero(sup[:-1, leg] & ~sup[1:, leg]) + 1    # first transfer frame
        assert len(down) and len(up)
        assert np.all(st[down, leg] < 0.01 + 1e-9)                # just after legState 0
        assert np.all(np.abs(st[up, leg] - GAIT.support_s) < 0.01 + 1e-9)  # just after support


def test_achieved_duty_and_phases():
    rate = 1000.0
    t = np.arange(0, 20 * GAIT.period_s, 1 / rate)
    sup = GAIT.in_support(t)
    np.testing.assert_allclose(sup.mean(axis=0), GAIT.duty, atol=1 / (rate * GAIT.period_s))
    touch = [t[np.flatnonzero(~sup[:-1, i] & sup[1:, i])[0] + 1] for i in range(4)]
    np.testing.assert_allclose(np.mod(np.array(touch) / GAIT.period_s, 1.0), footfall(GAIT.phase),
                               atol=1.5 / (rate * GAIT.period_s))


def test_next_liftoff_and_touchdown():
    for t in (0.0, 0.37, 1.9, 5.0):
        lift, down = GAIT.next_liftoff_s(t), GAIT.next_touchdown_s(t)
        assert np.all(lift >= t) and np.all(lift < t + GAIT.period_s)
        assert np.all(down >= t) and np.all(down < t + GAIT.period_s)
        np.testing.assert_allclose(np.mod(GAIT.leg_state(lift).diagonal() - GAIT.support_s
                                          + 1.0, GAIT.period_s) - 1.0, 0.0, atol=1e-12)
        np.testing.assert_allclose(np.minimum(GAIT.leg_state(down).diagonal(),
                                              GAIT.period_s - GAIT.leg_state(down).diagonal()),
                                   0.0, atol=1e-12)
        # the leg is in support just before lift-off and in transfer just after
        for i in range(4):
            assert GAIT.in_support(lift[i] - 1e-6)[i] and not GAIT.in_support(lift[i] + 1e-6)[i]
            assert not GAIT.in_support(down[i] - 1e-6)[i] and GAIT.in_support(down[i] + 1e-6)[i]


# --- named gaits -----------------------------------------------------------------------------------

def test_walk_is_lateral_sequence_with_even_quarters():
    phase, duty, source = gait_pattern("walk", QUAD, QUAD_NAMES)
    # LH, LF, RH, RF, each a quarter cycle after the previous
    assert lag(phase, QUAD_NAMES, "lh", "lf") == pytest.approx(0.25)
    assert lag(phase, QUAD_NAMES, "lf", "rh") == pytest.approx(0.25)
    assert lag(phase, QUAD_NAMES, "rh", "rf") == pytest.approx(0.25)
    assert duty == 0.75 and "Hildebrand" in source


@pytest.mark.parametrize("name, together, apart", [
    ("trot", [("lf", "rh"), ("rf", "lh")], [("lf", "rf")]),
    ("pace", [("lf", "lh"), ("rf", "rh")], [("lf", "rf")]),
    ("bound", [("lf", "rf"), ("lh", "rh")], [("lf", "lh")]),
])
def test_two_beat_gaits(name, together, apart):
    phase, duty, _ = gait_pattern(name, QUAD, QUAD_NAMES)
    for a, b in together:
        assert lag(phase, QUAD_NAMES, a, b) == pytest.approx(0.0)
    for a, b in apart:
        assert lag(phase, QUAD_NAMES, a, b) == pytest.approx(0.5)


def test_pronk_all_together_on_any_figure():
    for hips in (QUAD, HEX, BIPED):
        phase, duty, _ = gait_pattern("pronk", hips)
        assert np.all(phase == 0.0) and duty < 0.5


def test_canter_three_beats():
    phase, _, _ = gait_pattern("canter", QUAD, QUAD_NAMES)
    assert lag(phase, QUAD_NAMES, "lh", "rf") == pytest.approx(0.0)        # the diagonal pair
    assert lag(phase, QUAD_NAMES, "rh", "lh") == pytest.approx(1 / 3)
    assert lag(phase, QUAD_NAMES, "lh", "lf") == pytest.approx(1 / 3)      # the leading fore last


def test_gallops_order_of_footfalls():
    def order(name):
        f = footfall(gait_pattern(name, QUAD, QUAD_NAMES)[0])
        start = QUAD_NAMES.index("lh") if name == "gallop_transverse" else QUAD_NAMES.index("rh")
        seq = sorted(range(4), key=lambda i: np.mod(f[i] - f[start], 1.0))
        return [QUAD_NAMES[i] for i in seq]
    assert order("gallop_transverse") == ["lh", "rh", "lf", "rf"]  # fores in the hinds' order
    assert order("gallop_rotary") == ["rh", "lh", "lf", "rf"]      # fores in the opposite order


def test_tripod_and_ripple():
    phase, duty, _ = gait_pattern("tripod", HEX, HEX_NAMES)
    f = footfall(phase)
    assert f[0] == f[4] == f[2] and f[3] == f[1] == f[5] and abs(f[0] - f[3]) == 0.5 and duty == 0.5
    phase, duty, _ = gait_pattern("ripple", HEX, HEX_NAMES)
    for side in ("l", "r"):  # back to front, a third apart
        assert lag(phase, HEX_NAMES, side + "3", side + "2") == pytest.approx(1 / 3)
        assert lag(phase, HEX_NAMES, side + "2", side + "1") == pytest.approx(1 / 3)
    assert lag(phase, HEX_NAMES, "l3", "r3") == pytest.approx(0.5)


@pytest.mark.parametrize("n_per_side", [1, 2, 3, 7])
def test_wave_runs_back_to_front_with_sides_in_antiphase(n_per_side):
    xs = np.linspace(0.3, -0.3, n_per_side)
    hips = np.array([[x, 0.05, 0] for x in xs] + [[x, -0.05, 0] for x in xs])
    names = [f"l{i}" for i in range(n_per_side)] + [f"r{i}" for i in range(n_per_side)]
    g = named_gait("wave", hips, names, speed_mps=0.05, period_s=2.0)
    n = 2 * n_per_side
    for side in "lr":
        for i in range(n_per_side - 1):  # the leg in front lands 1/n after the one behind
            assert lag(g.phase, names, f"{side}{i + 1}", f"{side}{i}") == pytest.approx(1 / n)
    for i in range(n_per_side):
        assert lag(g.phase, names, f"l{i}", f"r{i}") == pytest.approx(0.5)
    if n >= 4:  # one leg lifted at a time, never fewer than n - 1 feet down
        assert g.duty == pytest.approx(1 - 1 / n)
        t = np.arange(0, 2 * g.period_s, 1e-3) + 1e-4
        assert g.in_support(t).sum(axis=1).min() == n - 1


def test_quadruped_wave_is_the_walk():
    wave = gait_pattern("wave", QUAD, QUAD_NAMES)
    walk = gait_pattern("walk", QUAD, QUAD_NAMES)
    np.testing.assert_allclose(np.mod(footfall(wave[0]) - footfall(wave[0])[1], 1),
                               np.mod(footfall(walk[0]) - footfall(walk[0])[1], 1), atol=1e-12)


def test_biped_walk_and_run():
    walk = named_gait("walk", BIPED, BIPED_NAMES, speed_mps=0.1)
    run = named_gait("run", BIPED, BIPED_NAMES, speed_mps=0.1)
    assert walk.duty > 0.5 > run.duty
    for g in (walk, run):
        assert lag(g.phase, BIPED_NAMES, "left", "right") == pytest.approx(0.5)
    t = np.arange(0, 2.0, 1e-3)
    assert walk.in_support(t).any(axis=1).all()          # never airborne
    assert not run.in_support(t).any(axis=1).all()       # flight phases


@pytest.mark.parametrize("name, hips", [("trot", HEX), ("tripod", QUAD), ("ripple", BIPED),
                                        ("run", QUAD), ("walk", HEX), ("gallop_rotary", BIPED)])
def test_misfit_gait_refused_naming_gait_and_leg_count(name, hips):
    with pytest.raises(PodaError, match=rf"'{name}'.*{len(hips)} legs"):
        gait_pattern(name, hips)


def test_unknown_gait_and_ambiguous_legs():
    with pytest.raises(PodaError, match="unknown gait"):
        gait_pattern("moonwalk", QUAD)
    bad = QUAD.copy()
    bad[0, 1] = 0.0
    with pytest.raises(PodaError, match="midline"):
        gait_pattern("trot", bad, QUAD_NAMES)
    same_x = QUAD.copy()
    same_x[3, 0] = 0.1  # lh level with lf
    with pytest.raises(PodaError, match="same x"):
        gait_pattern("walk", same_x, QUAD_NAMES)


def test_every_named_gait_fits_some_figure_and_cites_a_source():
    fitted = set()
    for hips in (QUAD, HEX, BIPED):
        for name in NAMES:
            try:
                phase, duty, source = gait_pattern(name, hips)
            except PodaError:
                continue
            fitted.add(name)
            assert 0 < duty < 1 and source and np.all((phase >= 0) & (phase < 1))
    assert fitted == set(NAMES)


def test_named_gait_defaults_and_overrides():
    g = named_gait("trot", QUAD, QUAD_NAMES)
    assert g.speed_mps == 0.0 and g.period_s == 1.0 and g.duty == 0.5
    g = named_gait("trot", QUAD, QUAD_NAMES, stroke_m=0.06, speed_mps=0.12)
    assert g.duty == 0.5 and g.support_s == pytest.approx(0.5) and g.period_s == pytest.approx(1.0)
    g = named_gait("trot", QUAD, QUAD_NAMES, duty=0.6, period_s=0.5, speed_mps=0.1)
    assert g.duty == 0.6 and g.stroke_m == pytest.approx(0.03)
    with pytest.raises(GaitError, match="inconsistent"):
        named_gait("trot", QUAD, QUAD_NAMES, duty=0.6, period_s=0.5, support_s=0.2, speed_mps=0.1)


# --- gaits from config ------------------------------------------------------------------------------

def table_of(text):
    src = Source.parse(text, "fig.toml")
    return src, src.root().table("gait").table("amble")


def test_gait_from_table_with_phase_table():
    src, t = table_of('[gait.amble]\nphase = { lf = 0.0, rf = 0.5, lh = 0.25, rh = 0.75 }\n'
                      'duty = 0.7\nperiod_s = 1.5\nspeed_mps = 0.1\nsource = "mine"\n')
    g = gait_from_table(t, ["lf", "rf", "lh", "rh"])
    src.raise_if_any()
    assert g.name == "amble" and g.source == "mine"
    np.testing.assert_allclose(g.phase, [0.0, 0.5, 0.25, 0.75])
    assert g.support_s == pytest.approx(1.05) and g.stroke_m == pytest.approx(0.105)


def test_gait_from_table_with_list_and_base():
    src, t = table_of('[gait.amble]\nphase = [0.0, 0.5, 0.5, 0.0]\nstroke_m = 0.05\nspeed_mps = 0.1\n'
                      'duty = 0.5\n')
    g = gait_from_table(t, ["lf", "rf", "lh", "rh"])
    src.raise_if_any()
    assert g.period_s == pytest.approx(1.0)
    src, t = table_of('[gait.amble]\nbase = "walk"\nname = "slow walk"\nperiod_s = 2.0\n')
    g = gait_from_table(t, QUAD_NAMES, hips_in_body=QUAD)
    src.raise_if_any()
    np.testing.assert_allclose(g.phase, gait_pattern("walk", QUAD, QUAD_NAMES)[0])
    assert g.name == "slow walk" and g.duty == 0.75 and g.speed_mps == 0.0 and "Hildebrand" in g.source


@pytest.mark.parametrize("text, expect", [
    ('[gait.amble]\nphase = { lf = 0.0, rf = 0.5, lh = 0.25 }\nduty = 0.7\nperiod_s = 1\n',
     "fig.toml:2: gait.amble.phase: missing required key 'rh'"),
    ('[gait.amble]\nphase = [0.0, 0.5, 1.25, 0.0]\nduty = 0.7\nperiod_s = 1\n',
     "fig.toml:2: gait.amble.phase: every R must be in [0, 1)"),
    ('[gait.amble]\nphase = [0.0, 0.5, 0.5, 0.0]\nduty = 0.7\nperiod_s = 1\nsupport_s = 0.5\n',
     "fig.toml:3: gait.amble.duty: inconsistent gait"),
    ('[gait.amble]\nphase = [0.0, 0.5, 0.5, 0.0]\n\nduty = 1.5\nperiod_s = 1\n',
     "fig.toml:4: gait.amble.duty: impossible gait"),
    ('[gait.amble]\nphase = [0.0, 0.5, 0.5, 0.0]\nduty = 0.5\nperiods = 1\n',
     "fig.toml:4: gait.amble.periods: unknown key"),
    ('[gait.amble]\nbase = "tripod"\n', "fig.toml:2: gait.amble.base: gait 'tripod' is for a hexapod"),
    ('[gait.amble]\nduty = 0.5\n', "missing required key 'phase'"),
])
def test_gait_table_errors_name_file_line_and_key(text, expect):
    src, t = table_of(text)
    assert gait_from_table(t, ["lf", "rf", "lh", "rh"], hips_in_body=QUAD[[1, 2, 3, 0]]) is None
    with pytest.raises(ConfigError) as e:
        src.raise_if_any()
    assert expect in str(e.value)


MAIN = ("period_s", "duty", "support_s", "transfer_s", "stroke_m", "speed_mps")


def _all_from(free):
    """Every main parameter from the free coordinates (period_s, duty, speed_mps)."""
    p, d, v = free
    return np.array([p, d, d * p, (1 - d) * p, v * d * p, v])


def test_solve_succeeds_exactly_for_independent_triples():
    import itertools
    x0 = np.array([1.3, 0.65, 0.12])
    truth = dict(zip(MAIN, _all_from(x0)))
    jac = np.array([(_all_from(x0 + h) - _all_from(x0 - h)) / 2e-6 for h in np.eye(3) * 1e-6]).T
    n_ok = 0
    for triple in itertools.combinations(range(6), 3):
        independent = np.linalg.matrix_rank(jac[list(triple)], tol=1e-6) == 3
        given = {MAIN[i]: truth[MAIN[i]] for i in triple}
        if independent:
            g = Gait.solve([0.0], **given)
            assert [getattr(g, k) for k in MAIN] == pytest.approx([truth[k] for k in MAIN], rel=1e-9)
            n_ok += 1
        else:
            with pytest.raises(GaitError, match="under-determined"):
                Gait.solve([0.0], **given)
    # 20 triples less 5 dependent ones: eq. 7 (support, stroke, speed) and any three of the timing
    # four (period, duty, support, transfer), which eq. 8 and the duty definition tie to two.
    assert n_ok == 15
