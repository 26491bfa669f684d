"""The leg IK step on the PODA animal's four 9-joint legs, side by side with the peers, on the same
legs, joint vector and targets (feet in their section frames).

Single steps of eq. 6 (same answer, checked to 1e-9 rad before timing): LegSolver (numba), the same
solver on its NumPy back end (plain batched NumPy), pinocchio's best Python path (one tree model, one
computeJointJacobians, a batched NumPy solve) and roboticstoolbox's C jacob0 with the same solve.
Full solves (iterative; the legs are redundant — 9 joints for a 3-D task — so each solver lands on its
own joint solution and the check is that every foot reaches its target): LegSolver.track iterated to
1e-9 m, roboticstoolbox ik_LM on cached ETSs, ikpy's inverse_kinematics.
Block kernels (the engine's per-frame IK, B = 64 frames in one compiled call), on the targets of an
engine run (bound gait, circle:1.0, kinematic body; the spine also along the slalom): median µs per
frame of LegSolver.track_block (four legs) and ConnectorSolver.track_block (the 18-joint spine, full
pose), beside the same frames as chained per-frame calls (LegSolver.track; ik.solve_ik).
"""

from __future__ import annotations

import importlib.util

import numpy as np

from poda_hw import ConnectorSolver, LegSolver, load_figure
from poda_hw.compiled.backend import HAVE_NUMBA
from poda_hw.limb.ik import solve_ik

from .timing import measure

#: the targets: every foot moved this far (m) from the standing pose, in a different direction per leg
OFFSET_M = 0.01
STEP_ATOL = 1e-9
SOLVE_TOL_M = 1e-5
#: block kernels: frames per call, the engine run whose targets they solve, the per-frame budget (µs)
BLOCK_FRAMES = 64
BLOCK_RUN = dict(gait="bound", path="circle:1.0", kinematic=True)
BLOCK_BUDGET_US = 10.0


def _have(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def case(fig):
    q = fig.reference_q.copy()
    solver = LegSolver(fig, "numpy")
    directions = np.array([[1, 0, 0.5], [-1, 0.3, 0], [0.5, -1, -0.5], [0, 1, 1]], dtype=float)
    directions = directions[np.arange(len(fig.legs)) % 4]
    targets = solver.feet(q) + OFFSET_M * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    return q, targets


def run(repeats: int = 7, run_s: float = 0.05, log=print) -> dict:
    fig = load_figure("poda_quadruped")
    q, targets = case(fig)
    plain = LegSolver(fig, "numpy")
    ji = plain.joint_index
    arrays = (plain.lower, plain.upper, fig.center[ji], fig.gain[ji], plain.scale, np.ones(len(fig.legs)))
    reference = plain.step(q, targets)
    rows, skipped = {}, {}

    def add(name, kind, fn, answer, note=""):
        got = fn() if answer is None else answer
        if kind == "step":
            err = float(np.max(np.abs(got - reference)))
            ok = err <= STEP_ATOL
            check = f"‖q − q_LegSolver‖∞ = {err:.1e} rad"
        else:
            feet = LegSolver(fig, "numpy").feet(got)
            err = float(np.max(np.linalg.norm(feet - targets, axis=1)))
            ok = err <= SOLVE_TOL_M
            check = f"max foot error {err:.1e} m"
        if not ok:
            raise AssertionError(f"{name}: not the same answer ({check})")
        t = measure(fn, repeats, run_s)
        rows[name] = dict(kind=kind, check=check, note=note, **t)
        log(f"  {name}: {t['median_s'] * 1e6:.1f} µs ({check})")

    if HAVE_NUMBA:
        fast = LegSolver(fig, "numba")
        out = np.empty(fig.n_joints)
        add("LegSolver.step (numba)", "step", lambda: fast.step(q, targets, out=out), None,
            "preallocated output")
    add("batched NumPy (LegSolver, numpy back end)", "step", lambda: plain.step(q, targets), None)
    def build(name, make):
        """A peer's model, or None (and the reason in `skipped`) when it is missing or fails to load."""
        if not _have(name):
            skipped[name] = "not installed (pip install '.[bench]')"
            return None
        try:
            return make()
        except Exception as e:                     # a broken install must not stop the other rows
            skipped[name] = f"failed to load: {type(e).__name__}: {e}"
            return None

    from poda_hw.limb.ik import step_batch

    from . import peers
    pin = build("pinocchio", lambda: peers.PinocchioLegs(fig.legs, ji))
    if pin is not None:
        add("pinocchio: computeJointJacobians + batched NumPy solve", "step",
            lambda: pin.step(q, targets, arrays), None, "the same damping and limit rules")
        add("pinocchio: computeJointJacobians + minimal solve", "step",
            lambda: pin.step_minimal(q, targets, fig.center[ji], fig.gain[ji]), None,
            "no damping, no limits: its floor; same answer here (no leg near a singularity or limit)")
    rtb = build("roboticstoolbox", lambda: peers.RtbLegs(fig.legs))
    ql = q[ji]
    if rtb is not None:
        def rtb_step():
            feet, J = rtb.kinematics(ql)
            out = q.copy()
            out[ji] = ql + step_batch(J, ql, targets - feet, *arrays)[0]
            return out
        add("roboticstoolbox: jacob0 + batched NumPy solve", "step", rtb_step, None)

    solver = LegSolver(fig)
    add("LegSolver.track to 1e-9 m (full solve)", "solve",
        lambda: solver.track(q, targets, steps=50, tol_m=1e-9), None)
    if rtb is not None:
        def rtb_solve():
            out = q.copy()
            out[ji] = rtb.solve(ql, targets)
            return out
        add("roboticstoolbox: ik_LM per leg (full solve)", "solve", rtb_solve, None)
    ik = build("ikpy", lambda: peers.IkpyLegs(fig.legs))
    if ik is not None:
        def ikpy_solve():
            out = q.copy()
            out[ji] = ik.solve(ql, targets)
            return out
        add("ikpy: inverse_kinematics per leg (full solve)", "solve", ikpy_solve, None)

    base_step = rows.get("LegSolver.step (numba)", rows["batched NumPy (LegSolver, numpy back end)"])["median_s"]
    base_solve = rows["LegSolver.track to 1e-9 m (full solve)"]["median_s"]
    for r in rows.values():
        r["ratio"] = r["median_s"] / (base_step if r["kind"] == "step" else base_solve)
    block = _block_rows(fig, repeats, run_s, log)
    rows.update(block["rows"])
    pin_row = rows.get("pinocchio: computeJointJacobians + minimal solve")
    target = None
    if pin_row and HAVE_NUMBA:
        speedup = pin_row["median_s"] / rows["LegSolver.step (numba)"]["median_s"]
        target = {"goal": "LegSolver.step ≥ 5× faster than pinocchio's best path (its minimal solve)",
                  "speedup": speedup,
                  "met": speedup >= 5.0}
    return {"figure": "poda_quadruped", "legs": len(fig.legs), "joints_per_leg": [c.n for c in fig.legs],
            "offset_m": OFFSET_M, "rows": rows, "skipped": skipped, "target": target,
            "block": block["summary"]}


def engine_blocks(fig, frames: int, **run):
    """The IK inputs of an engine run, as the engine hands them to the block kernels: legs [(q0,
    targets, centers, gains)] and spine [(q0, targets)], one entry per block."""
    from poda_hw.locomotion.engine import Engine
    legs, spine = [], []
    leg_call, spine_call = LegSolver.track_block, ConnectorSolver.track_block

    def leg_spy(self, q0, targets, centers, gains, **kw):
        legs.append(tuple(np.array(a) for a in (q0, targets, centers, gains)))
        return leg_call(self, q0, targets, centers, gains, **kw)

    def spine_spy(self, q0, targets, *args, **kw):
        spine.append((np.array(q0), np.array(targets)))
        return spine_call(self, q0, targets, *args, **kw)

    LegSolver.track_block, ConnectorSolver.track_block = leg_spy, spine_spy
    try:
        engine = Engine(fig, **run)
        for _ in range(frames):
            engine.step()
    finally:
        LegSolver.track_block, ConnectorSolver.track_block = leg_call, spine_call
    if not legs or not spine:
        raise AssertionError("the engine did not solve its IK through the block kernels")
    return legs, spine


def _block_rows(fig, repeats, run_s, log) -> dict:
    """Per-frame cost of the block kernels on an engine run's targets, beside chained per-frame calls."""
    legs, spine = engine_blocks(fig, 4 * BLOCK_FRAMES, **BLOCK_RUN)
    slalom = engine_blocks(fig, 4 * BLOCK_FRAMES, **dict(BLOCK_RUN, path=_slalom()))[1]
    legs, spine, slalom = legs[1:], spine[1:], slalom[1:]            # past the first block's set-up
    rows, per_frame = {}, {}
    solver = LegSolver(fig)
    chain = next(c for c in fig.chains if c.name == "spine")
    connector = ConnectorSolver(chain)
    B, L, N = BLOCK_FRAMES, len(fig.legs), fig.n_joints
    out = dict(q_out=np.empty((B, N)), residual_out=np.empty((B, L)),
               locked_out=np.empty((B, L, solver.n_max), dtype=bool), feet_out=np.empty((B, L, 3)))

    def legs_block():
        for a in legs:
            solver.track_block(*a, **out)

    def legs_chained():
        for q, T, C, G in legs:
            for j in range(B):
                q = solver.track(q, T[j], C[j], G[j])
        return q

    q_c, r_c = np.empty((B, chain.n)), np.empty(B)

    def spine_block(blocks):
        def run():
            for q0, T in blocks:
                connector.track_block(q0, T, q_out=q_c, residual_out=r_c)
        return run

    def spine_python():
        for q, T in spine:
            for j in range(B):
                q = solve_ik(chain, T[j], q, tol=1e-7, max_iter=8, restarts=0)[0]

    # the answers: the last block as chained calls, to 1e-12 (legs) and 1e-9 rad (spine, vs solve_ik)
    legs_block()
    err_legs = float(np.max(np.abs(out["q_out"][-1] - legs_chained())))
    spine_block(spine)()
    q = spine[-1][0]
    for j in range(B):
        q = solve_ik(chain, spine[-1][1][j], q, tol=1e-7, max_iter=8, restarts=0)[0]
    err_spine = float(np.max(np.abs(q_c[-1] - q)))
    if err_legs > 1e-12 or err_spine > STEP_ATOL:
        raise AssertionError(f"block kernels differ from chained calls: legs {err_legs:.1e}, spine {err_spine:.1e}")
    frames_legs, frames_spine = len(legs) * B, len(spine) * B
    cases = [("LegSolver.track_block, 4 legs (per frame)", legs_block, frames_legs,
              f"= chained track to {err_legs:.0e}", f"B = {B}; the engine's legs ({BLOCK_RUN['path']})"),
             ("LegSolver.track, 4 legs, chained calls (per frame)", legs_chained, frames_legs, "reference",
              "one dispatcher call a frame"),
             ("ConnectorSolver.track_block, spine (per frame)", spine_block(spine), frames_spine,
              f"= solve_ik to {err_spine:.0e} rad", f"B = {B}; 18 joints, full pose ({BLOCK_RUN['path']})"),
             ("ConnectorSolver.track_block, spine on the slalom (per frame)", spine_block(slalom),
              len(slalom) * B, "", f"B = {B}; the bend changes every frame"),
             ("ik.solve_ik, spine, per frame (pure Python)", spine_python, frames_spine, "reference",
              "what Engine._join_sections called before")]
    for name, fn, frames, check, note in cases:
        t = measure(fn, repeats, run_s)
        t = {k: (v / frames if k.endswith("_s") else v) for k, v in t.items()}
        rows[name] = dict(kind="block", check=check, note=note, **t)
        per_frame[name] = t["median_s"] * 1e6
        log(f"  {name}: {t['median_s'] * 1e6:.2f} µs")
    ref = {"LegSolver": "LegSolver.track, 4 legs, chained calls (per frame)",
           "ConnectorSolver": "ik.solve_ik, spine, per frame (pure Python)", "ik.solve_ik": None}
    for name, r in rows.items():
        base = ref[next(k for k in ref if name.startswith(k))] or name
        r["ratio"] = r["median_s"] / rows[base]["median_s"]
    legs_us = per_frame["LegSolver.track_block, 4 legs (per frame)"]
    spine_us = per_frame["ConnectorSolver.track_block, spine (per frame)"]
    summary = {"frames_per_block": B, "legs_us_per_frame": legs_us, "spine_us_per_frame": spine_us,
               "spine_slalom_us_per_frame": per_frame["ConnectorSolver.track_block, spine on the slalom (per frame)"],
               "budget_us": BLOCK_BUDGET_US, "met": legs_us <= BLOCK_BUDGET_US and spine_us <= BLOCK_BUDGET_US}
    return {"rows": rows, "summary": summary}


def _slalom() -> str:
    from importlib.resources import files
    return str(files("poda_hw.configs") / "paths" / "slalom.toml")
