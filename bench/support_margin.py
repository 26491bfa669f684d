"""The static support margin of a walk, kinematically: per frame, the signed distance (+ inside) of
the whole figure's centre of mass — every section's box and every link at the frame's joint angles,
as the MuJoCo model places their masses (sim/mjcf.py) — from the edge of the convex hull of the
feet the gait has down, over frames with three feet or more; the worst and the mean per path. No
physics: it says whether a walk can stand on its feet at all before a preview asks it to.

    .venv/bin/python bench/support_margin.py [FIGURE] [--gait G] [--seconds 6]
"""

from __future__ import annotations

import argparse

import numpy as np

#: the paths of the physics table (bench/physics_table.py)
PATHS = ("straight:3", "circle:1.0", "eight:1.0")


def com_world(fig, body: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(3,) the figure's centre of mass in the world at root pose body (4, 4) and joints q (N,)."""
    poses = fig.section_poses(q)
    m_sum, mc = 0.0, np.zeros(3)
    for s in fig.sections:
        m_sum += s.mass_kg
        mc += s.mass_kg * poses[s.name][:3, 3]
    for c in fig.chains:
        P = poses[c.parent]
        F = c.frames(q[fig.slices[c.name]])[:, :3, 3]
        mid = 0.5 * (F[:-1] + F[1:]) @ P[:3, :3].T + P[:3, 3]
        m_sum += float(c.link_mass_kg.sum())
        mc += c.link_mass_kg @ mid
    return body[:3, :3] @ (mc / m_sum) + body[:3, 3]


def margin_m(p: np.ndarray, feet: np.ndarray) -> float:
    """Signed distance (m) of p (2,) from the edges of the convex polygon of feet (m ≥ 3, 2), + inside
    (the least over the edges of the hull's vertices sorted by angle about their mean)."""
    c = feet.mean(axis=0)
    pts = feet[np.argsort(np.arctan2(feet[:, 1] - c[1], feet[:, 0] - c[0]))]
    e = np.roll(pts, -1, axis=0) - pts
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]   # outward (ccw)
    return float(np.min(-np.einsum("ij,ij->i", p - pts, n)))


def run(fig_name: str, gait: str | None, path: str, seconds: float) -> tuple[float, float, float]:
    """(worst margin m, its time s, mean margin m) of the walk over `seconds`."""
    from poda_hw import load_figure
    from poda_hw.locomotion.engine import Engine
    fig = load_figure(fig_name)
    eng = Engine(fig, gait=gait, path=path)
    worst, worst_t, all_m = np.inf, 0.0, []
    for f in eng.run(seconds):
        feet = f.feet_in_world[f.contact][:, :2]
        if len(feet) < 3:
            continue
        m = margin_m(com_world(fig, f.body_in_world, f.q)[:2], feet)
        all_m.append(m)
        if m < worst:
            worst, worst_t = m, f.t
    return worst, worst_t, float(np.mean(all_m)) if all_m else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("figure", nargs="?", default="poda_quadruped")
    ap.add_argument("--gait", default=None)
    ap.add_argument("--seconds", type=float, default=6.0)
    a = ap.parse_args()
    for path in PATHS:
        worst, t, mean = run(a.figure, a.gait, path, a.seconds)
        print(f"{a.figure} {a.gait or 'default'} {path:11s} worst {1000 * worst:6.1f} mm at {t:.2f} s, "
              f"mean {1000 * mean:5.1f} mm")


if __name__ == "__main__":
    main()
