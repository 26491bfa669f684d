"""Figure configs: the shipped figures load and stand, `like` and `mirror` copy exactly, and every file
of the broken corpus (tests/data/broken_figures) is refused with one line naming file, line and key."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from poda_hw.cli import main
from poda_hw.figure.loader import load_figure, shipped_figures
from poda_hw.limb.ik import task_error
from poda_hw.limb.kinematics import pose

BROKEN = sorted((Path(__file__).parent / "data" / "broken_figures").glob("*.toml"))
SHIPPED = {p.stem: p for p in shipped_figures()}
S = np.diag([1.0, -1.0, 1.0, 1.0])          # the sagittal mirror y → −y
EXPECT = re.compile(r"^# (?P<what>.+?) -> (?:line (?P<line>\d+))?(?:, )?(?P<key>\S+)?$")


def expectation(path: Path) -> tuple[int | None, str | None]:
    """(line, key path) that line 1 of a broken file says the problem must name."""
    m = EXPECT.match(path.read_text().splitlines()[0])
    assert m, f"{path.name}: line 1 must be '# what is wrong -> line N, key.path'"
    return (int(m["line"]) if m["line"] else None), m["key"]


def expected_prefix(path: Path) -> str:
    line, key = expectation(path)
    where = str(path) if line is None else f"{path}:{line}"
    return f"{where}: {key}: " if key else f"{where}: "


# -- the broken corpus ------------------------------------------------------------------------------
def test_the_corpus_is_large_and_every_file_says_what_is_wrong():
    assert len(BROKEN) >= 20
    for p in BROKEN:
        line, key = expectation(p)
        assert line is not None or key is not None, p.name


@pytest.mark.parametrize("path", BROKEN, ids=[p.stem for p in BROKEN])
def test_a_broken_figure_is_refused_in_one_line_naming_file_line_and_key(path, capsys):
    assert main(["check", str(path)]) == 1
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(expected_prefix(path)), (lines[0], expected_prefix(path))
    assert len(lines[0]) > len(expected_prefix(path))           # and says what is wrong
    assert "Traceback" not in err and out == ""


def test_the_installed_command_refuses_every_broken_file_without_a_traceback():
    poda = Path(sys.executable).parent / "poda"
    proc = subprocess.run([str(poda), "check", *map(str, BROKEN)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == len(BROKEN)
    for path, line in zip(BROKEN, lines):
        assert line.startswith(expected_prefix(path)), line


def test_a_missing_file_is_one_line_too(capsys, tmp_path):
    assert main(["check", str(tmp_path / "nope.toml")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err == [f"{tmp_path / 'nope.toml'}: no such file"]


def test_a_figure_that_validates_is_not_scanned_for_its_key_lines(monkeypatch):
    """The lines are found at the first message (the corpus above: each names its line), not at every
    load (~10 ms of a first frame, issue 18)."""
    def scan(text):
        raise AssertionError("a valid figure's key lines were scanned")
    monkeypatch.setattr("poda_hw.config.schema.key_lines", scan)
    assert load_figure(SHIPPED["servo_quadruped"]).n_joints == 12


def test_nameless_sections_and_chains_are_reported_missing_not_duplicate(capsys, tmp_path):
    path = tmp_path / "nameless.toml"
    chain = '[[chain]]\nparent = "body"\nkind = "leg"\njoints = [{a = 0.1}]\n'
    path.write_text('[figure]\nname = "x"\n[[section]]\nmass_kg = 1.0\n[[section]]\nmass_kg = 1.0\n'
                    + chain + chain)
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    named = re.findall(r"(section\[\d\]|chain\[\d\]): missing required key 'name'", err)
    assert named == ["section[0]", "section[1]", "chain[0]", "chain[1]"] and "duplicate" not in err


# -- the shipped figures ----------------------------------------------------------------------------
def test_all_five_figures_ship():
    assert {"poda_quadruped", "insect14", "hexapod", "biped", "servo_quadruped"} <= set(SHIPPED)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_a_shipped_figure_passes_check(name, capsys):
    assert main(["check", name]) == 0
    out, err = capsys.readouterr()
    assert err == "" and f"{name}:" in out


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_a_shipped_figure_stands_on_its_reference_feet(name):
    fig = load_figure(name)
    poses = fig.section_poses(fig.reference_q)
    for c in fig.legs:
        q = fig.q_of(fig.reference_q, c.name)
        assert np.linalg.norm(task_error(c, q, c.reference_in_parent)) < 1e-6, c.name
        assert np.all(q - c.lower > np.radians(1.0)) and np.all(c.upper - q > np.radians(1.0)), c.name
        # hips where the body is: inside the parent section's box
        hip_in_section = c.base[:3, 3]
        assert np.all(np.abs(hip_in_section) <= fig.section(c.parent).size_m / 2 + 1e-9), c.name
    feet = fig.feet_in_body(fig.reference_q)
    hips = fig.hips_in_body()
    assert np.all(feet[:, 2] < hips[:, 2]) and np.all(feet[:, 2] < 0.0)
    # every foot below its section's box, all feet on one level: the body stands level
    for c, foot in zip(fig.legs, feet):
        P = poses[c.parent]
        assert foot[2] < P[2, 3] - fig.section(c.parent).size_m[2] / 2, c.name
    assert np.ptp(feet[:, 2]) < 1e-6
    # left feet left of the body, right feet right of it
    for c, foot in zip(fig.legs, feet):
        if "left" in c.name:
            assert foot[1] > 0.0, c.name
        if "right" in c.name:
            assert foot[1] < 0.0, c.name


def test_poda_animal_has_63_joints_in_the_papers_arrangement():
    fig = load_figure("poda_quadruped")
    assert fig.n_joints == 63
    assert [s.name for s in fig.sections] == ["front", "rear"]
    spine, neck = fig.chain("spine"), fig.chain("neck")
    assert spine.n == 18 and spine.child == "rear" and not spine.is_leg and spine.parent == "front"
    assert neck.n == 9 and not neck.is_leg and neck.child is None
    assert len(fig.legs) == 4 and all(c.n == 9 for c in fig.legs)
    assert {c.name: c.parent for c in fig.legs} == {"front_left": "front", "front_right": "front",
                                                     "rear_left": "rear", "rear_right": "rear"}
    # at the spine's centre angles the rear section is level, aligned with the front, straight behind
    rear = fig.section_poses(fig.center)["rear"]
    np.testing.assert_allclose(rear[:3, :3], np.eye(3), atol=1e-12)
    assert rear[0, 3] < -0.5 and abs(rear[1, 3]) < 1e-12 and abs(rear[2, 3]) < 1e-12
    # about 1 m long, legs about 0.6 m
    length = fig.section("front").size_m[0] / 2 - (rear[0, 3] - fig.section("rear").size_m[0] / 2)
    assert 0.8 < length < 1.2
    assert all(0.5 < c.reach() < 0.8 for c in fig.legs)
    # the head stands above and ahead of the chest
    head = neck.position(fig.q_of(fig.reference_q, "neck"))
    assert head[0] > fig.section("front").size_m[0] / 2 and head[2] > fig.section("front").size_m[2] / 2


def test_insect_has_fourteen_legs_seven_a_side():
    fig = load_figure("insect14")
    assert len(fig.legs) == 14 and len(fig.chains) == 14
    hips = fig.hips_in_body()
    assert np.sum(hips[:, 1] > 0) == 7 and np.sum(hips[:, 1] < 0) == 7
    assert np.ptp(hips[:, 0]) > 0.35 and fig.root.size_m[0] == pytest.approx(0.5)


def test_hexapod_is_eighteen_ax12a_joints_on_six_named_legs():
    fig = load_figure("hexapod")
    assert fig.n_joints == 18
    assert fig.leg_names == ["front_left", "middle_left", "rear_left", "front_right", "middle_right", "rear_right"]
    assert all(c.joint_names == ["coxa", "femur", "tibia"] for c in fig.legs)
    assert fig.joint_names[:3] == ["front_left.coxa", "front_left.femur", "front_left.tibia"]
    limit = np.radians(150.0)
    assert np.all(fig.lower >= -limit) and np.all(fig.upper <= limit)


def test_biped_has_two_legs_of_at_least_five_joints():
    fig = load_figure("biped")
    assert fig.leg_names == ["left", "right"]
    assert fig.n_joints >= 10 and all(c.n >= 5 for c in fig.legs)
    assert {"hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch"} <= set(fig.chain("left").joint_names)


def test_servo_quadruped_has_twelve_joints():
    fig = load_figure("servo_quadruped")
    assert fig.n_joints == 12 and len(fig.legs) == 4


# -- like and mirror --------------------------------------------------------------------------------
def copies(kind: str) -> list[tuple[str, str, str]]:
    """(figure, chain, prototype) for every chain of the shipped figures that uses `kind`."""
    out = []
    for name, path in sorted(SHIPPED.items()):
        for t in tomllib.loads(path.read_text())["chain"]:
            if kind in t:
                out.append((name, t["name"], t[kind]))
    return out


MIRRORS = copies("mirror")
LIKES = copies("like")


@pytest.mark.parametrize("figure,name,proto", MIRRORS, ids=[f"{f}.{n}" for f, n, _ in MIRRORS])
def test_a_mirrored_chain_is_the_exact_mirror_image(figure, name, proto):
    fig = load_figure(figure)
    a, b = fig.chain(proto), fig.chain(name)
    assert b.kinds == a.kinds and b.joint_names == a.joint_names and b.parent == a.parent
    rot = ~a.prismatic
    np.testing.assert_allclose(b.lower[rot], -a.upper[rot])
    np.testing.assert_allclose(b.upper[rot], -a.lower[rot])
    np.testing.assert_allclose(b.center[rot], -a.center[rot])
    np.testing.assert_allclose(b.gain, a.gain)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(a.lower, a.upper)
        qm = np.where(rot, -q, q)
        np.testing.assert_allclose(b.forward(qm), S @ a.forward(q) @ S, atol=1e-12)
        pa, pb = a.position(q), b.position(qm)
        np.testing.assert_allclose(pb, pa * [1.0, -1.0, 1.0], atol=1e-12)
    if a.is_leg:
        np.testing.assert_allclose(b.reference_in_parent, a.reference_in_parent * [1.0, -1.0, 1.0], atol=1e-12)
        qa, qb = fig.q_of(fig.reference_q, proto), fig.q_of(fig.reference_q, name)
        np.testing.assert_allclose(qb, np.where(rot, -qa, qa), atol=1e-6)


def test_mirror_pairs_cover_every_right_side_leg():
    mirrored = {(f, n) for f, n, _ in MIRRORS}
    for name in ("poda_quadruped", "hexapod", "biped", "insect14"):
        for c in load_figure(name).legs:
            if "right" in c.name:
                assert (name, c.name) in mirrored


@pytest.mark.parametrize("figure,name,proto", LIKES, ids=[f"{f}.{n}" for f, n, _ in LIKES])
def test_like_copies_joints_and_keeps_what_the_chain_overrides(figure, name, proto):
    fig = load_figure(figure)
    a, b = fig.chain(proto), fig.chain(name)
    for attr in ("dh", "lower", "upper", "center", "gain", "link_mass_kg"):
        np.testing.assert_array_equal(getattr(b, attr), getattr(a, attr), err_msg=attr)
    assert b.kinds == a.kinds and b.joint_names == a.joint_names and b.is_leg == a.is_leg
    table = next(t for t in tomllib.loads(SHIPPED[figure].read_text())["chain"] if t["name"] == name)
    if "hip_xyz_m" in table:
        np.testing.assert_allclose(b.base[:3, 3], table["hip_xyz_m"])
    ref_b = b.reference_in_parent - b.base[:3, 3]
    if "reference_from_hip_m" in table:
        np.testing.assert_allclose(ref_b, table["reference_from_hip_m"])
    else:   # copied, as an offset from the hip
        np.testing.assert_allclose(ref_b, a.reference_in_parent - a.base[:3, 3])


def _without_gaits(text: str) -> str:
    """A figure file's text without its [gaits.NAME] tables (their named base gaits fit its own legs,
    not a copy with legs added)."""
    return re.sub(r"\[gaits\.\w+\][^\[]*", "", text)


def test_like_and_mirror_without_a_hip_copy_the_prototypes_mount(tmp_path):
    text = SHIPPED["servo_quadruped"].read_text()
    fig = load_figure(SHIPPED["servo_quadruped"])
    assert "rear_right" in text
    fl, fr = fig.chain("front_left"), fig.chain("front_right")
    np.testing.assert_allclose(fr.base, S @ fl.base @ S)
    # a like without hip keys is mounted where its prototype is
    p = tmp_path / "twin.toml"
    p.write_text(_without_gaits(text) + '\n[[chain]]\nname = "twin"\nlike = "front_left"\n')
    twin = load_figure(p).chain("twin")
    np.testing.assert_array_equal(twin.base, fl.base)
    np.testing.assert_array_equal(twin.reference_in_parent, fl.reference_in_parent)


def test_a_copy_that_gives_one_hip_key_keeps_the_prototypes_other(tmp_path):
    text = SHIPPED["servo_quadruped"].read_text()
    fl = load_figure(SHIPPED["servo_quadruped"]).chain("front_left")
    p = tmp_path / "copies.toml"
    p.write_text(_without_gaits(text)
                 + '\n[[chain]]\nname = "moved"\nlike = "front_left"\nhip_xyz_m = [0.0, 0.045, 0.0]\n'
                 '\n[[chain]]\nname = "turned"\nmirror = "front_left"\nhip_rpy_deg = [0, 90, 10]\n')
    fig = load_figure(p)
    moved, turned = fig.chain("moved"), fig.chain("turned")
    np.testing.assert_array_equal(moved.base[:3, :3], fl.base[:3, :3])           # rotation kept
    np.testing.assert_array_equal(moved.base[:3, 3], [0.0, 0.045, 0.0])
    np.testing.assert_allclose(turned.base[:3, 3], fl.base[:3, 3] * [1, -1, 1])  # position mirrored
    np.testing.assert_allclose(turned.base[:3, :3], pose((0, 0, 0), np.radians([0, 90, 10]))[:3, :3])


# -- docs/config.md ---------------------------------------------------------------------------------
DOC = Path(__file__).parent.parent / "docs" / "config.md"


def test_the_worked_example_in_the_docs_loads_and_is_as_described(tmp_path):
    block = re.search(r"```toml\n(.*?)```", DOC.read_text(), re.S).group(1)
    p = tmp_path / "two_legs.toml"
    p.write_text(block)
    fig = load_figure(p)
    left, right = fig.chain("middle_left"), fig.chain("middle_right")
    np.testing.assert_allclose(left.position(np.radians([0, 20, -110])) - left.base[:3, 3],
                               [0.0, 0.114, -0.109], atol=5e-4)
    np.testing.assert_allclose(right.base[:3, 3], [0.0, -0.10, 0.0])
    np.testing.assert_allclose(right.dh[0, 1], np.radians(-90))
    np.testing.assert_allclose(np.degrees([right.lower[2], right.upper[2], right.center[2]]), [-45, 145, 110])
    np.testing.assert_allclose(right.reference_in_parent - right.base[:3, 3], [0.0, -0.114, -0.109])


def test_every_key_the_shipped_figures_use_is_documented():
    doc = DOC.read_text()
    keys = set()
    for path in SHIPPED.values():
        data = tomllib.loads(path.read_text())
        keys |= set(data) | set(data.get("figure", {}))
        for s in data["section"]:
            keys |= set(s)
        for c in data["chain"]:
            keys |= set(c)
            for j in c.get("joints", []):
                keys |= set(j)
    missing = sorted(k for k in keys if f"`{k}`" not in doc and f"`[{k}]`" not in doc and f"`[[{k}]]`" not in doc)
    assert not missing, missing
