"""The studio's editing, server side: the figure file held as a tomlkit document (an edit changes
its line and nothing else; a refused one names file, line and key and changes nothing), the live
`figure` command (its [gaits] taken by a walking engine, anything else refused with the engine as it
was), the editors' controls (a refused value put back; an accepted one sent), and Save (a backup, `poda
check` passes, the frames of the saved file equal the studio document's)."""

from __future__ import annotations

import copy
import difflib
import shutil

import numpy as np
import pytest

pytest.importorskip("viser")
pytest.importorskip("tomlkit")

import tomlkit  # noqa: E402
import viser  # noqa: E402

from poda_hw.errors import PodaError  # noqa: E402
from poda_hw.figure.loader import load_figure, resolve_figure  # noqa: E402
from poda_hw.live.commands import Command, apply  # noqa: E402
from poda_hw.live.inbox import Inbox  # noqa: E402
from poda_hw.live.performer import Performer  # noqa: E402
from poda_hw.locomotion.engine import Engine  # noqa: E402
from poda_hw.locomotion.path import parse_path  # noqa: E402
from poda_hw.studio.document import FigureDocument  # noqa: E402
from poda_hw.studio.editors import Editors, phase_label  # noqa: E402
from tests.test_drive import run_cli  # noqa: E402

pytestmark = pytest.mark.studio

RATE_HZ = 50.0
#: the walk gait's phases edited: the rear pair swapped (a lateral sequence the other way round)
SWAPPED = {"front_left": 0.0, "front_right": 0.5, "rear_left": 0.75, "rear_right": 0.25}


def inline(values: dict) -> tomlkit.items.InlineTable:
    t = tomlkit.inline_table()
    t.update(values)
    return t


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    """A copy of the shipped servo_quadruped, its document and an engine walking it 2 s."""
    path = tmp_path_factory.mktemp("edit") / "quad.toml"
    shutil.copy(resolve_figure("servo_quadruped"), path)
    doc = FigureDocument.load(path)
    engine = Engine(doc.figure, rate_hz=RATE_HZ)
    for _ in range(int(2 * RATE_HZ)):
        engine.step()
    return path, doc, engine


def diff(a: str, b: str) -> list[str]:
    return [line for line in difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm="", n=0)
            if line[:1] in "+-" and not line.startswith(("+++", "---"))]


def test_an_edit_changes_its_own_line_and_keeps_the_comments(original):
    _, doc, _ = original
    new = doc.edit(("chain", "front_left", "reference_from_hip_m"), [0.0, 0.03, -0.13])
    assert diff(doc.text, new.text) == [
        "-reference_from_hip_m = [0.0, 0.030, -0.140]   # mid-stance foot, from the hip, in body axes",
        "+reference_from_hip_m = [0.0, 0.03, -0.13]   # mid-stance foot, from the hip, in body axes"]
    assert np.allclose(new.figure.chain("front_left").reference_in_parent[2] - 0.01,
                       doc.figure.chain("front_left").reference_in_parent[2])
    # a new key goes at the end of its table, before the comments that lead into the next one
    phased = doc.edit(("gaits", "walk", "phase"), inline(SWAPPED))
    lines = phased.text.splitlines()
    i = lines.index("phase = {front_left = 0.0, front_right = 0.5, rear_left = 0.75, rear_right = 0.25}")
    assert lines[i - 1] == "period_s = 2.5" and lines[i + 1] == "" and lines[i + 2].startswith("# A walking trot")
    np.testing.assert_array_equal(phased.figure.gaits["walk"].phase, [0.0, 0.5, 0.75, 0.25])
    # a table the file lacks is added; None removes the key again
    heavy = doc.edit(("dynamics", "mass_kg"), 2.0)
    assert heavy.figure.dynamics.mass_kg == 2.0 and heavy.get(("dynamics", "mass_kg")) == 2.0
    assert heavy.edit(("dynamics", "mass_kg"), None).figure.dynamics.mass_kg is None


@pytest.mark.parametrize(("key", "value", "said"), [
    (("dynamics", "mass_kg"), -1.0, "quad.toml:{line}: dynamics.mass_kg: must be in (0, 100000], got -1"),
    (("chain", "front_left", "reference_from_hip_m"), [0.0, 0.0, -1.0],
     "quad.toml:45: chain[0].reference_from_hip_m: reference leg position is out of reach"),
    (("gaits", "walk", "duty"), 1.5, "quad.toml:{line}: gaits.walk.duty: impossible gait: duty=1.5"),
    (("gaits", "walk", "phase"), inline({**SWAPPED, "rear_right": 1.0}), "gaits.walk.phase.rear_right: must be in"),
    (("dynamics", "mass"), 1.0, "dynamics.mass: unknown key"),
    (("figure", "name", "x"), 1.0, "figure.name.x: figure.name is not a table of the figure file"),
])
def test_a_refused_edit_says_file_line_and_key_in_one_line_and_changes_nothing(original, key, value, said):
    _, doc, _ = original
    text = doc.text
    with pytest.raises(PodaError) as e:
        doc.edit(key, value)
    line = str(e.value)
    assert "\n" not in line
    assert said.split("{line}")[-1] in line and said.split(":")[0] in line if "{line}" in said else said in line
    assert doc.text == text


def test_the_figure_command_carries_the_text_and_is_refused_when_empty(original):
    _, doc, _ = original
    c = Command.make("figure", doc.text)
    assert Command.from_json(c.to_json()) == c and str(c) == f"figure ({len(doc.text.splitlines())} lines)"
    for bad in ("", "   ", 3.0):
        with pytest.raises(PodaError, match="command figure: argument 1 must be a config file's text"):
            Command.make("figure", bad)


def test_a_walking_engine_takes_a_gait_edit_live_and_refuses_the_rest_unchanged(original):
    _, doc, walking = original
    engine = copy.deepcopy(walking)
    phased = doc.edit(("gaits", "walk", "phase"), inline(SWAPPED))
    for text, why in [
        (doc.edit(("chain", "front_left", "foot_radius_m"), 0.02).text,
         r"figure: chain.front_left.foot_radius_m changed; a walking engine takes only"),
        (doc.edit(("gaits", "walk", "period_s"), 0.01).text, r"gait period 0.01 s is under 4 frames"),
        ("[figure]\nname = 3\n", r"quad.toml:2: figure.name: must be a string"),
    ]:
        before = copy.deepcopy(engine)
        with pytest.raises(PodaError, match=why):
            apply(engine, Command.make("figure", text))
        assert engine.figure is before.figure or engine.figure.text == before.figure.text
        a = np.array([engine.step().q for _ in range(20)])
        b = np.array([before.step().q for _ in range(20)])
        np.testing.assert_array_equal(a, b)
    apply(engine, Command.make("figure", phased.text))
    np.testing.assert_array_equal(engine.gait.phase, [0.0, 0.5, 0.75, 0.25])
    assert engine.figure.chains is walking.figure.chains          # the engine's tables' chains, shared
    frames = [engine.step() for _ in range(int(3 * 2.5 * RATE_HZ))]  # three periods: every leg retimed
    assert max(f.residual_m.max() for f in frames) < 1e-6
    copy.deepcopy(engine)


class Told:
    def __init__(self):
        self.commands, self.lines = [], []

    def add_command(self, k, source, json_text):
        self.commands.append((k, source, json_text))


def test_the_performer_records_a_figure_command_taken(original):
    _, doc, walking = original
    inbox, told = Inbox(), Told()
    performer = Performer(copy.deepcopy(walking), inbox, recorder=told, frames=40, say=told.lines.append)
    frames = iter(performer)
    next(frames)
    text = doc.edit(("gaits", "walk", "phase"), inline(SWAPPED)).text
    inbox.put(Command.make("figure", text), "studio")
    list(frames)
    assert performer.applied == 1 and told.lines == []
    assert [(s, Command.from_json(j).args[0]) for _, s, j in told.commands] == [("studio", text)]


@pytest.fixture(scope="module")
def editors(original, tmp_path_factory):
    """The editors on a viser server (no browser: their values set as the page would), over a
    document of a figure file of their own."""
    path = tmp_path_factory.mktemp("editors") / "quad.toml"
    shutil.copy(original[0], path)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    inbox, lines = Inbox(), []
    eds = Editors(server, inbox, FigureDocument.load(path), lines.append, gait=lambda: "walk")
    yield eds, inbox, lines, path
    server.stop()


def test_the_editors_refuse_a_value_put_it_back_and_send_an_accepted_one(editors):
    eds, inbox, lines, path = editors
    knob = eds.phase["rear_right"]
    assert knob.label == phase_label("rear_right") == "Phase rear_right (cycles)"
    knob.value = 1.2
    assert lines[-1].startswith("refused: ") and "gaits.walk.phase.rear_right" in lines[-1]
    assert knob.value == pytest.approx(0.75) and inbox.take() == []
    eds.phase["rear_left"].value, eds.phase["rear_right"].value = 0.75, 0.25
    sent = [a.command for a in inbox.take()]
    assert [c.kind for c in sent] == ["figure", "figure"] and lines[-1].startswith("sent gaits.walk.phase = {")
    np.testing.assert_array_equal(eds.document.figure.gaits["walk"].phase, [0.0, 0.5, 0.75, 0.25])
    assert sent[-1].args[0] == eds.document.text
    eds.dynamics["mass_kg"].value = -2.0
    assert "dynamics.mass_kg: must be in (0, 100000], got -2" in lines[-1]
    assert eds.dynamics["mass_kg"].value == pytest.approx(0.85)
    eds.dynamics["mass_kg"].value = 1.5                           # valid and live: sent
    assert lines[-1].endswith(": taken live") and [a.command.kind for a in inbox.take()] == ["figure"]
    eds.dynamics["gravity_mps2"].value = 5.0                      # and gravity
    assert lines[-1].endswith(": taken live") and [a.command.kind for a in inbox.take()] == ["figure"]
    eds.refused_line("refused figure (5 lines) (studio) before frame 9: the walk-through failed")
    assert eds.document.figure.gaits["walk"].phase[3] == pytest.approx(0.75)   # back before the last sent
    assert [h.value for h in eds.phase.values()] == pytest.approx([0.0, 0.5, 0.25, 0.75])   # and shown


def test_save_keeps_a_backup_passes_poda_check_and_walks_the_studio_s_frames(editors):
    eds, _, lines, path = editors
    before = path.read_text()
    eds.document = eds.document.edit(("gaits", "walk", "phase"), inline(SWAPPED))
    eds.save.value = True                                         # the click
    assert lines[-1] == f"saved {path} (the previous file kept as quad.toml.bak)"
    assert path.with_name("quad.toml.bak").read_text() == before and path.read_text() == eds.document.text
    code, err = run_cli(["check", "-q", str(path)])
    assert code == 0, err
    ours, saved = Engine(eds.document.figure, rate_hz=RATE_HZ), Engine(load_figure(path), rate_hz=RATE_HZ)
    a = [ours.step() for _ in range(150)]
    b = [saved.step() for _ in range(150)]
    for name in ("q", "body_in_world", "feet_in_world"):
        np.testing.assert_array_equal(np.array([getattr(f, name) for f in a]), np.array([getattr(f, name) for f in b]))


def released(handle, xy) -> None:
    """A drag of `handle` to `xy` let go, as the page reports it (the update callbacks, phase "end")."""
    handle.position = (*xy, 0.0)
    for callback in handle._impl_aux.update_cb:
        callback(viser.TransformControlsEvent(None, None, handle, "end"))


def test_a_reference_handle_dragged_sets_the_leg_s_reference_from_its_hip(editors):
    eds, inbox, lines, _ = editors
    handle = eds.references["front_left"]
    x, y, _ = handle.position
    assert (x, y) == pytest.approx((0.09, 0.075))               # hip (0.09, 0.045) + (0, 0.030) from it
    released(handle, (x + 0.01, y))
    assert eds.document.get(("chain", "front_left", "reference_from_hip_m")) == pytest.approx([0.01, 0.03, -0.14])
    assert lines[-1].endswith(": taken live") and [a.command.kind for a in inbox.take()] == ["figure"]
    released(handle, (x + 1.0, y))                               # out of reach: refused, the handle back
    assert "reference leg position is out of reach" in lines[-1]
    assert handle.position[0] == pytest.approx(x + 0.01)


def test_a_path_point_dragged_sends_the_path_through_the_points_and_the_engine_walks_it(editors, original):
    eds, inbox, lines, _ = editors
    inbox.take()
    released(eds.points[2], (1.0, 0.4))
    (sent,) = [a.command for a in inbox.take()]
    assert sent.kind == "path" and sent.args == ("points:0.0000,0.0000;0.5000,0.0000;1.0000,0.4000",)
    eds.add_point.value = True
    eds.delete_point.value = True
    eds.delete_point.value = True
    assert [a.command.args[0].count(";") + 1 for a in inbox.take()] == [4, 3, 2]
    eds.delete_point.value = True
    assert lines[-1] == "refused: a path has two points at least" and inbox.take() == []
    path = parse_path(sent.args[0])
    assert path.length_m > 1.0 and np.allclose(path.spline.value(0.0), 0.0)
    engine = copy.deepcopy(original[2])
    apply(engine, sent)
    assert engine.path.name == "points:3"
    for spec, why in [("points:0,0", "at least two points"), ("points:0,0;0,0", "coincide"),
                      ("points:0,0;a,1", "x,y pairs"), ("points:0,0;1e9,0", "within")]:
        with pytest.raises(PodaError, match=why):
            parse_path(spec)
