"""The engine's frames on every shipped figure × its default gait × {straight, circle}, with live
commands, kept as a regression record (tests/data/engine_golden.npz): a refactor that changes the
engine's numbers shows in tests/test_golden.py. After a change that is meant to alter the frames,
write the record again and say why in the commit:

    python -m tests.golden --write
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

RECORD = pathlib.Path(__file__).parent / "data" / "engine_golden.npz"
FIGURES = ("biped", "hexapod", "insect14", "poda_quadruped", "servo_quadruped")
PATHS = ("straight:3.0", "circle:1.5")
N_FRAMES = 420
#: (frame, keywords of Engine.command): a new speed, a new period, then a new path
COMMANDS = ((140, "speed"), (240, "period"), (330, "path"))


def case_frames(figure_name: str, path: str) -> dict[str, np.ndarray]:
    """q (n, N), body (n, 4, 4), feet (n, L, 3), contact (n, L), residual (n, L), refused (3,)."""
    from poda_hw import load_figure
    from poda_hw.errors import PodaError
    from poda_hw.locomotion.engine import Engine

    eng = Engine(load_figure(figure_name), path=path)
    out = {k: [] for k in ("q", "body", "feet", "contact", "residual")}
    refused = []
    for k in range(N_FRAMES):
        for at, what in COMMANDS:
            if k == at:
                kw = {"speed": dict(speed=0.8 * eng.gait.speed_mps),
                      "period": dict(period=1.1 * eng.gait.period_s),
                      "path": dict(path="circle:2.0")}[what]
                try:
                    eng.command(**kw)
                    refused.append(False)
                except PodaError:
                    refused.append(True)
        f = eng.step()
        for key, value in zip(out, (f.q, f.body_in_world, f.feet_in_world, f.contact, f.residual_m)):
            out[key].append(np.array(value, copy=True))
    arrays = {k: np.array(v) for k, v in out.items()}
    arrays["refused"] = np.array(refused)
    return arrays


def all_cases() -> dict[str, np.ndarray]:
    return {f"{fig}|{path}|{key}": value for fig in FIGURES for path in PATHS
            for key, value in case_frames(fig, path).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {RECORD}")
    ap.add_argument("--against", type=pathlib.Path, default=RECORD, help="compare with this record")
    args = ap.parse_args()
    cases = all_cases()
    if args.write:
        RECORD.parent.mkdir(exist_ok=True)
        np.savez_compressed(RECORD, **cases)
        print(f"wrote {RECORD} ({len(cases)} arrays)")
        return
    kept = np.load(args.against)
    worst = max(float(np.max(np.abs(cases[k].astype(float) - kept[k].astype(float)))) for k in kept.files)
    print(f"largest difference against {args.against}: {worst:.3g}")


if __name__ == "__main__":
    main()
