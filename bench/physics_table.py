"""The physics-preview table of docs/mujoco.md: each figure and gait on a 2 m straight and on 2 m of a
radius-1 m circle, simulated with the default model (servo profile per figure, default gains,
friction, timestep). Prints one Markdown row per case and writes bench/physics_table.json.

    .venv/bin/python bench/physics_table.py [--only FIGURE] [--distance 2.0] [--kinematic] [--no-variants]

A `default` case is exactly what `poda preview FIGURE --gait GAIT --path PATH --physics` runs: the
figure's own timing for that gait (its [gaits.NAME] table or [locomotion], else the library's), the
engine's PODA body dynamics, the default model. Variants change one stated thing: `duty=0.5` is the
library gait's duty (the figure ships 0.6), `period=P` a gait period other than the figure's.
--kinematic runs the engine's kinematic body instead (the body follows the path exactly).

Pass (the issue's Done-when line): distance along the path ≥ 90 % of the commanded distance, heading
error ≤ 10° against both the engine's body heading and the path's tangent, min uprightness > 0.8,
no fall.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from poda_hw import load_figure
from poda_hw.locomotion.engine import Engine
from poda_hw.locomotion.gait import named_gait
from poda_hw.sim.mjcf import ModelOptions
from poda_hw.sim.preview import physics_preview

#: (figure, gait, servo profile): the servo quadruped's rig has XL430s, the hexapod's AX-12As; the
#: insect has no rig (XL430)
REQUIRED = [
    ("servo_quadruped", "walk", "XL430-W250"),
    ("servo_quadruped", "trot", "XL430-W250"),
    ("hexapod", "tripod", "AX-12A"),
    ("insect14", "wave", "XL430-W250"),
]
#: (figure, gait, servo, variant): what the figures shipped before (the library's duty-0.5 gaits at 1 s,
#: the quadruped's 2 s walk)
VARIANTS = [
    ("servo_quadruped", "walk", "XL430-W250", "period=2"),
    ("servo_quadruped", "trot", "XL430-W250", "duty=0.5,period=1"),
    ("hexapod", "tripod", "AX-12A", "duty=0.5,period=1"),
]
PATHS = ("straight:3", "circle:1.0")


def _variant(text: str | None) -> dict:
    return {k: float(v) for k, v in (kv.split("=") for kv in text.split(","))} if text else {}


def run_case(fig_name, gait, servo, variant, path, distance_m, kinematic=False) -> dict:
    fig = load_figure(fig_name)
    v = _variant(variant)
    g = gait
    if "duty" in v:
        g = named_gait(gait, fig.hips_in_body(), fig.leg_names).with_(duty=v["duty"])
    eng = Engine(fig, gait=g, path=path, period=v.get("period"), kinematic=kinematic)
    seconds = distance_m / eng.gait.speed_mps
    t = time.perf_counter()
    rep = physics_preview(eng, seconds, ModelOptions(servo=servo))
    return dict(rep.as_dict(), figure=fig_name, gait=gait, variant=variant or "", duty=eng.gait.duty,
                period_s=eng.gait.period_s, speed_mps=eng.gait.speed_mps, servo=servo, path=path,
                kinematic=kinematic, compute_s=time.perf_counter() - t)


def passes(r) -> bool:
    return (r["distance_m"] >= 0.9 * r["commanded_distance_m"]
            and max(r["heading_error_deg"], r["path_heading_error_deg"]) <= 10
            and not r["fell"] and r["min_upright"] > 0.8)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default=None, help="one figure")
    ap.add_argument("--distance", type=float, default=2.0)
    ap.add_argument("--kinematic", action="store_true", help="the engine's kinematic body (default: dynamics)")
    ap.add_argument("--no-variants", action="store_true", help="only the 8 required cases")
    ap.add_argument("--out", default=str(Path(__file__).with_name("physics_table.json")))
    a = ap.parse_args()
    cases = [(f, g, s, None) for f, g, s in REQUIRED] + ([] if a.no_variants else VARIANTS)
    rows = []
    print("| figure | gait | variant | duty | period s | speed m/s | servo | path | distance / commanded m | % | "
          "heading err deg (vs path) | lateral mm | min upright | max slip mm | pass |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for case in cases:
        if a.only and case[0] != a.only:
            continue
        for path in PATHS:
            r = run_case(*case, path, a.distance, kinematic=a.kinematic)
            rows.append(r)
            print(f"| {r['figure']} | {r['gait']} | {r['variant'] or 'default'} | {r['duty']:.2f} | "
                  f"{r['period_s']:g} | {r['speed_mps']:.3f} | "
                  f"{r['servo']} | {path} | {r['distance_m']:.3f} / {r['commanded_distance_m']:.3f} | "
                  f"{100 * r['distance_m'] / r['commanded_distance_m']:.0f} | {r['heading_error_deg']:.1f} "
                  f"({r['path_heading_error_deg']:.1f}) | {1000 * r['lateral_error_m']:.0f} | "
                  f"{r['min_upright']:.3f} | {1000 * r['max_foot_slip_m']:.1f} | {'yes' if passes(r) else 'no'} |",
                  flush=True)
    Path(a.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
