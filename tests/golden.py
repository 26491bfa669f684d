"""The engine's frames on every shipped figure × its default gait × {straight, circle}, with live
commands (speed, period, path, a gait by name), under the dynamics and on the kinematic body, kept as
a regression record (tests/data/engine_golden.npz): a refactor that changes the
engine's numbers shows in tests/test_golden.py. After a change that is meant to alter the frames,
write the record again and say why in the commit:

    python -m tests.golden --write                       # the numba back end's record
    PODA_HW_NO_NUMBA=1 python -m tests.golden --write    # the NumPy back end's
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

#: one record per back end of the compiled kernels: they agree to rounding, which a nearly stretched
#: leg (the biped's run) can grow to 0.03 rad, so each is compared with its own
RECORDS = {"numba": pathlib.Path(__file__).parent / "data" / "engine_golden.npz",
           "numpy": pathlib.Path(__file__).parent / "data" / "engine_golden_numpy.npz"}
FIGURES = ("biped", "hexapod", "insect14", "poda_quadruped", "servo_quadruped")
N_FRAMES = 420
#: another gait for each figure, commanded by name (insect14's wave again, at another period)
OTHER_GAIT = {"biped": dict(gait="run"), "hexapod": dict(gait="ripple"), "insect14": dict(gait="wave", period=1.2),
              "poda_quadruped": dict(gait="trot"), "servo_quadruped": dict(gait="trot")}
#: name → (path, kinematic body?, commands: (frame, what)), what one of "speed" (0.8 × the speed),
#: "period" (1.1 × the period), "path" (a new path from where the body is), "gait" (OTHER_GAIT)
CASES = {
    "straight:3.0": ("straight:3.0", False, ((140, "speed"), (240, "period"), (330, "path"))),
    "circle:1.5": ("circle:1.5", False, ((140, "speed"), (240, "period"), (330, "path"))),
    "gait": ("straight:3.0", False, ((100, "gait"), (250, "speed"))),
    "kinematic": ("circle:1.5", True, ((100, "gait"), (250, "speed"), (330, "path"))),
}


def case_frames(figure_name: str, case: str) -> dict[str, np.ndarray]:
    """q (n, N), body (n, 4, 4), feet (n, L, 3), contact (n, L), residual (n, L), refused (commands,)."""
    from poda_hw import load_figure
    from poda_hw.errors import PodaError
    from poda_hw.locomotion.engine import Engine

    path, kinematic, commands = CASES[case]
    eng = Engine(load_figure(figure_name), path=path, kinematic=kinematic)
    out: dict[str, list] = {k: [] for k in ("q", "body", "feet", "contact", "residual")}
    refused = []
    for k in range(N_FRAMES):
        for at, what in commands:
            if k == at:
                kw = {"speed": dict(speed=0.8 * eng.gait.speed_mps),
                      "period": dict(period=1.1 * eng.gait.period_s),
                      "path": dict(path="circle:2.0"),
                      "gait": OTHER_GAIT[figure_name]}[what]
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
    return {f"{fig}|{case}|{key}": value for fig in FIGURES for case in CASES
            for key, value in case_frames(fig, case).items()}


def record() -> pathlib.Path:
    """The record of the back end this process runs (numba unless missing or PODA_HW_NO_NUMBA=1)."""
    from poda_hw.compiled.backend import HAVE_NUMBA
    return RECORDS["numba" if HAVE_NUMBA else "numpy"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the record of this back end")
    ap.add_argument("--against", type=pathlib.Path, default=None, help="compare with this record")
    args = ap.parse_args()
    cases = all_cases()
    if args.write:
        np.savez_compressed(record(), **cases)
        print(f"wrote {record()} ({len(cases)} arrays)")
        return
    against = args.against or record()
    kept = np.load(against)
    worst = max(float(np.max(np.abs(cases[k].astype(float) - kept[k].astype(float)))) for k in kept.files)
    print(f"largest difference against {against}: {worst:.3g}")


if __name__ == "__main__":
    main()
