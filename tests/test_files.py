"""Output files are written atomically and never lost (issue 13, item 8 and its weak spots), and a long
stream keeps no per-frame rows it was not asked to keep."""

from __future__ import annotations

import json
import shutil
import tracemalloc
import types
from dataclasses import dataclass

import numpy as np
import pytest

from poda_hw.bridge import recording
from poda_hw.bridge import stream as stream_module
from poda_hw.bridge import worker as worker_module
from poda_hw.bridge.recording import Recorder, load
from poda_hw.bridge.rig import load_rig, resolve_rig
from poda_hw.bridge.shutdown import Interrupted
from poda_hw.bridge.spool import CHUNK_ROWS, Spool
from poda_hw.bridge.stream import Stream, StreamOptions
from poda_hw.bridge.streamlog import Lateness
from poda_hw.cli import main
from poda_hw.drivers.null import NullDriver
from poda_hw.errors import PodaError
from poda_hw.files import atomic_output, check_output

OLD = b"the old recording"


def _old(path):
    path.write_bytes(OLD)
    return path


def _leftovers(folder, keep):
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


# -- atomic writes --------------------------------------------------------------------------------------

def test_an_exception_inside_the_write_keeps_the_old_content_and_no_temporary_file(tmp_path):
    out = _old(tmp_path / "a.npz")
    with pytest.raises(Interrupted), atomic_output(out, True, "--record") as tmp:
        tmp.write_bytes(b"half")
        raise Interrupted(15)
    assert out.read_bytes() == OLD and _leftovers(tmp_path, {"a.npz"}) == []


def test_an_existing_output_is_refused_unless_overwrite_and_a_symlink_always(tmp_path):
    out = _old(tmp_path / "a.npz")
    with pytest.raises(PodaError, match=r"--record .*a\.npz: exists; pass --overwrite"):
        check_output(out, False, "--record")
    (tmp_path / "link.npz").symlink_to(out)
    with pytest.raises(PodaError, match="is a symlink"):
        check_output(tmp_path / "link.npz", True, "--record")
    with pytest.raises(PodaError, match="cannot write in"):
        check_output(out / "x.npz", True, "--record")      # its folder is a file
    assert out.read_bytes() == OLD


def test_a_signal_during_the_recording_save_keeps_the_old_file(tmp_path, monkeypatch):
    """Item 8, second half: the save interrupted part-way (here inside numpy's array writer, which the old
    in-place save used too) leaves the old file whole and no partial one beside it."""
    out = _old(tmp_path / "rec.npz")
    rec = Recorder(["a.j"], ["a"], 100.0, beside=out)
    for k in range(3 * CHUNK_ROWS // 2):
        rec.add(types.SimpleNamespace(index=k, t=k / 100, body_in_world=np.eye(4), q=np.array([0.1]),
                                      feet_in_world=np.zeros((1, 3)), contact=np.array([True]),
                                      residual_m=np.array([0.0])))
    real = np.lib.format.write_array

    def interrupted(*a, **kw):
        raise Interrupted(15)
    monkeypatch.setattr(np.lib.format, "write_array", interrupted)
    with pytest.raises(Interrupted):
        rec.save(out, overwrite=True)
    assert out.read_bytes() == OLD
    monkeypatch.setattr(np.lib.format, "write_array", real)
    rec.save(out, overwrite=True)
    rec.close()
    r = load(out)
    assert len(r) == 3 * CHUNK_ROWS // 2 and np.allclose(r.t, np.arange(len(r)) / 100) and r.contact.dtype == bool
    assert _leftovers(tmp_path, {"rec.npz"}) == []            # the rows' folder gone too


def test_spooled_rows_read_back_as_appended_and_late_writes_reach_flushed_rows(tmp_path):
    for folder in (None, tmp_path / "rows"):
        s = Spool({"m": ((3,), np.int64)}, folder)
        n = 2 * CHUNK_ROWS + 5
        for k in range(n):
            s.append(m=[k, -1, -1])
        s.set("m", 3, np.array([7, 8]), at=1)                 # a row already in a chunk
        s.set("m", n - 1, np.array([9]), at=2)                # a row still in the buffer
        a = s.array("m")
        assert a.shape == (n, 3) and np.array_equal(a[:, 0], np.arange(n))
        assert a[3].tolist() == [3, 7, 8] and a[-1].tolist() == [n - 1, -1, 9]
        s.close()
    assert not (tmp_path / "rows").exists()


def test_lateness_histogram_has_the_exact_max_and_percentiles_within_its_resolution():
    rng = np.random.default_rng(3)
    late = rng.exponential(2e-4, 20_000)
    h = Lateness()
    for x in late:
        h.add(float(x))
    assert h.n == len(late) and h.max_s == late.max()
    for p in (50, 99):
        assert h.percentile(p) == pytest.approx(np.percentile(late, p), rel=2 * Lateness.RELATIVE)


# -- the CLI's outputs ----------------------------------------------------------------------------------

WALK = ["walk", "servo_quadruped", "--rig", "dxl_quadruped", "--seconds", "0.2", "--soft-start", "0.05"]


def test_record_to_an_existing_file_is_refused_before_the_port_opens(tmp_path, capsys):
    out = _old(tmp_path / "rec.npz")
    assert main(WALK + ["--port", str(tmp_path / "no-such-port"), "--record", str(out)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("poda walk: --record") and "exists" in line and "no-such-port" not in line
    assert out.read_bytes() == OLD


def test_record_to_an_unwritable_folder_is_refused_before_the_port_opens(tmp_path, capsys):
    blocker = _old(tmp_path / "file")
    assert main(WALK + ["--port", str(tmp_path / "no-such-port"), "--record", str(blocker / "rec.npz")]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("poda walk: --record") and "cannot write" in line


@pytest.mark.dynamixel
def test_a_port_that_will_not_open_keeps_the_old_recording(tmp_path, capsys):
    """Item 8, first half: with --overwrite the old file stays when nothing was sent."""
    out = _old(tmp_path / "rec.npz")
    assert main(WALK + ["--port", str(tmp_path / "no-such-port"), "--record", str(out), "--overwrite"]) == 1
    assert "no-such-port" in capsys.readouterr().err
    assert out.read_bytes() == OLD and _leftovers(tmp_path, {"rec.npz"}) == []


def test_record_with_overwrite_replaces_the_file_with_the_run(tmp_path, capsys):
    out = _old(tmp_path / "rec.npz")
    assert main(WALK + ["--driver", "null", "--record", str(out), "--overwrite"]) == 0, capsys.readouterr().err
    r = load(out)
    assert len(r) == 20 and r.cmd_ticks.shape == (20, 12) and (r.meas_ticks >= 0).all()
    assert r.settings["stream"]["reason"] == "end" and _leftovers(tmp_path, {"rec.npz"}) == []


def test_export_keeps_an_existing_file_unless_overwrite(tmp_path, capsys):
    out = _old(tmp_path / "m.xml")
    assert main(["export", "servo_quadruped", "--mjcf", str(out)]) == 1
    assert "exists" in capsys.readouterr().err and out.read_bytes() == OLD
    assert main(["export", "servo_quadruped", "--mjcf", str(out), "--overwrite"]) == 0
    assert out.read_text().lstrip().startswith("<mujoco")


# -- calibrate --------------------------------------------------------------------------------------------

def _rig_copy(tmp_path):
    dst = tmp_path / "dxl_quadruped.toml"
    shutil.copy(resolve_rig("dxl_quadruped"), dst)
    return dst


@pytest.mark.dynamixel
def test_calibrate_keeps_the_previous_file_as_a_backup(tmp_path, capsys):
    rig = _rig_copy(tmp_path)
    cal = tmp_path / "dxl_quadruped.calibration.json"
    old = json.dumps({"zero_offset_ticks": {}}) + "\n"
    cal.write_text(old)
    assert main(["calibrate", str(rig), "--port", "emulated", "--yes"]) == 0, capsys.readouterr().err
    assert (tmp_path / "dxl_quadruped.calibration.json.bak").read_text() == old
    assert len(json.loads(cal.read_text())["zero_offset_ticks"]) == 12
    assert load_rig(rig).calibration == cal


def test_calibrate_refuses_a_symlinked_calibration_file_before_the_port_opens(tmp_path, capsys):
    rig = _rig_copy(tmp_path)
    real = tmp_path / "elsewhere.json"
    real.write_text("{}")
    (tmp_path / "dxl_quadruped.calibration.json").symlink_to(real)
    assert main(["calibrate", str(rig), "--port", str(tmp_path / "no-such-port"), "--yes"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "symlink" in line and "no-such-port" not in line and real.read_text() == "{}"


# -- memory: rows not kept ---------------------------------------------------------------------------------

@dataclass
class _Frame:
    index: int
    t: float
    q: np.ndarray


@pytest.fixture
def instant_clock(monkeypatch):
    """The stream's clock without waiting: time moves only by its sleeps (no frame is ever late)."""
    now = [0.0]

    def sleep(dt):
        now[0] += max(dt, 0.0)
    for m in (stream_module, worker_module):
        monkeypatch.setattr(m, "time", types.SimpleNamespace(perf_counter=lambda: now[0], sleep=sleep))


@pytest.mark.slow
def test_a_long_stream_without_a_recording_keeps_no_rows(instant_clock):
    """3 000 frames to the null driver: Python memory traced after 300 and after 3 000 frames grows by
    far less than one row per frame — under 30 kB, ~11 bytes a frame (the old stream kept ~1.3 KB a frame:
    3.5 MB here; this one grows ~0.3 kB, as over 10 000 frames)."""
    rig = load_rig("dxl_quadruped")
    q = rig.figure.reference_q.copy()
    seen = {}

    def frames():
        for k in range(3_000):
            if k in (300, 2_999):
                seen[k] = tracemalloc.get_traced_memory()[0]
            yield _Frame(k, k / 100, q)
    tracemalloc.start()
    try:
        with Stream(rig, [NullDriver(b) for b in rig.buses], StreamOptions(rate_hz=100, soft_start_s=0.0),
                    keep_rows=False) as s:
            s.open()
            result = s.run(frames())
    finally:
        tracemalloc.stop()
    assert result.reason == "end" and result.frames == 3_000 and result.lateness.n == 3_000
    assert seen[2_999] - seen[300] < 30_000
    assert s.lateness_s().shape == (0,) and s.arrays()["cmd_ticks"].shape == (0, 12)


def test_recorder_rows_spool_beside_the_target_not_in_memory(tmp_path):
    rec = Recorder(["a.j"], ["a"], 100.0, beside=tmp_path / "r.npz")
    assert rec.folder is not None and rec.folder.parent == tmp_path and rec.folder.name.startswith(".r.npz.")
    rec.close()
    assert not rec.folder.exists()
    assert recording.Recorder is Recorder
