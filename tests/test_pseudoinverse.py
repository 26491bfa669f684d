"""The four Penrose conditions (paper eq. 4) for every form of the pseudoinverse (eq. 5 and beyond)."""

import numpy as np
import pytest

from poda_hw.limb.pseudoinverse import damped_pinv, pinv, pinv_full_rank, pinv_greville


def penrose(A, X, atol=1e-9):
    np.testing.assert_allclose(A @ X @ A, A, atol=atol)
    np.testing.assert_allclose(X @ A @ X, X, atol=atol)
    np.testing.assert_allclose((X @ A).T, X @ A, atol=atol)
    np.testing.assert_allclose((A @ X).T, A @ X, atol=atol)


def matrices():
    rng = np.random.default_rng(3)
    out = {
        "wide": rng.normal(size=(3, 9)),
        "tall": rng.normal(size=(9, 3)),
        "square": rng.normal(size=(6, 6)),
        "wide_rank2": rng.normal(size=(3, 2)) @ rng.normal(size=(2, 7)),
        "tall_rank2": rng.normal(size=(8, 2)) @ rng.normal(size=(2, 4)),
        "square_rank3": rng.normal(size=(5, 3)) @ rng.normal(size=(3, 5)),
        "zero_column": np.c_[rng.normal(size=(3, 2)), np.zeros(3), rng.normal(size=(3, 1))],
        "zeros": np.zeros((3, 4)),
    }
    return out


@pytest.mark.parametrize("name", list(matrices()))
@pytest.mark.parametrize("form", [pinv, pinv_greville], ids=["svd", "greville"])
def test_penrose_conditions_any_rank(name, form):
    A = matrices()[name]
    penrose(A, form(A))


@pytest.mark.parametrize("name", ["wide", "tall", "square"])
def test_full_rank_forms_by_solve(name):
    A = matrices()[name]
    X = pinv_full_rank(A)
    penrose(A, X)
    np.testing.assert_allclose(X, pinv(A), atol=1e-10)


def test_full_rank_form_refuses_rank_deficient():
    A = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    with pytest.raises(np.linalg.LinAlgError):
        pinv_full_rank(A)


def test_pinv_is_unique_forms_agree():
    for A in matrices().values():
        np.testing.assert_allclose(pinv_greville(A), pinv(A), atol=1e-9)


def test_damped_inverse_tends_to_pinv_and_stays_bounded():
    A = matrices()["wide"]
    np.testing.assert_allclose(damped_pinv(A, 0.0), pinv(A), atol=1e-10)
    S = np.diag([1.0, 1e-9, 0.0]) @ np.eye(3, 5)     # nearly singular
    X = damped_pinv(S, 0.1)
    assert np.abs(X).max() <= 1.0 / (2 * 0.1) + 1e-9


def test_damped_pinv_of_a_stack_is_each_matrix_with_its_own_damping():
    rng = np.random.default_rng(5)
    for shape in ((4, 3, 7), (4, 6, 2)):               # wide and tall
        A = rng.normal(size=shape)
        lam = np.array([0.0, 0.1, 0.5, 2.0])
        X = damped_pinv(A, lam)
        assert X.shape == (shape[0], shape[2], shape[1])
        for g in range(shape[0]):
            np.testing.assert_allclose(X[g], damped_pinv(A[g], lam[g]), rtol=0, atol=1e-13)
        np.testing.assert_allclose(X[0], pinv(A[0]), atol=1e-10)
        assert not np.allclose(X[3], X[0], atol=1e-3)   # each its own λ
