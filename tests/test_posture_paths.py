"""A posture's move solved on the compiled descent (`Poser`: every sample of the path for every planted leg
in one `LegDescent.follow` call, the soles in one chained `SoleSolver.hold`) against the solver it replaced:
each sample, each planted leg by `solve_ik` without restarts from the sample before (eq. 6 with the centre
angles), a leg with a sole by a one-frame call of the sole task from there — per shipped figure and posture,
from standing."""

import os
import subprocess
import sys

import numpy as np
import pytest

from poda_hw import load_figure
from poda_hw.figure.loader import resolve_figure
from poda_hw.limb.ik import solve_ik
from poda_hw.locomotion import posture as ps
from poda_hw.locomotion.engine import Engine

FIGURES = ["servo_quadruped", "poda_quadruped", "biped", "hexapod", "insect14"]
#: samples along each move compared (the engine's MOVE_SAMPLES is 64: an eighth keeps the reference quick,
#: and its descents long)
SAMPLES = 8


def reference_path(poser: ps.Poser, a: ps.Pose, b: ps.Pose, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The move from a to b at n samples, leg by leg and sample by sample: joints (n, n_joints), residuals
    (n, n_legs) (m)."""
    fig, planted = poser.figure, a.planted & b.planted
    u = np.linspace(0.0, 1.0, n)
    qs, res = [a.q.copy()], [np.zeros(len(poser.legs))]
    for j in range(1, n):
        offset, q, q_from = a.offset + u[j] * (b.offset - a.offset), a.q + u[j] * (b.q - a.q), qs[-1]
        B, sections, r = ps.body_offset(*offset), fig.section_poses(q), np.zeros(len(poser.legs))
        for i, c in enumerate(poser.legs):
            if not planted[i]:
                continue
            sl, S = fig.slices[c.name], B @ sections[c.parent]
            target = S[:3, :3].T @ (poser.feet_root[i] - S[:3, 3])
            if i in poser.soles_root:
                want = S[:3, :3].T @ poser.soles_root[i]
                one, targets = q[None].copy(), np.zeros((1, len(poser.legs), 3))
                one[0, sl], targets[0, i] = q_from[sl], target
                poser._soles.hold(one, targets, want[None, None], ps.POSE_SOLE_ITERATIONS, legs=np.array([i]))
                q[sl] = one[0, sl]
                r[i] = np.linalg.norm(target - c.position(q[sl]))
            else:
                q[sl], r[i] = solve_ik(c, target, q_from[sl], tol=1e-8, max_iter=50, restarts=0)
        qs.append(q)
        res.append(r)
    return np.array(qs), np.array(res)


@pytest.mark.parametrize("name", FIGURES)
def test_every_posture_move_is_the_leg_by_leg_solvers(name):
    eng = Engine(load_figure(resolve_figure(name)))
    poser, stand = eng._standing()
    for posture in eng.figure.postures.values():
        b = poser.target(posture, stand)
        _, qs, res = poser.path(stand, b, SAMPLES)
        want_q, want_res = reference_path(poser, stand, b, SAMPLES)
        assert np.abs(qs - want_q).max() <= 1e-6, posture.name
        assert np.abs(res - want_res).max() <= 1e-9, posture.name
        assert res.max() <= ps.REACH_TOL_M


@pytest.mark.parametrize("name", ["servo_quadruped", "biped"])
def test_a_moves_frames_solved_ahead_are_its_frames_solved_one_by_one(name):
    """`Move.at` solves frames many at once (the move, then MOVE_CHUNK frames of the held pose): the same
    joints as `Poser.solve` frame after frame from the frame before; a frame asked again is solved again."""
    eng = Engine(load_figure(resolve_figure(name)))
    poser, stand = eng._standing()
    b = poser.target(eng.figure.postures["sit"], stand)
    n = 30
    move, q = ps.Move(poser, stand, b, 100, n, "sit"), stand.q
    for k in range(100, 100 + n + ps.MOVE_CHUNK + 5):               # past the first chunk of the hold
        u = float(ps.smoothstep((k - 100) / n))
        q, _ = poser.solve(stand.offset + u * (b.offset - stand.offset), stand.q + u * (b.q - stand.q),
                           move.planted, q)
        offset, got, planted = move.at(k)
        assert np.abs(got - q).max() <= 1e-12, k
        assert np.array_equal(planted, move.planted if k < move.k_end else b.planted)
    again = move.at(k)[1]                                           # asked again: from that frame's joints
    assert np.abs(again - poser.solve(offset, b.q, move.planted, got)[0]).max() <= 1e-12


def test_a_figure_load_alone_does_not_import_numba():
    """The loader's posture checks (one sample each) run on NumPy's descent in a process without the
    kernels: `poda check` pays no numba import (0.4 s) for them; an engine's poser runs compiled."""
    code = "import sys; from poda_hw import load_figure; load_figure('poda_quadruped'); print('numba' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != "PODA_HW_NO_NUMBA"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                          timeout=120)
    assert done.stdout.split() == ["False"]
