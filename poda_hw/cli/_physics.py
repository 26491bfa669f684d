"""The studio's Physics: `poda preview --physics` of the present settings, in a process of its own (a
MuJoCo run holds the GIL for seconds: in a thread it would stall the page and the stream).

    job = PhysicsJob(present_args(args, state, figure))    # the walk flags with the gait walked now
    job.poll()          # PhysicsProgress: fraction done, then the report's lines (or an error's line)

The child is spawned (not forked: the studio's process runs viser's threads and the stream's), builds
the engine from the flags as `poda preview` does (a rig's servos as the actuators where --rig is
given) and walks PHYSICS_S of it (`sim.preview.physics_preview`), telling its progress every
PROGRESS_EVERY frames through a queue, under the ordinary scheduling (its seconds of MuJoCo never
real-time).
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import queue
from dataclasses import dataclass

from ..errors import PodaError
from ..figure.model import Figure
from ..locomotion.engine import EngineState
from ..locomotion.gait import named_gait

#: the seconds of walk a preview simulates (poda preview's default) and how often it says how far it got
PHYSICS_S = 10.0
PROGRESS_EVERY = 25


@dataclass(frozen=True)
class PhysicsProgress:
    """How far a preview got: `fraction` (0..1) of its frames, then `lines` (the report's: distance %,
    heading error, uprightness, fell) or `error` (one line); `running` until one of them came."""

    running: bool
    fraction: float
    lines: tuple[str, ...] = ()
    error: str = ""


def present_args(args: argparse.Namespace, state: EngineState, figure: Figure) -> argparse.Namespace:
    """`args` with the gait walked now (`state`: its name, period, duty and speed; the phases its
    name gives) in place of --gait, --speed and --period; the rest (figure, path, dynamics, rate,
    rig) as given. `figure`: the one walked (its own [gaits] and legs)."""
    out = argparse.Namespace(**vars(args))
    named = figure.gaits.get(state.gait) or named_gait(state.gait, figure.hips_in_body(), figure.leg_names)
    out.gait = named.with_(duty=state.duty, period_s=state.period_s, speed_mps=state.gait_speed_mps)
    out.speed, out.period = state.gait_speed_mps, state.period_s
    return out


def _preview(args: argparse.Namespace, seconds: float, told) -> None:
    """The child: the preview of `args`, its progress and report (or error) put on `told`; under the
    ordinary scheduling (a page thread beside a real-time stream spawns it real-time: cli/_session.py)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        from ..bridge.rig import load_rig
        from ..figure.loader import load_figure
        from ..sim.preview import physics_preview
        from ._common import engine_from_args, figure_for_rig
        rig = load_rig(args.rig) if args.rig else None
        engine = engine_from_args(args, figure_for_rig(args.figure, rig) if rig else load_figure(args.figure), rig)
        n = max(1, int(round(seconds * engine.rate_hz)))

        def on_frame(k: int, _mjf) -> None:
            if k % PROGRESS_EVERY == 0:
                told.put(("progress", min(1.0, k / n)))
        report = physics_preview(engine, seconds, rig=rig, on_frame=on_frame)
        told.put(("report", tuple(report.lines())))
    except PodaError as e:
        told.put(("error", str(e)))
    except Exception as e:  # noqa: BLE001 - a bug: said in the page, not lost in the child
        told.put(("error", f"the preview failed: {e!r}"))


class PhysicsJob:
    """A physics preview of `args` (the walk flags) running in a spawned process (the module doc)."""

    def __init__(self, args: argparse.Namespace, seconds: float = PHYSICS_S):
        ctx = multiprocessing.get_context("spawn")
        self._told = ctx.Queue()
        self._process = ctx.Process(target=_preview, args=(args, seconds, self._told), daemon=True,
                                    name="studio-physics")
        self._process.start()
        self._state = PhysicsProgress(True, 0.0)

    def poll(self) -> PhysicsProgress:
        """What the child said so far (never waits)."""
        while self._state.running:
            try:
                kind, value = self._told.get_nowait()
            except queue.Empty:
                if not self._process.is_alive() and self._process.exitcode not in (None, 0):
                    self._state = PhysicsProgress(False, self._state.fraction,
                                                  error=f"the preview's process ended (exit {self._process.exitcode})")
                break
            if kind == "progress":
                self._state = PhysicsProgress(True, float(value))
            elif kind == "report":
                self._state = PhysicsProgress(False, 1.0, lines=tuple(value))
            else:
                self._state = PhysicsProgress(False, self._state.fraction, error=str(value))
        if not self._state.running:
            self._process.join(timeout=0)
        return self._state

    def close(self) -> None:
        """End the child if it still runs."""
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(timeout=2.0)
