"""Fuzzing `poda replay` with damaged recordings: a valid one from `poda walk --record`, its bytes cut,
flipped and spliced, its arrays given NaN, inf and huge values, other shapes and dtypes, strings, or
removed. Every run either streams (exit 0) or exits 1 with exactly one `poda replay: ...` line having
built no driver; no other exception escapes `main`, no warning is printed, and on every emulated bus
the replay built, every servo ends with its torque off (read from the emulator's side)."""

from __future__ import annotations

import io
import warnings
import zipfile
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from poda_hw.bridge.rig import load_rig
from poda_hw.cli import main
from poda_hw.cli import replay as replay_cli
from poda_hw.sim.bus import EmulatedBus
from tests.conftest import cli_with_emulated_buses
from tests.depth import depth

pytestmark = [pytest.mark.slow, pytest.mark.dynamixel]

RIG = load_rig("dxl_quadruped")
HOSTILE = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, -1.0, 1e-300, 5e-324, 2.0**63]


class Walk:
    """A valid 0.5 s recording of servo_quadruped at 100 Hz: its bytes and arrays, and a folder for the
    mutants."""

    def __init__(self, folder: Path):
        self.folder = folder
        path = folder / "walk.npz"
        with redirect_stdout(io.StringIO()):
            assert main(["walk", "servo_quadruped", "--seconds", "0.5", "--record", str(path)]) == 0
        self.data = path.read_bytes()
        self.arrays = dict(np.load(path))

    def __repr__(self) -> str:
        return f"Walk({self.folder})"


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Walk:
    return Walk(tmp_path_factory.mktemp("fuzz"))


def mutate_bytes(data: bytes, draw) -> bytes:
    """`data` truncated, bit-flipped or spliced."""
    n = len(data)
    how = draw(st.sampled_from(["truncate", "flip", "splice"]))
    if how == "truncate":
        return data[:draw(st.integers(0, n - 1))]
    if how == "flip":
        out = bytearray(data)
        for at, bit in draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, 7)), min_size=1, max_size=4)):
            out[at] ^= 1 << bit
        return bytes(out)
    at, cut = draw(st.integers(0, n)), draw(st.integers(0, 64))
    return data[:at] + draw(st.binary(max_size=64)) + data[at + cut:]


def npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


def mutate_array(a: np.ndarray, draw):
    """`a` with a hostile value, another shape or dtype, replaced by a string or an object array, or
    None (removed); or bytes, its .npy file damaged (written into the archive with a valid CRC)."""
    how = draw(st.sampled_from(["value", "shape", "dtype", "string", "object", "remove", "npy"]))
    if how == "value":
        out = np.array(a, dtype=float) if a.dtype.kind in "iufb" else np.array([0.0])
        out.flat[draw(st.integers(0, max(0, out.size - 1)))] = draw(st.sampled_from(HOSTILE) | st.floats())
        return out.reshape(a.shape) if out.size == a.size and a.size else out
    if how == "shape":
        return draw(st.sampled_from([a[:-1], a[..., None], a.T, a.ravel(), a[:0], np.concatenate([a, a])]
                                    if a.ndim else [a[None], a[None, None], np.array([])]))
    if how == "dtype":
        kind = draw(st.sampled_from([np.int64, np.int8, np.uint64, bool, np.float32, complex, str, bytes]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NaN → int in the mutant itself
            try:
                return a.astype(kind)
            except ValueError:  # text that is not a number
                return np.zeros(a.shape, kind)
    if how == "string":
        return np.array(draw(st.text(max_size=8)))
    if how == "object":
        return np.array([None, {"a": 1}], dtype=object)
    if how == "remove":
        return None
    return mutate_bytes(npy_bytes(a), draw)


def write_arrays(path: Path, arrays: dict, compress: bool) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as z:
        for k, v in arrays.items():
            if v is not None:
                z.writestr(k + ".npy", v if isinstance(v, bytes) else npy_bytes(v))


def replay(path: Path) -> tuple[int, list[str], list[EmulatedBus]]:
    """(exit code, stderr lines, the emulated buses built) of `poda replay path` in process."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(replay_cli, "load_rig", lambda _: RIG)  # loaded once: the rig is not what is fuzzed
        return cli_with_emulated_buses(["replay", str(path), "--rig", "dxl_quadruped", "--port", "emulated",
                                        "--soft-start", "0"], mp)


@settings(**depth(120, 30), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_any_damaged_recording_streams_or_is_refused_in_one_line_with_torque_off(walk, data):
    draw = data.draw
    path = walk.folder / "mutant.npz"
    if draw(st.booleans()):
        path.write_bytes(mutate_bytes(walk.data, draw))
    else:
        mutant = dict(walk.arrays)
        keys = sorted(mutant) + ["frame_index", "extra"]
        for key in draw(st.lists(st.sampled_from(keys), min_size=1, max_size=3, unique=True)):
            mutant[key] = mutate_array(mutant.get(key, np.arange(len(walk.arrays["t"]))), draw)
        write_arrays(path, mutant, draw(st.booleans()))
    code, err, buses = replay(path)
    event(f"exit {code}")
    # a valid mutant streams; on a loaded test machine the stream may fall behind its rate and stop
    # itself safely (exit 3, one line): that is the stream's own fault path, not the recording's
    behind = code == 3 and len(err) == 1 and "could not keep up" in err[0] and err[0].endswith("torque off")
    assert code in (0, 1) or behind, err
    if code == 1:
        assert len(err) == 1 and err[0].startswith(f"poda replay: {path}") and not buses, err
    torque_on = [(s.id, bus) for bus in buses for s in bus.servos if s.torque_enabled]
    assert not torque_on, err
