"""The body model's compiled kernels against the NumPy reference: arclength inversion, path frames."""

import numpy as np
import pytest

from poda_hw.compiled import body_kernels as bk
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.locomotion.path import parse_path

SPECS = ["circle:1.0", "straight:3", "eight:0.7", "configs/paths/slalom.toml"]


@pytest.fixture(params=["numba", "numpy"])
def back_end(request):
    """The body kernels of each back end."""
    if request.param == "numba" and not HAVE_NUMBA:
        pytest.skip("numba not installed")
    return bk.kernels(request.param)


@pytest.mark.parametrize("spec", SPECS)
def test_u_of_s_kernel_equals_arclength_inversion(spec, back_end):
    path = parse_path(spec, 0.3)
    s = np.linspace(-0.5, 1.2 * path.length_m, 997)
    K = back_end
    u = np.empty_like(s)
    K.u_many(*path.tables()[:5], s, u)
    np.testing.assert_allclose(u, path.arc.u_of_s(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(path.arc.s(u), path.wrap(s), rtol=0, atol=1e-12)


@pytest.mark.parametrize("spec", SPECS)
def test_path_frames_equal_the_path_functions(spec, back_end):
    path = parse_path(spec, 0.3).with_backend(back_end.name)
    s = np.linspace(0.0, path.length_m, 401)
    F = path.frames(s)
    np.testing.assert_allclose(F[:, :2], path.position(s), atol=1e-12)
    np.testing.assert_allclose(F[:, 2:4], path.tangent(s), atol=1e-12)
    np.testing.assert_allclose(F[:, 4], path.heading(s), atol=1e-12)
    np.testing.assert_allclose(F[:, 5], path.curvature(s), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(F[:, 2:4], axis=1), 1.0)
    assert path.position(float(s[7])) == pytest.approx(F[7, :2], abs=1e-12)


def test_speed_profile_kernel_equals_interp(back_end):
    from poda_hw.locomotion.path import BodyPath, circle, straight
    closed = BodyPath(circle(1.0).spline, speed_keys=[[0.5, 0.1], [2.0, 0.4], [5.0, 0.2]])
    opened = BodyPath(straight(3.0).spline, speed_keys=[[0.5, 0.1], [2.0, 0.4], [3.0, 0.0]])
    K = back_end
    for path in (closed, opened):
        pt, *_, sx, sv = path.tables()
        s = np.linspace(-1.0, 2.5 * path.length_m, 777)
        np.testing.assert_allclose([K.speed(pt, sx, sv, x) for x in s], path.speed(s), atol=1e-14)
        out = np.empty(50)
        K.kin_advance(pt, sx, sv, 0.2, 0.01, out)
        ref = [0.2]
        for _ in range(50):
            ref.append(path.advance(ref[-1], 0.01))
        np.testing.assert_allclose(out, ref[1:], atol=1e-14)


def test_round_is_half_to_even():
    for x in [0.5, 1.5, 2.5, -0.5, 2.4999, 2.5001, 7.0, -3.5]:
        assert bk.kernels("numpy")._round(x) == round(x)
