"""The physics-preview table of docs/mujoco.md: every shipped figure's default gait, and for the
quadrupeds trot and pace (the servo quadruped) or bound (the PODA animal), on a straight path, a radius-1 m circle and a
radius-1 m figure eight, simulated with the default model (each figure's own actuators: its
`[actuators]`, else sized to it; default gains, friction, timestep), closed loop (the engine steered
from the measured pose, sim/steering.py) unless --open-loop. Prints one Markdown row per case and
writes its rows into bench/physics_table.json: a row of the same figure, gait, path and loop there is
replaced, the others are kept (a subset run updates its rows; --out FILE writes only this run's).

    .venv/bin/python bench/physics_table.py [--only FIGURE] [--gait G] [--path P] [--servo S] [--jobs 2]
                                            [--open-loop] [--d-gain S --out FILE]
    .venv/bin/python bench/physics_table.py --show        # the Markdown table of the JSON, as it is

A case is exactly what `poda preview FIGURE --gait GAIT --path PATH --physics --closed-loop --seconds S`
(without --closed-loop: --open-loop) runs, S
the time the engine's body takes for the case's distance (2 m; on the eight 7 m, past its crossing
at 2π m where the turn reverses; a run ends early once the figure is down): the figure's own timing
for that gait (its [gaits.NAME] table or [locomotion], else the library's), the engine's PODA body
dynamics.

Pass (issue 15): distance along the path ≥ 90 % of the commanded distance, heading error ≤ 10°
against both the engine's body heading and the path's tangent, min uprightness > 0.8, no fall.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

#: (figure, gait): every shipped figure's default gait (None); the servo quadruped's trot and pace,
#: the PODA animal's trot and bound
CASES = [
    ("servo_quadruped", None), ("servo_quadruped", "trot"), ("servo_quadruped", "pace"),
    ("poda_quadruped", None), ("poda_quadruped", "trot"), ("poda_quadruped", "bound"),
    ("hexapod", None), ("insect14", None), ("biped", None),
]
#: path → distance (m) walked on it (--eight-m changes the eight's)
PATHS = {"straight:3": 2.0, "circle:1.0": 2.0, "eight:1.0": 7.0}
TABLE = Path(__file__).with_name("physics_table.json")


def run_case(fig_name: str, gait: str | None, path: str, distance_m: float, servo: str | None = None,
             closed_loop: bool = True, d_gain_s: float = 0.0) -> dict:
    from poda_hw import load_figure
    from poda_hw.errors import PodaError
    from poda_hw.locomotion.engine import Engine
    from poda_hw.sim.mjcf import ModelOptions
    from poda_hw.sim.preview import physics_preview
    fig = load_figure(fig_name)
    t = time.perf_counter()
    try:
        eng = Engine(fig, gait=gait, path=path)
    except PodaError as e:
        return dict(figure=fig_name, gait=gait or "", path=path, loop="closed" if closed_loop else "open",
                    refused=str(e))
    rep = physics_preview(eng, distance_m / eng.gait.speed_mps, ModelOptions(servo=servo, d_gain_s=d_gain_s),
                          stop_when_fallen=True,
                          closed_loop=closed_loop)
    sat = sorted(rep.saturation.items(), key=lambda kv: -kv[1])
    return dict(rep.as_dict(), figure=fig_name, gait=eng.gait.name, duty=eng.gait.duty,
                period_s=eng.gait.period_s, speed_mps=eng.gait.speed_mps, path=path,
                most_saturated=sat[0] if sat else ("", 0.0), compute_s=time.perf_counter() - t)


def passes(r) -> bool:
    """The bar (poda_hw.sim.tune.meets_bar, the one `poda tune` searches for), for a row not refused."""
    from poda_hw.sim.tune import meets_bar
    return "refused" not in r and meets_bar(r)


HEADER = ("| figure | gait | duty | period s | speed m/s | path | loop | distance / commanded m | % | "
          "heading err deg (vs path) | min upright | fell | max slip mm | most saturated (of the time) | pass |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def row(r) -> str:
    if "refused" in r:
        return (f"| {r['figure']} | {r['gait']} | | | | {r['path']} | {r.get('loop', 'open')} | "
                f"refused: {r['refused'][:90]} | | | | | | | no |")
    name, frac = r["most_saturated"]
    pct = f"{100 * r['distance_m'] / r['commanded_distance_m']:.0f}" if r["commanded_distance_m"] > 0 else "—"
    return (f"| {r['figure']} | {r['gait']} | {r['duty']:.2f} | {r['period_s']:g} | {r['speed_mps']:.3f} | "
            f"{r['path']} | {r.get('loop', 'open')} | {r['distance_m']:.3f} / {r['commanded_distance_m']:.3f} | "
            f"{pct} | {r['heading_error_deg']:.1f} "
            f"({r['path_heading_error_deg']:.1f}) | {r['min_upright']:.3f} | {'yes' if r['fell'] else 'no'} | "
            f"{1000 * r['max_foot_slip_m']:.1f} | {name} {100 * frac:.0f} % | {'yes' if passes(r) else 'no'} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default=None, help="figures, comma-separated")
    ap.add_argument("--gait", default=None, help="one gait ('default': the figure's own)")
    ap.add_argument("--path", default=None, help="one path (straight:3, circle:1.0, eight:1.0)")
    ap.add_argument("--servo", default=None, help="one servo profile for every joint (default: the figure's)")
    ap.add_argument("--d-gain", type=float, default=0.0, metavar="S",
                    help="a D gain on every joint, S s x its P gain (a probe: only with --out)")
    ap.add_argument("--eight-m", type=float, default=PATHS["eight:1.0"], help="distance on the eight (m)")
    ap.add_argument("--jobs", type=int, default=2, help="processes (at most 2 on this machine)")
    ap.add_argument("--open-loop", action="store_true",
                    help="the engine's frames as planned, not steered from the measured pose")
    ap.add_argument("--out", default=None, help="write this run's rows only, to this file")
    ap.add_argument("--show", action="store_true",
                    help="print the table of bench/physics_table.json (closed loop where measured), run nothing")
    a = ap.parse_args()
    if a.d_gain and a.out is None:
        ap.error("--d-gain is a probe, not the table's model: give --out FILE")
    if a.show:
        print(HEADER)
        rows = json.loads(TABLE.read_text())
        closed = {_key(r)[:3] for r in rows if _key(r)[3] == "closed"}
        print("\n".join(row(r) for r in rows if _key(r)[3] == "closed" or _key(r)[:3] not in closed))
        return
    paths = dict(PATHS, **{"eight:1.0": a.eight_m})
    todo = [(f, g, p, d, a.servo, not a.open_loop, a.d_gain) for f, g in CASES for p, d in paths.items()
            if (a.only is None or f in a.only.split(",")) and (a.gait is None or a.gait == (g or "default"))
            and a.path in (None, p)]
    print(HEADER, flush=True)
    with ProcessPoolExecutor(max_workers=max(1, min(a.jobs, 2))) as pool:
        rows = []
        for r in pool.map(run_case, *zip(*todo, strict=True)):
            rows.append(r)
            print(row(r), flush=True)
    if a.out is not None:
        Path(a.out).write_text(json.dumps(rows, indent=1) + "\n")
    else:
        TABLE.write_text(json.dumps(merged(json.loads(TABLE.read_text()) if TABLE.exists() else [], rows),
                                    indent=1) + "\n")


def _key(r) -> tuple:
    return r["figure"], r["gait"], r["path"], r.get("loop", "open")


def merged(old: list[dict], new: list[dict]) -> list[dict]:
    """The rows of `old` in their order with those of `new` in place of the rows of the same figure,
    gait, path and loop; a new row of another loop goes just before its twin, any other at the end."""
    fresh = {_key(r): r for r in new}
    had = {_key(r) for r in old}
    out: list[dict] = []
    for r in old:
        for k in [k for k in fresh if k[:3] == _key(r)[:3] and k != _key(r) and k not in had]:
            out.append(fresh.pop(k))
        out.append(fresh.pop(_key(r), r))
    return out + list(fresh.values())


if __name__ == "__main__":
    main()
