"""Fuzzing a rig file through a whole run: the shipped dxl_quadruped rig (with limits, zero offsets and
speeds added to some joints) gets hostile or perturbed values, then `poda walk servo_quadruped --rig
MUTANT --port emulated` runs in process. Every run streams (exit 0, or 3 on a safe stop) or is refused
(exit 1, every line `poda walk: ...`); no other exception escapes `main`, and on every emulated bus
the run built every servo ends with its torque off (read from the emulator's side)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from poda_hw.bridge.rig import resolve_rig
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import cli_with_emulated_buses
from tests.depth import depth

pytestmark = [pytest.mark.slow, pytest.mark.dynamixel]

BASE = (resolve_rig("dxl_quadruped").read_text()
        .replace('hip    = { id =  2, shaft = "+y" }',
                 'hip    = { id =  2, shaft = "+y", limits_deg = [-60, 60], zero_offset_deg = 5, '
                 'max_speed_rad_s = 5.0 }')
        .replace('knee   = { id = 12, shaft = "-y" }', 'knee   = { id = 12, shaft = "-y", zero_offset_ticks = -30 }'))
NUMBER = re.compile(r"(?<![\w.])-?\d[\d_]*(\.\d+)?([eE][-+]?\d+)?(?![\w.])")
HOSTILE = ["1e308", "-1e308", "nan", "inf", "-inf", "-1", "0", "1e-9", "9" * 400, "253", "4_000_000", '"x"',
           "true", "[1, 2]"]


@st.composite
def mutant(draw) -> str:
    """BASE with one to three numbers replaced: hostile, or scaled / nudged (often still valid)."""
    text = BASE
    for _ in range(draw(st.integers(1, 3))):
        m = draw(st.sampled_from(list(NUMBER.finditer(text))))
        value = float(m.group().replace("_", ""))
        new = draw(st.sampled_from(HOSTILE) | st.sampled_from(
            [f"{value * k:g}" for k in (0.5, 0.9, 1.1, 2.0)] + [f"{value + d:g}" for d in (-1, 1)]))
        text = text[:m.start()] + new + text[m.end():]
    return text


def walk(rig: Path) -> tuple[int, list[str], list[EmulatedBus]]:
    """(exit code, stderr lines, the emulated buses built) of a short `poda walk --rig` in process."""
    with pytest.MonkeyPatch.context() as mp:
        return cli_with_emulated_buses(["walk", "servo_quadruped", "--rig", str(rig), "--port", "emulated",
                                        "--seconds", "0.3", "--period", "2.5", "--soft-start", "0.05"], mp)


@settings(**depth(25, 10), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(text=mutant())
def test_a_mutated_rig_streams_or_is_refused_and_torque_ends_off(tmp_path, text):
    rig = tmp_path / "mutant.toml"
    rig.write_text(text)
    code, err, buses = walk(rig)
    event(f"exit {code}")
    assert code in (0, 1, 3), err
    if code == 1:
        assert err and all(line.startswith("poda walk: ") for line in err), err
        assert not any(s.torque_enabled for bus in buses for s in bus.servos)
    assert "Traceback" not in "\n".join(err)
    torque_on = [(s.id, bus) for bus in buses for s in bus.servos if s.torque_enabled]
    assert not torque_on, err
