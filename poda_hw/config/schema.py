"""Reading validated values out of a TOML file, collecting every problem with its line and key.

`Source.load(path)` parses a file; `src.root()` gives a `Table` view. A `Table` hands out typed values
(`num`, `integer`, `text`, `flag`, `vec`, `table`, `tables`) and remembers which keys were read, so
`done()` can report every unknown key. Problems accumulate in `src.problems`; `src.raise_if_any()`
raises one `ConfigError` listing them all. A value that did not validate reads as None, its problem
recorded; a reader builds its record only from values that did, returns None otherwise, and
`src.valid(record)` hands it on once the whole file validated. Nothing half-loaded escapes.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

from ..errors import ConfigError, Problem
from .bounds import MAX_CONFIG_BYTES, MAX_CONFIG_DEPTH
from .tomlpos import format_path, key_lines, line_of
from .untrusted import Unreadable, read_text

_MISSING = object()
T = TypeVar("T")


class Source:
    """One parsed TOML file and the problems found in it."""

    def __init__(self, name: str, text: str, data: dict):
        self.name = name
        self.text = text
        self.data = data
        self.problems: list[Problem] = []

    @cached_property
    def lines(self) -> dict[tuple, int]:
        """Each key path's line (`tomlpos.key_lines`), scanned at the first message that needs one: a
        file that validates is not scanned (~10 ms of a first frame, issue 18)."""
        return key_lines(self.text)

    @classmethod
    def load(cls, path: str | Path) -> Source:
        return cls.parse(read_config_text(path), str(path))

    @classmethod
    def parse(cls, text: str, name: str = "<string>") -> Source:
        src: Source | None = None
        try:
            data = tomllib.loads(text)
            if not depth_over(data, MAX_CONFIG_DEPTH):
                src = cls(name, text, data)
        except RecursionError:
            pass
        except tomllib.TOMLDecodeError as e:
            msg = str(e)
            line = None
            if "(at line " in msg:
                try:
                    line = int(msg.split("(at line ")[1].split(",")[0])
                    msg = msg.split(" (at line ")[0]
                except (IndexError, ValueError):
                    pass
            raise ConfigError([Problem(name, line, "", f"not valid TOML: {msg}")]) from None
        if src is None:
            raise ConfigError([Problem(name, None, "", f"tables or arrays nested deeper than {MAX_CONFIG_DEPTH} "
                                                       f"levels")])
        return src

    def problem(self, path: Iterable, message: str) -> None:
        path = tuple(path)
        self.problems.append(Problem(self.name, line_of(self.lines, path), format_path(path), message))

    def line(self, path: Iterable) -> int | None:
        return line_of(self.lines, tuple(path))

    def root(self) -> Table:
        return Table(self, self.data, ())

    def raise_if_any(self) -> None:
        if self.problems:
            raise ConfigError(self.problems)

    def valid(self, record: T | None) -> T:
        """`record` once the file validated; raises every problem found if any. A reader returns None
        only after recording why, so None here with no problem is a bug in that reader."""
        self.raise_if_any()
        assert record is not None, f"{self.name}: a reader returned None without reporting a problem"
        return record


def read_config_text(path: str | Path) -> str:
    """The UTF-8 text of a config file (`untrusted.read_text`: a regular file of at most
    MAX_CONFIG_BYTES, opened without blocking, so a FIFO or /dev/zero is refused unread); ConfigError
    (one line naming the file) when it cannot be read."""
    try:
        return read_text(path, MAX_CONFIG_BYTES)
    except Unreadable as e:
        raise ConfigError([Problem(str(path), None, "", str(e))]) from None


def depth_over(data: Any, limit: int) -> bool:
    """Whether tables and arrays nest more than `limit` deep in `data` (looked at without recursion)."""
    stack = [(data, 0)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            return True
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return False


def shown(v: Any, width: int = 60) -> str:
    """`repr(v)` cut to `width` characters, for a one-line message."""
    r = repr(v)
    return r if len(r) <= width else r[:width - 1] + "…"


def _is_num(v: Any) -> bool:
    """A TOML number a float can hold (an integer beyond ±1e308 is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    lb, rb = "(" if lo_open else "[", ")" if hi_open else "]"
    return f"{lb}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{rb}"


def _outside(v: float, lo: float | None, hi: float | None, lo_open: bool = False, hi_open: bool = False) -> bool:
    return (lo is not None and (v < lo or (lo_open and v == lo))) or \
           (hi is not None and (v > hi or (hi_open and v == hi)))


class Table:
    """A view of one TOML table at `path`; reads typed values and reports unknown keys."""

    def __init__(self, src: Source, data: dict, path: tuple):
        self.src = src
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def problem(self, key: str | None, message: str) -> None:
        self.src.problem(self.path + ((key,) if key is not None else ()), message)

    def _raw(self, key: str, default: Any) -> tuple[bool, Any]:
        """(present, value); a missing required key is reported and reads as None."""
        self.used.add(key)
        if key in self.data:
            return True, self.data[key]
        if default is _MISSING:
            self.problem(None, f"missing required key '{key}'")
            return False, None
        return False, default

    def num(self, key: str, default: Any = _MISSING, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, hi_open: bool = False) -> float | None:
        """A real number, optionally in [lo, hi] (open at either end on request)."""
        present, v = self._raw(key, default)
        if not present:
            return v
        if not _is_num(v):
            self.problem(key, f"must be a number, got {shown(v)}")
            return None
        if _outside(v, lo, hi, lo_open, hi_open):
            self.problem(key, f"must be in {_range_text(lo, hi, lo_open, hi_open)}, got {v:g}")
            return None
        return float(v)

    def integer(self, key: str, default: Any = _MISSING, lo: int | None = None,
                hi: int | None = None) -> int | None:
        present, v = self._raw(key, default)
        if not present:
            return v
        if not isinstance(v, int) or isinstance(v, bool):
            self.problem(key, f"must be an integer, got {shown(v)}")
            return None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.problem(key, f"must be in [{lo}, {hi}], got {v}")
            return None
        return v

    def text(self, key: str, default: Any = _MISSING, choices: Iterable[str] | None = None) -> str | None:
        present, v = self._raw(key, default)
        if not present:
            return v
        if not isinstance(v, str):
            self.problem(key, f"must be a string, got {shown(v)}")
            return None
        if choices is not None and v not in choices:
            self.problem(key, f"must be one of {', '.join(sorted(choices))}; got '{v}'")
            return None
        return v

    def flag(self, key: str, default: Any = _MISSING) -> bool | None:
        present, v = self._raw(key, default)
        if not present:
            return v
        if not isinstance(v, bool):
            self.problem(key, f"must be true or false, got {shown(v)}")
            return None
        return v

    def vec(self, key: str, n: int | None, default: Any = _MISSING, lo: float | None = None,
            hi: float | None = None) -> list[float] | None:
        """A list of `n` numbers (any length when n is None), each optionally in [lo, hi]."""
        present, v = self._raw(key, default)
        if not present:
            return v
        if not isinstance(v, list) or not all(_is_num(x) for x in v):
            self.problem(key, f"must be a list of numbers, got {shown(v)}")
            return None
        if n is not None and len(v) != n:
            self.problem(key, f"must have {n} numbers, got {len(v)}")
            return None
        out = next((x for x in v if _outside(x, lo, hi)), None)
        if out is not None:
            self.problem(key, f"every number must be in {_range_text(lo, hi, False, False)}, got {out:g}")
            return None
        return [float(x) for x in v]

    def strings(self, key: str, default: Any = _MISSING) -> list[str] | None:
        present, v = self._raw(key, default)
        if not present:
            return v
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            self.problem(key, f"must be a list of strings, got {shown(v)}")
            return None
        return list(v)

    def table(self, key: str, default: Any = _MISSING) -> Table | None:
        """A sub-table; pass default={} to get an empty view when the key is absent."""
        present, v = self._raw(key, default)
        if not present:
            return Table(self.src, {}, self.path + (key,)) if isinstance(v, dict) else v
        if not isinstance(v, dict):
            self.problem(key, f"must be a table, got {shown(v)}")
            return None
        return Table(self.src, v, self.path + (key,))

    def tables(self, key: str, default: Any = _MISSING) -> list[Table]:
        """An array of tables ([[key]] or a list of inline tables)."""
        present, v = self._raw(key, default)
        if not present:
            return [] if v is None else v
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.problem(key, "must be an array of tables")
            return []
        return [Table(self.src, x, self.path + (key, i)) for i, x in enumerate(v)]

    def keys(self) -> list[str]:
        return list(self.data)

    def done(self) -> None:
        """Report every key of this table that was never read."""
        for k in self.data:
            if k not in self.used:
                self.src.problem(self.path + (k,), "unknown key")
