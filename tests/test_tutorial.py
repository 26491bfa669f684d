"""docs/tutorial.md followed word for word on emulated buses: its ```toml blocks saved under the names
their first lines give, its ```sh lines run in order, each exiting 0; `poda emulate RIG` served in this
process (as the command serves it: `emulated_buses`, one pty per bus) so that the builder's hands can
move the servos during `poda calibrate --range`; `PORT=` set to the pty it opened. Also: the 3-joint
recipe quoted is the shipped leg's, and `poda calibrate` says what the figure's pose looks like."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.cli import main
from poda_hw.cli._drivers import emulated_buses
from poda_hw.sim.bus import EmulatedBus
from tests.test_calibrate_range import reads

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
SAVED_AS = re.compile(r"# ([\w.-]+\.toml):")
PER_DEG = 4096 / 360
#: the builder's hands in `poda calibrate --range`: {servo id: [ticks]}: the hips over ±80°, the knees
#: over 0…145° (the right ones, mirrored, 0…−145°)
HANDS = {**{sid: [2048 + round(80.4 * PER_DEG), 2048 - round(80.4 * PER_DEG)] for sid in (1, 3, 5, 7)},
         **{sid: [2048 + round(145.4 * PER_DEG)] for sid in (2, 6)},
         **{sid: [2048 - round(145.4 * PER_DEG)] for sid in (4, 8)}}


def blocks(kind: str) -> list[str]:
    return [b for k, b in re.findall(r"```(\w+)\n(.*?)```", TUTORIAL.read_text(), re.S) if k == kind]


def steps() -> list[tuple[str, str]]:
    """The tutorial in order: ('toml', text) for each saved file, ('sh', line) for each command."""
    out = []
    for kind, text in re.findall(r"```(\w+)\n(.*?)```", TUTORIAL.read_text(), re.S):
        if kind == "toml" and SAVED_AS.match(text):
            out.append(("toml", text))
        elif kind == "sh":
            out += [("sh", line.strip()) for line in text.splitlines() if line.strip()]
    return out


def answers(line: str) -> str:
    """What the builder types at the command's questions: Enter, or y to a change of id."""
    return "y\n" if "--new-id" in line else "\n"


def wait_reads(bus: EmulatedBus, n: int, proc: subprocess.Popen) -> None:
    """Until the command has read the present positions `n` more times (or has ended)."""
    target, deadline = reads(bus) + n, time.monotonic() + 30
    while reads(bus) < target and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)


def by_hand(bus: EmulatedBus, proc: subprocess.Popen) -> None:
    """Once `poda calibrate --range` reads, move each servo through its HANDS ticks (each held for two
    reads), back to the centre, then press Enter and answer y."""
    wait_reads(bus, 1, proc)
    for k in range(max(len(t) for t in HANDS.values())):
        for sid, ticks in HANDS.items():
            if k < len(ticks):
                bus.servo(sid).set_present(ticks[k])
        wait_reads(bus, 2, proc)
    for sid in HANDS:
        bus.servo(sid).set_present(2048)
    wait_reads(bus, 2, proc)
    assert proc.stdin is not None
    proc.stdin.write("\ny\n")
    proc.stdin.close()


def run(line: str, cwd: Path, env: dict, bus: EmulatedBus | None) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(["bash", "-c", line], cwd=cwd, env=env, text=True, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if "--range" in line and bus is not None:
        hands = threading.Thread(target=by_hand, args=(bus, proc), daemon=True)
        hands.start()
        hands.join(timeout=60)
        assert proc.stdout is not None and proc.stderr is not None
        out, err = proc.stdout.read(), proc.stderr.read()
        proc.wait(timeout=60)
    else:
        out, err = proc.communicate(answers(line), timeout=60)
    return subprocess.CompletedProcess(line, proc.returncode, out, err)


@pytest.mark.slow
@pytest.mark.dynamixel
@pytest.mark.sim
def test_the_tutorial_runs_word_for_word_on_emulated_buses(tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    buses: dict = {}
    ports: list[str] = []
    said: dict[str, str] = {}
    try:
        for kind, text in steps():
            if kind == "toml":
                (tmp_path / SAVED_AS.match(text)[1]).write_text(text)
            elif text.startswith("poda emulate "):
                for bus in buses.values():
                    bus.close()
                buses = emulated_buses(load_rig(tmp_path / text.split()[2]))
                ports = [bus.open_pty() for bus in buses.values()]
            elif text.startswith("PORT="):
                env["PORT"] = ports[0]
            else:
                done = run(text, tmp_path, env, buses.get("main"))
                if done.returncode == 3 and "the bus could not keep up" in done.stderr:
                    # the emulated bus runs in this test's process: on a loaded machine (the suite's other
                    # worker) the stream may fall behind and stop itself safely; that step once more
                    done = run(text, tmp_path, env, buses.get("main"))
                assert done.returncode == 0, f"{text}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
                said[text] = done.stdout + done.stderr
                assert not any(s.torque_enabled for b in buses.values() for s in b.servos), text
    finally:
        for bus in buses.values():
            bus.close()
    calibrate = next(v for k, v in said.items() if k.startswith("poda calibrate") and "--range" not in k)
    assert ("The zero pose (every joint at 0 rad) puts each foot, from its hip (x forward, y left, z up): "
            "front_left down 170 mm; front_right down 170 mm; rear_left down 170 mm; rear_right down 170 mm."
            in calibrate)
    assert "changed servo 1 (XL430-W250, 57600 baud) to id 8, 1000000 baud" in "".join(said.values())
    rig = load_rig(tmp_path / "my_rig.toml")
    assert [round(float(j.upper_rad) * 180 / 3.141592653589793) for j in rig.joints] == [80, 145, 80, 0] * 2
    assert (tmp_path / "my_rig.toml.bak").exists() and (tmp_path / "walk.gif").stat().st_size > 0


def test_the_3_joint_recipe_is_the_shipped_servo_quadruped_leg():
    shipped = (ROOT / "configs" / "figures" / "servo_quadruped.toml").read_text()
    recipe = next(b for b in blocks("toml") if "servo_quadruped" in b.splitlines()[0])
    assert all(line in shipped for line in recipe.splitlines()[1:])


def test_every_command_of_the_tutorial_is_a_poda_command_or_names_the_port():
    lines = [t for k, t in steps() if k == "sh"]
    assert lines and all(t.startswith("poda ") or re.fullmatch(r"PORT=/dev/pts/\d+", t) for t in lines)
    assert {t.split()[1] for t in lines if t.startswith("poda ")} >= {
        "check", "emulate", "setup", "find-port", "jog", "calibrate", "walk", "preview", "drive"}


@pytest.mark.dynamixel
@pytest.mark.parametrize("pose, said", [
    ("zero", "The zero pose (every joint at 0 rad) puts each foot, from its hip (x forward, y left, z up): "
             "front_left down 170 mm; front_right down 170 mm; rear_left down 170 mm; rear_right down 170 mm."),
    ("reference", "The reference pose (the figure standing at its reference pose) puts each foot, from its "
                  "hip (x forward, y left, z up): front_left down 140 mm;"),
])
def test_calibrate_says_what_the_pose_looks_like(pose, said, tmp_path, capsys, monkeypatch):
    rig = tmp_path / "dxl_quadruped.toml"
    shutil.copy(resolve_rig("dxl_quadruped"), rig)
    r, w = os.pipe()
    os.write(w, b"\n")
    os.close(w)
    monkeypatch.setattr("sys.stdin", os.fdopen(r, "r"))
    main(["calibrate", str(rig), "--pose", pose, "--port", "emulated"])
    err = capsys.readouterr().err
    assert said in err and err.index("Hold the puppet") < err.index(said)
