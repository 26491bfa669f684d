"""The engine's frames equal the kept record (tests/golden.py) on every shipped figure × its default
gait × {straight, circle}, with a new speed, period and path commanded on the way: a refactor keeps
the numbers. A change meant to alter them writes the record again (`python -m tests.golden --write`)."""

import numpy as np
import pytest

from tests.golden import FIGURES, PATHS, RECORD, case_frames

pytestmark = pytest.mark.slow  # ~60 s: every shipped figure, two paths


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("figure", FIGURES)
def test_frames_equal_the_record(figure, path):
    kept = np.load(RECORD)
    got = case_frames(figure, path)
    for key, value in got.items():
        want = kept[f"{figure}|{path}|{key}"]
        assert value.shape == want.shape, key
        if value.dtype == bool:
            assert np.array_equal(value, want), f"{key}: {np.argwhere(value != want)[:5].tolist()}"
        else:
            worst = np.max(np.abs(value - want))
            assert worst <= 1e-12, f"{key} differs by {worst:.3g}"
