"""The engine's frames equal the kept record (tests/golden.py) on every shipped figure × its default
gait × {straight, circle}, with a new speed, period and path commanded on the way, and with a gait
commanded by name, under the dynamics and on the kinematic body: a refactor keeps the numbers. A
change meant to alter them writes the record again (`python -m tests.golden --write`)."""

import numpy as np
import pytest

from tests.golden import CASES, FIGURES, case_frames, record

pytestmark = pytest.mark.slow  # ~2 min: every shipped figure, four cases


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("figure", FIGURES)
def test_frames_equal_the_record(figure, case):
    kept = np.load(record())
    got = case_frames(figure, case)
    for key, value in got.items():
        want = kept[f"{figure}|{case}|{key}"]
        assert value.shape == want.shape, key
        if value.dtype == bool:
            assert np.array_equal(value, want), f"{key}: {np.argwhere(value != want)[:5].tolist()}"
        else:
            worst = np.max(np.abs(value - want))
            assert worst <= 1e-12, f"{key} differs by {worst:.3g}"
