"""Recordings: a run's frames in one `.npz` (format in docs/recording.md), and what they show.

Arrays: `t` (T,) s, `body` (T, 4, 4), `q` (T, n), `feet` (T, L, 3) world m, `contact` (T, L) bool,
`residual` (T, L) m, `joint_names` (n,), `leg_names` (L,), `rate_hz` (), `config` () the figure file's
text, `settings` () JSON of the engine settings (gait, path, speed, rate...) so a run can be
reproduced; a performance adds its commands table, `command_frame` (C,) int, `command_source` (C,) str
and `command_json` (C,) str (`CommandRows`). The bridge adds arrays (commanded and measured ticks, send
times, faults). `load` reads a recording as untrusted input and validates it whole (`REQUIRED`,
`OPTIONAL`); it keeps the other arrays.
"""

from __future__ import annotations

import io
import json
import lzma
import math
import os
import tempfile
import tokenize
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.untrusted import Unreadable, open_regular
from ..errors import PodaError
from ..files import atomic_output
from .spool import Column, Spool, write_npz

FORMAT_VERSION = 1


class CommandRows:
    """The commands table's rows (frame index, source, command JSON), kept like the frames: the frame
    index and where each row's text ends in a Spool (in chunks; with `folder`, in its files), the text
    itself (UTF-8, source then JSON) appended to `commands.txt` in the folder or to a bytearray. Memory
    stays flat however many commands a long performance takes."""

    def __init__(self, folder: Path | None):
        self.rows = Spool({"command_frame": ((), np.int64), "command_source_end": ((), np.int64),
                           "command_json_end": ((), np.int64)}, folder)
        self._file = None if folder is None else open(folder / "commands.txt", "w+b")
        self._text = bytearray()
        self._end = 0
        self.chars = {"command_source": 1, "command_json": 1}   # the widest row of each (its str dtype)

    def append(self, index: int, source: str, command_json: str) -> None:
        a, b = source.encode(), command_json.encode()
        if self._file is not None:
            self._file.write(a + b)
        else:
            self._text += a + b
        self.rows.append(command_frame=index, command_source_end=self._end + len(a),
                         command_json_end=self._end + len(a) + len(b))
        self._end += len(a) + len(b)
        self.chars["command_source"] = max(self.chars["command_source"], len(source))
        self.chars["command_json"] = max(self.chars["command_json"], len(command_json))

    def __len__(self) -> int:
        return self.rows.rows

    def _bytes(self, start: int, stop: int) -> bytes:
        if self._file is None:
            return bytes(self._text[start:stop])
        self._file.flush()
        return os.pread(self._file.fileno(), stop - start, start)

    def columns(self, up_to_frame: int) -> dict[str, Column]:
        """The table's three arrays as Columns, of the rows whose frame is at most `up_to_frame` (the
        frames are non-decreasing, so a first part of the rows)."""
        frames = self.rows.column("command_frame")
        keep = sum(int((c <= up_to_frame).sum()) for c in frames.chunks())
        ends = {k: self.rows.column(f"{k}_end") for k in self.chars}

        def text(name: str) -> Column:
            def chunks():
                start = 0
                for s_end, j_end in zip(_head(ends["command_source"].chunks(), keep),
                                        _head(ends["command_json"].chunks(), keep)):
                    base = start
                    data = self._bytes(base, int(j_end[-1]))
                    rows = []
                    for se, je in zip(s_end.tolist(), j_end.tolist()):
                        rows.append((data[start - base: se - base] if name == "command_source"
                                     else data[se - base: je - base]).decode())
                        start = je
                    yield np.array(rows, dtype=dtype)
            dtype = np.dtype(f"<U{self.chars[name]}")
            return Column((), dtype, keep, chunks)
        return {"command_frame": Column((), frames.dtype, keep, lambda: _head(frames.chunks(), keep)),
                "command_source": text("command_source"), "command_json": text("command_json")}

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        self.rows.close()


def _head(chunks, rows: int):
    """The chunks of a column's first `rows` rows (non-empty chunks only)."""
    for c in chunks:
        if rows <= 0:
            return
        if len(c):
            yield c[:rows]
        rows -= len(c)


class Recorder:
    """Collects frames (`add`), rows kept in chunks (`poda_hw.bridge.spool`): in memory, or with
    `beside` (the file it will be saved to) in a hidden folder beside that file, so memory stays flat
    however long the run. `arrays()` reads them back whole; `save(path)` streams them into the .npz
    atomically. `extra` holds more arrays or Columns to save (the stream's)."""

    def __init__(self, joint_names, leg_names, rate_hz: float, config: str = "", settings: dict | None = None,
                 beside: Path | None = None):
        self.joint_names = list(joint_names)
        self.leg_names = list(leg_names)
        self.rate_hz = float(rate_hz)
        self.config = config
        self.settings = dict(settings or {})
        n, L = len(self.joint_names), len(self.leg_names)
        self.folder = None if beside is None else Path(tempfile.mkdtemp(
            dir=Path(beside).parent, prefix=f".{Path(beside).name[:64]}.", suffix=".rows"))
        self.rows = Spool({"t": ((), float), "body": ((4, 4), float), "q": ((n,), float), "feet": ((L, 3), float),
                           "contact": ((L,), bool), "residual": ((L,), float)}, self.folder)
        self.extra: dict[str, np.ndarray | Column] = {}
        self.commands = CommandRows(self.folder)
        self._last_command = 0
        self.last_index = -1   # the newest frame's index

    def add(self, frame) -> None:
        self.last_index = int(frame.index)
        self.rows.append(t=frame.t, body=frame.body_in_world, q=frame.q, feet=frame.feet_in_world,
                         contact=frame.contact, residual=frame.residual_m)

    def add_command(self, index: int, source: str, command_json: str) -> None:
        """A live command that took effect before frame `index` was computed, from `source` (its JSON
        form, `poda_hw.live.commands.Command.to_json`): saved as the commands table (docs/recording.md).
        Indices must not decrease; rows after the last frame added are not saved (they changed no
        recorded frame: the frames computed ahead and not sent)."""
        index = int(index)
        if len(self.commands) and index < self._last_command:
            raise ValueError(f"command at frame {index} after one at frame {self._last_command}")
        self._last_command = index
        self.commands.append(index, str(source), str(command_json))

    def __len__(self) -> int:
        return self.rows.rows

    def __bool__(self) -> bool:
        """True, empty or not (`recorder_for(...) or Recorder(...)` must keep the one with the settings)."""
        return True

    def _fixed(self) -> dict[str, np.ndarray | Column]:
        out: dict[str, np.ndarray | Column] = dict(
            joint_names=np.array(self.joint_names), leg_names=np.array(self.leg_names),
            rate_hz=np.array(self.rate_hz), config=np.array(self.config),
            settings=np.array(json.dumps(self.settings)), format_version=np.array(FORMAT_VERSION))
        table = self.commands.columns(self.last_index)
        if table["command_frame"].rows:
            out.update(table)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: self.rows.array(k) for k in self.rows.spec}
        out.update({k: v.array() if isinstance(v, Column) else v for k, v in {**self._fixed(), **self.extra}.items()})
        return out

    def save(self, path: str | Path, overwrite: bool = False, what: str = "recording") -> Path:
        """Write the .npz atomically (poda_hw.files: an existing `path` kept unless `overwrite`)."""
        arrays: dict[str, np.ndarray | Column] = {k: self.rows.column(k) for k in self.rows.spec}
        arrays.update(self._fixed())
        arrays.update(self.extra)
        with atomic_output(path, overwrite, what) as tmp:
            write_npz(tmp, arrays)
        return Path(path)

    def close(self) -> None:
        """Drop the rows (and their folder)."""
        self.commands.close()
        self.rows.close()


#: most bytes a recording's file, and its arrays unpacked, may have; most arrays it may hold
MAX_BYTES = 1 << 30
MAX_ARRAYS = 256

#: frames a stream may skip beyond as many as it sent: one second of overrun (which stops it) at 1000 Hz
MAX_SKIPPED_RUN = 1000

#: the arrays `load` requires: dtype kinds and shape over T frames, n joints and L legs (docs/recording.md)
REQUIRED = {
    "t": ("f", ("T",)), "q": ("f", ("T", "n")), "joint_names": ("U", ("n",)), "feet": ("f", ("T", "L", 3)),
    "leg_names": ("U", ("L",)), "contact": ("b", ("T", "L")), "residual": ("f", ("T", "L")),
    "body": ("f", ("T", 4, 4)), "rate_hz": ("iuf", ()), "config": ("U", ()), "settings": ("U", ()),
    "format_version": ("iu", ()),
}
#: the arrays `load` checks when a recording has them (the bridge's frame_index, which the replay reads;
#: a performance's commands table, all three or none)
OPTIONAL = {"frame_index": ("iu", ("T",)), "command_frame": ("iu", ("C",)), "command_source": ("U", ("C",)),
            "command_json": ("U", ("C",))}
COMMANDS_TABLE = ("command_frame", "command_source", "command_json")
_DIMS = {"T": ("frames", "t"), "n": ("joints", "q"), "L": ("legs", "feet"),
         "C": ("commands", "command_frame")}  # dimension: (of what, from)
_KINDS = {"f": "a float", "b": "a bool", "U": "a str", "iu": "an integer", "iuf": "a real number"}
#: the names along axis 1 of a per-frame array
_AXIS_NAMES = {"q": "joint_names", "feet": "leg_names", "residual": "leg_names"}
#: what a damaged zip archive raises from zipfile, zlib or the file underneath
_ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, lzma.LZMAError, EOFError, OSError,
               ValueError, NotImplementedError)


@dataclass
class Recording:
    """A validated recording (`load`): attribute access to its arrays (`rec.q`, `rec.t`, ...) and
    `settings`, the parsed engine settings."""

    arrays: dict[str, np.ndarray]
    settings: dict

    def __getattr__(self, name):
        try:
            return self.__dict__["arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __len__(self) -> int:
        return len(self.arrays["t"])


def load(path: str | Path) -> Recording:
    """Read and validate a recording written by `Recorder.save`: every array in `REQUIRED` (and in
    `OPTIONAL`, when present) of its dtype kind and of shapes that agree; `t`, `q` and the other float
    arrays finite; `t` and `frame_index` strictly increasing; `rate_hz` finite and > 0; `settings` a JSON
    object; `format_version` known; a commands table whole, its frames in order and within the
    recording's (its JSON is the live layer's to parse: `poda_hw.live.performance`). Any other arrays
    are kept unchecked. PodaError naming the file and the array, for the first problem found."""
    name = str(path)
    try:
        f = open_regular(path, MAX_BYTES)
    except Unreadable as e:
        raise PodaError(f"cannot read recording {name}: {e}") from None
    with f:
        try:
            with zipfile.ZipFile(f) as z:
                arrays = _arrays(z, name)
        except _ZIP_ERRORS as e:
            raise PodaError(f"{name}: not a readable .npz archive ({type(e).__name__}: {e})") from None
    _check_shapes(arrays, name)
    return Recording(arrays, _check_values(arrays, name))


def _arrays(z: zipfile.ZipFile, name: str) -> dict[str, np.ndarray]:
    infos = z.infolist()
    if len(infos) > MAX_ARRAYS:
        raise PodaError(f"{name}: {len(infos)} arrays, over the {MAX_ARRAYS} a recording may hold")
    size = sum(i.file_size for i in infos)
    if size > MAX_BYTES:
        raise PodaError(f"{name}: its arrays unpack to {size} bytes, over the {MAX_BYTES} a recording may hold")
    encrypted = [i.filename for i in infos if i.flag_bits & 0x1]
    if encrypted:
        raise PodaError(f"{name}: {encrypted[0]} is encrypted: not a recording poda wrote")
    return {i.filename.removesuffix(".npy"): _array(z.read(i), name, i.filename.removesuffix(".npy"))
            for i in infos}


def _array(data: bytes, name: str, key: str) -> np.ndarray:
    """The array an .npy file's bytes hold, its size checked against its header before it is built."""
    buf = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise ValueError(f"unknown .npy version {version[0]}.{version[1]}")
    except (ValueError, SyntaxError, tokenize.TokenError) as e:  # the header is a Python literal
        raise PodaError(f"{name}: {key}: not a NumPy array ({type(e).__name__}: {e})") from None
    if dtype.hasobject:
        raise PodaError(f"{name}: {key}: holds Python objects (a pickle), which a recording never loads")
    count = math.prod(shape)
    have, need = len(data) - buf.tell(), count * dtype.itemsize
    if have != need:
        raise PodaError(f"{name}: {key}: {have} bytes of data, where shape {shape} of {dtype} needs {need}")
    try:
        return np.frombuffer(data, dtype, count, buf.tell()).reshape(shape, order="F" if fortran else "C")
    except ValueError as e:
        raise PodaError(f"{name}: {key}: not a NumPy array ({e})") from None


def _check_shapes(arrays: dict[str, np.ndarray], name: str) -> None:
    have = [k for k in COMMANDS_TABLE if k in arrays]
    if have and len(have) < len(COMMANDS_TABLE):
        missing = next(k for k in COMMANDS_TABLE if k not in arrays)
        raise PodaError(f"{name}: {have[0]}: the commands table needs {', '.join(COMMANDS_TABLE)}; "
                        f"'{missing}' is missing")
    dims: dict[str, int] = {}
    for key, (kinds, shape) in {**REQUIRED, **OPTIONAL}.items():
        a = arrays.get(key)
        if a is None:
            if key in REQUIRED:
                raise PodaError(f"{name}: not a poda recording: no array '{key}'")
            continue
        if a.dtype.kind not in kinds:
            raise PodaError(f"{name}: {key}: {a.dtype} array, expected {_KINDS[kinds]} array")
        if a.ndim == len(shape):
            for d, got in zip(shape, a.shape):
                if isinstance(d, str):
                    dims.setdefault(d, got)
        want = tuple(dims.get(d, d) if isinstance(d, str) else d for d in shape)
        if a.shape != want:
            legend = "; ".join(f"{d} = {dims[d]} {_DIMS[d][0]}, from '{_DIMS[d][1]}'" for d in shape
                               if isinstance(d, str) and d in dims and _DIMS[d][1] != key)
            expected = "(" + ", ".join(map(str, want)) + ("," if len(want) == 1 else "") + ")"
            raise PodaError(f"{name}: {key}: shape {a.shape}, expected {expected}" + (f" ({legend})" if legend else ""))


def _check_values(arrays: dict[str, np.ndarray], name: str) -> dict:
    """The checks of values (shapes and dtypes done); returns the parsed settings."""
    for key, (kinds, _) in REQUIRED.items():
        a = arrays[key]
        if kinds == "f" and not np.isfinite(a).all():
            at = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            label = f" ({arrays[_AXIS_NAMES[key]][at[1]]})" if key in _AXIS_NAMES else ""
            what = "NaN" if np.isnan(a[at]) else ("inf" if a[at] > 0 else "-inf")
            raise PodaError(f"{name}: {key}[{', '.join(map(str, at))}]{label} is {what}")
    for key in ("t", "frame_index"):
        seq = arrays.get(key)
        if seq is not None and not (seq[1:] > seq[:-1]).all():
            k = int(np.argmin(seq[1:] > seq[:-1])) + 1
            raise PodaError(f"{name}: {key}[{k}] = {seq[k]} does not follow {key}[{k - 1}] = {seq[k - 1]}: "
                            f"{key} must increase strictly")
    if "frame_index" in arrays and len(arrays["frame_index"]) and arrays["frame_index"][0] < 0:
        raise PodaError(f"{name}: frame_index[0] = {arrays['frame_index'][0]} is negative")
    if "frame_index" in arrays and len(arrays["frame_index"]):
        last, rows = int(arrays["frame_index"][-1]), len(arrays["frame_index"])
        if last >= 2 * rows + MAX_SKIPPED_RUN:
            raise PodaError(f"{name}: frame_index[{rows - 1}] = {last}: more frames skipped than the {rows} sent "
                            f"(a stream stops long before: bridge/stream.py)")
    if "command_frame" in arrays:
        _check_command_frames(arrays, name)
    rate = float(arrays["rate_hz"])
    if not (math.isfinite(rate) and rate > 0):
        raise PodaError(f"{name}: rate_hz: {rate:g} is not a frame rate (a finite number of Hz > 0)")
    version = int(arrays["format_version"])
    if version != FORMAT_VERSION:
        raise PodaError(f"{name}: format_version: {version} is not one this poda reads ({FORMAT_VERSION})")
    try:
        settings = json.loads(str(arrays["settings"]))
    except (ValueError, RecursionError) as e:
        raise PodaError(f"{name}: settings: not valid JSON ({type(e).__name__}: {e})") from None
    if not isinstance(settings, dict):
        raise PodaError(f"{name}: settings: not a JSON object (a {type(settings).__name__})")
    return settings


def _check_command_frames(arrays: dict[str, np.ndarray], name: str) -> None:
    """The commands table's frames: non-decreasing, each a frame the recording holds or skipped
    (0 … its last frame index)."""
    frames = arrays["command_frame"]
    index = arrays.get("frame_index")
    last = int(index[-1]) if index is not None and len(index) else len(arrays["t"]) - 1
    if len(frames) and not (frames[1:] >= frames[:-1]).all():
        k = int(np.argmin(frames[1:] >= frames[:-1])) + 1
        raise PodaError(f"{name}: command_frame[{k}] = {frames[k]} comes before command_frame[{k - 1}] = "
                        f"{frames[k - 1]}: the commands table is in frame order")
    outside = np.flatnonzero((frames < 0) | (frames > last))
    if len(outside):
        k = int(outside[0])
        raise PodaError(f"{name}: command_frame[{k}] = {frames[k]} is outside the recording's frames 0..{last}")


# -- what a recording shows -------------------------------------------------------------------
def support_slip_m(feet: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """(L,) the largest world displacement of each foot between consecutive support frames."""
    both = contact[1:] & contact[:-1]
    step = np.linalg.norm(np.diff(feet, axis=0), axis=2)
    return np.where(both, step, 0.0).max(axis=0, initial=0.0)


def achieved_timing(contact: np.ndarray, rate_hz: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Achieved duty factor (L,) over whole periods and relative phase R (L,) from the touchdowns
    (R = 1 − t_touchdown / P mod 1, eq. 9's reading); NaN for a leg that never touched down."""
    T, L = contact.shape
    per = int(round(period_s * rate_hz))
    whole = (T // per) * per if per > 0 else 0
    duty = contact[:whole].mean(axis=0) if whole else np.full(L, np.nan)
    phase = np.full(L, np.nan)
    for i in range(L):
        td = np.nonzero(contact[1:, i] & ~contact[:-1, i])[0]
        if len(td):
            phase[i] = np.mod(1.0 - (td[0] + 1) / rate_hz / period_s, 1.0)
    return duty, phase
