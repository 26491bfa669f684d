"""`poda preview FIGURE [--gait G] [--path P] [--seconds S] [--physics] [--out walk.mp4] [--summary FILE.json]`:
the walk in MuJoCo, rendered headless (MP4 or GIF) and reported.

Without --physics the engine's frames pose the figure exactly (a kinematic preview); with --physics the
body is free and servo-like position actuators track the joint angles, so the report says whether the
puppet really walks: distance along the path against the commanded distance, heading error, minimum
uprightness, whether it fell, foot slip in contact. `--closed-loop` steers the engine from the measured
pose (a puppet with a pose estimate: sim/steering.py); without it the engine's frames play as planned
(a puppet without one). `--viewer` opens MuJoCo's interactive viewer instead
of rendering, where a display exists."""

from __future__ import annotations

import contextlib
import json

from ..config import bounds
from ..errors import PodaError
from ..files import atomic_output, check_output, write_text
from ._common import add_walk_flags, engine_from_args, figure_for_rig, offline_frames
from ._flags import file_name, real

#: physics timesteps (s): finer is needlessly slow, coarser than 20 ms loses the servo's control loop
TIMESTEP_S = (1e-5, 0.02)


def register(sub) -> None:
    p = sub.add_parser("preview", help="the walk in MuJoCo: video and a report (kinematic or --physics)",
                       description=__doc__)
    add_walk_flags(p)
    p.add_argument("--physics", action="store_true", help="simulate: actuators track the angles, body free")
    p.add_argument("--closed-loop", action="store_true",
                   help="physics: steer the engine from the measured pose (the path re-anchored once a gait period)")
    p.add_argument("--out", metavar="FILE", type=file_name, help="video to write: .mp4 or .gif (default: none)")
    p.add_argument("--summary", metavar="FILE.json", type=file_name, help="write the report as JSON")
    p.add_argument("--servo", default=None, help="servo profile of every actuator (XL430-W250, STS3215, AX-12A, "
                                                 "MG996R; default: the rig's servos, else the figure's [actuators], "
                                                 "else sized to the figure)")
    p.add_argument("--rig", type=file_name, default=None,
                   help="a rig driving the figure: its servos' models are the actuators, their speeds the engine's")
    p.add_argument("--gain-scale", type=real(0.0, 100.0, lo_open=True), default=1.0, metavar="X",
                   help="multiply the servo's default position gain (physics; up to 100)")
    p.add_argument("--d-gain", type=real(0.0, 1.0, unit="s"), default=0.0, metavar="S",
                   help="a D gain on every joint, S seconds x its position gain (physics; default 0, the "
                        "servos' own)")
    p.add_argument("--timestep", type=real(*TIMESTEP_S, unit="s"), default=None, metavar="S",
                   help="physics timestep (default 0.002)")
    p.add_argument("--fps", type=real(1.0, 240.0, unit="fps"), default=30.0, help="video frame rate (default 30)")
    p.add_argument("--size", default="640x480", metavar="WxH", help="video size (default 640x480)")
    p.add_argument("--viewer", action="store_true", help="open MuJoCo's interactive viewer (needs a display)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out or --summary file")
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise PodaError(f"--size {text}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise PodaError(f"--size {text}: width and height must be 16..4096")
    return w, h


def run(args) -> int:
    from ..bridge.rig import load_rig
    from ..sim.actuators import SERVOS
    from ..sim.clash import ClashPainter
    from ..sim.mjcf import ModelOptions
    from ..sim.mjfigure import MjFigure
    from ..sim.preview import kinematic_preview, physics_preview
    from ..sim.video import Progress, VideoWriter, frame_stride, has_display

    servo = args.servo
    if servo is not None and servo not in SERVOS:
        raise PodaError(f"--servo {servo}: known profiles: {', '.join(SERVOS)}")
    if args.viewer and not has_display():
        raise PodaError("--viewer needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
                        "render a video with --out walk.mp4 instead")
    if args.out and args.viewer:
        raise PodaError("give --out or --viewer, not both")
    if args.closed_loop and not args.physics:
        raise PodaError("--closed-loop steers from the measured pose: it needs --physics (a kinematic preview "
                        "measures nothing)")
    width, height = _size(args.size)
    for flag, out in (("--out", args.out), ("--summary", args.summary)):
        if out:
            check_output(out, args.overwrite, flag)
    rig = load_rig(args.rig) if args.rig else None
    if rig is not None:
        args.rate = args.rate or bounds.DEFAULT_RATE_HZ  # a preview streams nothing: the bus rate does not apply
        offline_frames(args, args.rate)  # engine_from_args checks --seconds only without a rig
    engine = engine_from_args(args, figure_for_rig(args.figure, rig) if rig else None, rig)
    opts = ModelOptions(servo=servo, gain_scale=args.gain_scale, d_gain_s=args.d_gain,
                        **({"timestep_s": args.timestep} if args.timestep else {}))
    mjf = MjFigure(engine.figure, opts, frame_dt_s=engine.dt, rig=rig)
    n_frames = int(round(args.seconds * engine.rate_hz))
    stride = frame_stride(engine.rate_hz, args.fps)
    writer, viewer = None, None
    video = contextlib.ExitStack()
    if args.out:  # rendered to a temporary file that replaces --out only once the video is whole
        tmp = video.enter_context(atomic_output(args.out, args.overwrite, "--out"))
        writer = VideoWriter(tmp, mjf.model, fps=engine.rate_hz / stride, width=width, height=height)
    if args.viewer:
        import mujoco.viewer  # after the sim imports above: MuJoCo is loaded through sim/mj.py
        viewer = mujoco.viewer.launch_passive(mjf.model, mjf.data)
    progress = Progress(n_frames, f"{engine.figure.name} {'physics' if args.physics else 'kinematic'}")

    painter = ClashPainter(mjf) if writer is not None or viewer is not None else None

    def on_frame(k: int, m) -> None:
        progress.update()
        if painter is not None and (viewer is not None or k % stride == 0):
            painter.paint(m.joint_angles())                      # interfering links red in this frame
        if writer is not None and k % stride == 0:
            writer.add(m.data)
        if viewer is not None:
            if not viewer.is_running():
                raise KeyboardInterrupt
            viewer.sync()

    with video:
        try:
            if args.physics:
                report = physics_preview(engine, args.seconds, mjf=mjf, on_frame=on_frame,
                                         closed_loop=args.closed_loop)
            else:
                report = kinematic_preview(engine, args.seconds, mjf=mjf, on_frame=on_frame)
        finally:
            progress.close()
            if writer is not None:
                writer.close()
            if viewer is not None:
                viewer.close()
    print("\n".join(report.lines() + (painter.lines() if painter is not None else [])))
    if writer is not None:
        print(f"  video: {args.out} ({writer.frames} frames at {writer.fps:g} fps)")
    if args.summary:
        data = dict(report.as_dict(), figure=engine.figure.name, gait=engine.gait.name, path=engine.path.name,
                    speed_mps=engine.gait.speed_mps, servo=servo or "")
        text = json.dumps(data, indent=2) + "\n"
        print(f"  summary: {write_text(args.summary, text, args.overwrite, '--summary')}")
    return 0
