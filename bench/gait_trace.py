"""What a gait does in physics against what the engine planned, frame by frame (open loop: the
engine's frames as planned, `poda preview --physics`): how much of each leg's planned support its foot
touches the ground, the frames with no foot down, the root's height against the engine's body, the
split between the touchdowns of the two feet of a pair (legs of one relative phase, the bound's front
and rear pairs), the root's roll and its yaw ahead of the engine's (+: turned farther), and the
quasi-static lateral check of a pair on a curve: v²/(r·g) (the needed lateral force over the vertical,
with the centripetal acceleration v²/r of the commanded path) against (w/2)/h (half the pair's foot
spacing over the root's height: the ratio at which the inner foot unloads). No pass/fail: it measures.

    .venv/bin/python bench/gait_trace.py [FIGURE] [--gait G] [--path P] [--seconds S] [--d-gain S]
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

#: a touchdown of the other foot of a pair counts as the same landing within this many frames of the
#: planned one (before or after)
LANDING_WINDOW = (10, 20)


def yaw_deg(R: np.ndarray) -> np.ndarray:
    """(n,) the unwrapped heading (deg) of rotations R (n, 3, 3)."""
    return np.degrees(np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0])))


def roll_deg(R: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(R[:, 2, 1], R[:, 2, 2]))


def onsets(c: np.ndarray) -> np.ndarray:
    """The indices where the bool series c (n,) turns True."""
    return np.flatnonzero(c & ~np.r_[False, c[:-1]])


def pair_splits(planned: np.ndarray, touch: np.ndarray, pairs: list[tuple[int, int]]) -> list[float]:
    """For every planned touchdown of the first leg of each pair, the frames from the right foot's
    first physical touchdown to the left's within LANDING_WINDOW of it (+: the first leg later)."""
    before, after = LANDING_WINDOW
    out = []
    for a, b in pairs:
        for k in onsets(planned[:, a]):
            win = slice(max(k - before, 0), min(k + after, len(touch)))
            ta, tb = onsets(touch[win, a]), onsets(touch[win, b])
            if len(ta) and len(tb):
                out.append(float(ta[0] - tb[0]))
    return out


def trace(figure: str, gait: str | None, path: str, seconds: float, d_gain_s: float = 0.0) -> dict:
    """Run the walk in physics and gather the measurements (module doc)."""
    from poda_hw import load_figure
    from poda_hw.locomotion.engine import Engine
    from poda_hw.sim.mjcf import ModelOptions
    from poda_hw.sim.preview import physics_preview
    fig = load_figure(figure)
    engine = Engine(fig, gait=gait, path=path)
    frames = list(copy.deepcopy(engine).run(seconds))
    root, touch = [], []

    def record(k: int, mjf) -> None:
        root.append(mjf.root_pose())
        touch.append(mjf.foot_contacts())
    rep = physics_preview(engine, seconds, ModelOptions(d_gain_s=d_gain_s), on_frame=record, stop_when_fallen=True)
    n = min(len(root), len(frames))
    R, T = np.array(root[:n]), np.array(touch[:n])                      # (n, 4, 4), (n, L)
    body = np.array([f.body_in_world for f in frames[:n]])
    planned = np.array([f.contact for f in frames[:n]])
    feet = np.array([f.feet_in_world for f in frames[:n]])
    phase = np.round(engine.gait.phase, 6)
    legs = [c.name for c in engine.legs]
    groups = [np.flatnonzero(phase == p) for p in np.unique(phase)]
    pairs2 = [(int(g[0]), int(g[1])) for g in groups if len(g) >= 2]
    split = np.array(pair_splits(planned, T, pairs2)) * engine.dt * 1000
    width = float(np.median([np.linalg.norm(feet[:, a, :2] - feet[:, b, :2], axis=1).mean() for a, b in pairs2])) \
        if pairs2 else float("nan")
    kappa = float(np.max(np.abs(engine.path.curvature(np.linspace(0, engine.path.length_m, 400)))))
    v = engine.gait.speed_mps
    ahead = yaw_deg(R[:, :3, :3]) - yaw_deg(body[:, :3, :3])
    skip = int(round(engine.gait.period_s * engine.rate_hz))            # the first period: the start
    return dict(
        figure=fig.name, gait=engine.gait.name, path=path, frames=n, fell=rep.fell,
        distance=f"{100 * rep.distance_ratio:.0f} %", heading_error_deg=round(rep.heading_error_deg, 1),
        touch_of_planned_support={leg: round(float((T[:, i] & planned[:, i]).sum() / max(planned[:, i].sum(), 1)), 2)
                                  for i, leg in enumerate(legs)},
        no_foot_down=round(float((~T.any(axis=1)).mean()), 2),
        root_z_m=(round(float(R[skip:, 2, 3].min()), 3), round(float(R[skip:, 2, 3].max()), 3)),
        engine_z_m=(round(float(body[skip:, 2, 3].min()), 3), round(float(body[skip:, 2, 3].max()), 3)),
        pair_split_ms=dict(median=round(float(np.median(np.abs(split))), 1) if len(split) else None,
                           max=round(float(np.abs(split).max()), 1) if len(split) else None, landings=len(split)),
        roll_deg=(round(float(roll_deg(R[:, :3, :3]).min()), 1), round(float(roll_deg(R[:, :3, :3]).max()), 1)),
        yaw_ahead_deg=(round(float(ahead.min()), 1), round(float(ahead.max()), 1)),
        lateral=dict(needed=round(v * v * kappa / 9.81, 3),
                     tips_at=round(0.5 * width / float(body[:, 2, 3].mean()), 3)))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("figure", nargs="?", default="poda_quadruped")
    p.add_argument("--gait", default="bound")
    p.add_argument("--path", action="append", help="paths (default straight:3 and circle:1.0)")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--d-gain", type=float, default=0.0, metavar="S", help="a D gain on every joint, S s x its P gain")
    a = p.parse_args(argv)
    for path in a.path or ["straight:3", "circle:1.0"]:
        for k, v in trace(a.figure, a.gait, path, a.seconds, a.d_gain).items():
            print(f"{k:>26}: {v}")
        print()


if __name__ == "__main__":
    main()
