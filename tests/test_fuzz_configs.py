"""Fuzzing `poda check` with the shipped figure, rig and path files, mutated (issue 13): bytes deleted,
duplicated, swapped or flipped; keys and tables deleted; values replaced by huge, NaN, infinite,
negative or zero numbers, integers no float holds, the wrong type, or deep nesting. Whatever comes of
it, `poda check` exits 0 with nothing on stderr, or 1 with each stderr line naming the file (or
`poda check: ...`): never a traceback, never another exception, never a hang (the deadline)."""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from poda_hw.cli import main
from poda_hw.figure.loader import shipped
from tests.depth import depth

FILES = [(kind, p) for kind in ("figures", "rigs", "paths") for p in shipped(kind)]
HOSTILE = ["1e308", "-1e308", "nan", "-inf", "inf", "-1", "0", "1e-9", "9" * 400, '"x"', "true", "[1, [2]]",
           "{ a = 1 }", "[" * 40 + "]" * 40, "[" * 3000 + "]" * 3000, "\"\\u0000\"", "1979-05-27"]
NUMBER = re.compile(rb"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?(?![\w.])")


@st.composite
def mutated(draw) -> tuple[str, str, bytes]:
    """(folder, file name, bytes): a shipped config with one to three mutations."""
    kind, path = draw(st.sampled_from(FILES))
    data = path.read_bytes()
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["value", "value", "value", "line", "delete", "duplicate", "swap", "flip"]))
        n = len(data)
        i, j = sorted(draw(st.tuples(st.integers(0, n), st.integers(0, n))))
        if how == "value" and (numbers := list(NUMBER.finditer(data))):
            m = draw(st.sampled_from(numbers))
            data = data[:m.start()] + draw(st.sampled_from(HOSTILE)).encode() + data[m.end():]
        elif how == "line":
            lines = data.split(b"\n")
            del lines[draw(st.integers(0, len(lines) - 1))]
            data = b"\n".join(lines)
        elif how == "delete":
            data = data[:i] + data[j:]
        elif how == "duplicate":
            data = data[:j] + data[i:j] + data[j:]
        elif how == "swap":
            k = draw(st.integers(j, n))
            data = data[:i] + data[j:k] + data[i:j] + data[k:]
        elif how == "flip" and n:
            k = min(i, n - 1)
            data = data[:k] + bytes([data[k] ^ draw(st.integers(1, 255))]) + data[k + 1:]
    return kind, path.name, data


@settings(**depth(150, 40), deadline=10_000, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                    HealthCheck.too_slow])
@given(mutated())
def test_poda_check_on_a_mutated_config_is_ok_or_one_line_per_problem(capsys, case):
    kind, name, data = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / kind / name
        path.parent.mkdir()
        path.write_bytes(data)
        capsys.readouterr()
        rc = main(["check", "-q", str(path)])
        out, err = capsys.readouterr()
    assert "Traceback" not in err
    if rc == 0:
        assert err == "", err
    else:
        assert rc == 1 and err, (rc, err)
        for line in err.splitlines():
            assert line.startswith((str(path), "poda check: ")), line
