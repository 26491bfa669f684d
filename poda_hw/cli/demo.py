"""`poda demo`: the main job on the embedded default, no hardware — validate every shipped figure,
walk the servo quadruped around a circle, write its recording and gait plot, print the diagnostics;
then the full chain: the same walk streamed at frame rate by the Dynamixel driver through
`dynamixel_sdk` over a pseudo-terminal to the emulated bus, whose servos MuJoCo physics moves (the
twin); the twin's run is rendered to demo.mp4 and reported in demo_summary.json."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..bridge.recording import Recorder
from ..bridge.rig import load_rig
from ..bridge.stream import Stream, StreamOptions, StreamResult
from ..figure.loader import load_figure, shipped_figures
from ..files import atomic_output, write_text
from ..locomotion.engine import Engine
from ..plotting import save_gait_plot
from ._bridge import check_preflight
from ._drivers import make_drivers
from ._flags import file_name, real
from .check import summary
from .walk import diagnostics

FIGURE, RIG, GAIT, PATH = "servo_quadruped", "dxl_quadruped", "walk", "circle:1.0"
VIDEO_FPS = 30.0
#: the stream's clock thread and the emulator's pty threads run under SCHED_FIFO at this priority where the
#: system permits it (`--realtime`): a show's stream, like hardware, is not held up by the machine's other load
REALTIME_PRIORITY = 20


def register(sub) -> None:
    p = sub.add_parser("demo", help="the embedded default run: no hardware needed", description=__doc__)
    p.add_argument("--out", default="out", metavar="DIR", type=file_name,
                   help="where to write the results (default out/)")
    p.add_argument("--seconds", type=real(0.0, 600.0, lo_open=True, unit="s"), default=10.0, metavar="S",
                   help="length of the walk (default 10, at most 600)")
    p.add_argument("--no-twin", action="store_true", help="skip the streamed MuJoCo twin and its video")
    p.set_defaults(func=run)


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in shipped_figures():
        print("\n".join(summary(load_figure(path))))
    figure = load_figure(FIGURE)
    # the figure's own walk (its period slow enough for the XL430s: the pre-flight check would refuse more)
    engine = Engine(figure, gait=GAIT, path=PATH)
    rec = Recorder(figure.joint_names, figure.leg_names, engine.rate_hz, config=figure.text,
                   settings={"figure": FIGURE, "gait": GAIT, "path": PATH, "period_s": engine.gait.period_s})
    frames = list(engine.run(args.seconds))
    for frame in frames:
        rec.add(frame)
    print("\n".join(diagnostics(engine, rec)))
    recording = rec.save(out / "demo.npz", overwrite=True)
    plot = out / "demo_gait.png"
    with atomic_output(plot, True, "demo") as tmp:
        save_gait_plot(rec.arrays(), figure.leg_names, engine.gait.period_s,
                       f"{figure.name}, {engine.gait.name} on {engine.path.name}", tmp)
    print(f"recording: {recording}\ngait plot: {plot}")
    if not args.no_twin:
        video, summary_path, result = twin_run(engine, frames, out)
        print(f"video: {video}\nsummary: {summary_path}")
        if result.exit_code != 0:
            print(f"demo: the stream ended after {result.frames} of {len(frames)} frames ({result.reason}: "
                  f"{result.message}); the video and summary show what was streamed", file=sys.stderr)
            return result.exit_code
    return 0


def twin_run(engine: Engine, frames: list, out: Path) -> tuple[Path, Path, StreamResult]:
    """Stream `frames` through the Dynamixel driver and a pty to the MuJoCo-moved emulated bus, served
    from a process of its own (`BusTwin`: its physics and its emulator never wait on the stream's
    interpreter lock, nor the stream on theirs); render what the twin did and report it; the stream's
    result (a fault ends it early: its exit status is the demo's)."""
    from ..sim.mj import mujoco
    from ..sim.mjcf import ModelOptions
    from ..sim.mjfigure import MjFigure
    from ..sim.preview import report_of
    from ..sim.twin import servo_profile_of
    from ..sim.video import Progress, VideoWriter
    from ._twin import BusTwin

    rig = load_rig(RIG)
    check_preflight(rig, np.array([f.q for f in frames]), engine.rate_hz, force=False)
    bus = rig.buses[0]
    twin = BusTwin(rig, record_hz=VIDEO_FPS, priority=REALTIME_PRIORITY)
    try:
        pty = twin.ports[bus.name]
        (driver,), _ = make_drivers(rig, {bus.name: pty})
        print(f"streaming {len(frames)} frames: engine -> {bus.driver} driver -> dynamixel_sdk -> {pty} -> "
              f"emulated bus ({len(bus.servos)} {bus.servos[0].model.name}) -> MuJoCo twin", file=sys.stderr)
        stream = Stream(rig, [driver], StreamOptions(rate_hz=engine.rate_hz, realtime_priority=REALTIME_PRIORITY))
        try:
            stream.open()
            result = stream.run(frames)
        finally:
            stream.close()
    finally:
        twin_report = twin.close()
    print("\n".join(stream.summary(result)))

    servo = servo_profile_of(rig)
    mjf = MjFigure(rig.figure, ModelOptions(servo=servo))
    poses = []
    progress = Progress(len(twin_report.history), "rendering demo.mp4")
    video = out / "demo.mp4"
    with atomic_output(video, True, "demo") as tmp, VideoWriter(tmp, mjf.model, fps=VIDEO_FPS) as writer:
        for _, qpos in twin_report.history:
            mjf.data.qpos[:] = qpos
            mjf.data.qvel[:] = 0.0
            mujoco.mj_forward(mjf.model, mjf.data)
            poses.append(mjf.root_pose())
            writer.add(mjf.data)
            progress.update()
    progress.close()
    report = report_of("twin", engine.path, np.array(poses), np.array([f.body_in_world for f in frames]),
                       engine.gait.period_s, VIDEO_FPS, engine.height_m, twin_report.slip_max_m)
    print("\n".join(report.lines()))
    late = result.lateness_s
    data = dict(report.as_dict(), figure=FIGURE, rig=RIG, gait=engine.gait.name, path=engine.path.name,
                period_s=engine.gait.period_s, speed_mps=engine.gait.speed_mps, servo=servo,
                stream={"reason": result.reason, "frames": result.frames, "skipped": result.skipped,
                        "p99_late_ms": float(np.percentile(late, 99) * 1e3) if len(late) else 0.0},
                bus=twin_report.stats[bus.name])
    path = write_text(out / "demo_summary.json", json.dumps(data, indent=2) + "\n", True, "demo")
    return video, path, result
