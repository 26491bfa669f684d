"""`python -m bench` (make bench): the benchmark suite of issue 8, printed as markdown tables and written
to bench/results.json (medians of repeated timings, ratios, the issue's targets met or missed).

    python -m bench [--quick] [--only engine,setup,posture,cold,live,ik,stream,memory,previews,studio]
                    [--out bench/results.json] [--frames 1000000] [--engine-seconds 20] [--live-frames 1000000]

Sections: engine frames per CPU second, a row per figure × path × gait, and with live steering
(bench/engine_fps.py); engine set-up, live commands, the studio's parameter change and the engine's deep
copy per figure (bench/setup.py, issue 18); a posture command's checks, its move's start and frames per figure
and posture (bench/posture.py); the cold start (bench/cold_start.py); the leg IK step on the PODA
animal against pinocchio, roboticstoolbox, ikpy and batched NumPy (bench/ik_step.py); the stream's
highest sustainable rate on the emulated bus against the wire limit (bench/stream_rate.py); memory
over 10⁶ frames, and with live commands (bench/memory.py); physics previews per second as `poda tune`
runs them, on 1 and 2 processes (bench/previews.py, issue 15). The peers are the optional extra `bench`
(pip install '.[bench]'); a peer that is not installed is listed as skipped. A section that fails (on a
loaded machine the live section's emulated bus can trip its watchdog) is named with its error and the others
run on; the file is written (the section's last result kept, if it had one) and the exit status is 1.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from . import cold_start, engine_fps, jsonout, osc_latency, posture, previews, setup, studio

SECTIONS = ("engine", "setup", "posture", "cold", "live", "ik", "stream", "memory", "previews", "studio")


def _ik_table(r) -> list[str]:
    lines = [f"PODA animal, {r['legs']} legs × {r['joints_per_leg'][0]} joints, every foot moved "
             f"{r['offset_m'] * 1000:.0f} mm; medians of repeated timings; ratio = time / LegSolver's.", "",
             "| solver | kind | median µs | min µs | ratio | same answer | note |", "|---|---|---:|---:|---:|---|---|"]
    for name, row in r["rows"].items():
        lines.append(f"| {name} | {row['kind']} | {row['median_s'] * 1e6:,.1f} | {row['min_s'] * 1e6:,.1f} | "
                     f"{row['ratio']:,.1f}× | {row['check']} | {row['note']} |")
    for name, why in r["skipped"].items():
        lines.append(f"| {name} | — | — | — | — | skipped: {why} | |")
    return lines


def _stream_table(r) -> list[str]:
    lines = ["Wire limit of 12 XL430-W250 at 1,000,000 baud, return delay 0, the present positions read back every "
             "frame by Fast Sync Read (one status packet) or Sync Read (one per servo), from the bytes dynamixel_sdk "
             "exchanges with the emulator, which charges the same bytes on one half-duplex line. pty: the emulator "
             "in its own process with real-time threads (its sustained rate the median of the runs); pty_normal: "
             "ordinary scheduling.", "",
             "| read | bus | wire limit Hz | write+read round trip Hz | of wire limit | stream sustained Hz "
             "| of wire limit | ladder (Hz: skipped, p99 late ms) |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    null = r.get("null_driver")
    if null:
        lines.append(f"| — | null_driver | — | {null['round_trip_hz']:,.0f} | — | {null['sustained_hz']:.0f} | — | |")
    for read in ("fast_sync_read", "sync_read"):
        res = r.get(read)
        if res is None:
            continue
        lim = res["limit"]
        for mode in ("pty", "pty_normal", "in_process"):
            m = res.get(mode)
            if m is None:
                continue
            ladders = [" ".join(f"{x['rate_hz']:.0f}: {x['skipped']}, {x['p99_late_ms']:.1f};" for x in run["stream"])
                       for run in m.get("runs", [])]
            sus = m.get("sustained_hz")
            sustained = "| " if sus is None else f"{sus:.0f} | {m['of_wire_limit']:.0%}"
            lines.append(f"| {read} | {mode} | {lim['wire_limit_hz']:.0f} ({lim['frame_ms']:.2f} ms, "
                         f"{lim['bytes']['sync_write']} + {lim['bytes']['read']} + {lim['bytes']['replies']} B) | "
                         f"{m['round_trip_hz']:,.0f} | {m['round_trip_of_wire_limit']:.0%} | {sustained} | "
                         f"{' / '.join(ladders)} |")
    if "note" in r:
        lines += ["", r["note"]]
    return lines


def _memory_table(r) -> list[str]:
    f, e = r["fast_path"], r["engine"]

    def mib(b: float) -> str:
        return f"{b / 2**20:.1f}"

    return ["| run | frames | frames/s | memory | growth | flat |", "|---|---:|---:|---|---|---|",
            f"| LegSolver.track ({f['backend']}), PODA animal | {f['frames']:,} | {f['frames_per_s']:,.0f} | RSS "
            f"{mib(f['rss_bytes'][0])} → {mib(f['rss_bytes'][-1])} MiB | "
            f"{f['growth_after_first_sample_bytes'] / 2**10:+.0f} KiB "
            f"after the first sample | {'yes' if f['flat'] else 'NO'} |",
            f"| Engine(kinematic=True), {e['figure']} (public API) | {e['frames']:,} + {e['traced_frames']:,} traced | "
            f"{e['frames_per_s']:,.0f} | RSS {mib(e['rss_bytes'][0])} → {mib(e['rss_bytes'][-1])} MiB; traced peak "
            f"{e['traced_peak_early_bytes'] / 2**10:.0f} → {e['traced_peak_late_bytes'] / 2**10:.0f} KiB | "
            f"RSS later-half peak "
            f"{e['rss_later_half_peak_growth_bytes'] / 2**10:+.0f} KiB | {'yes' if e['flat'] else 'NO'} |"] + (
           [f"| Engine({r['live']['figure']}), a live command every {r['live']['every_frames']} frames "
            f"({r['live']['commands']:,} commands) | {r['live']['frames']:,} | "
            f"{r['live']['frames'] / r['live']['elapsed_s']:,.0f} | RSS {mib(r['live']['rss_bytes'][0])} → "
            f"{mib(r['live']['rss_bytes'][-1])} MiB | RSS later-half peak "
            f"{r['live']['rss_later_half_peak_growth_bytes'] / 2**10:+.0f} KiB | "
            f"{'yes' if r['live']['flat'] else 'NO'} |"] if "live" in r else [])


def _row(target: str, measured: str, met: bool, note: str = "") -> str:
    """One row of the targets table."""
    return f"| {target} | {measured} | {'yes' if met else 'NO'}{note} |"


def _targets(results) -> list[str]:
    lines = ["| target (issue 8, 18) | measured | met |", "|---|---|---|"]
    ik = results.get("ik", {}).get("target")
    if ik:
        lines.append(_row("leg IK step ≥ 5× pinocchio's best path", f"{ik['speedup']:.1f}×", ik["met"]))
    for row in results.get("engine", {}).get("rows", {}).values():
        if "target_cpu_fps" in row:
            lines.append(_row(f"engine ≥ {row['target_cpu_fps']:,} frames per CPU s, {row['figure']} {row['gait']} "
                              f"{row['path']}", f"{row['cpu_fps']:,.0f} ({row['of_target']:.0%})",
                              row["of_target"] >= 1))
    ls = results.get("engine", {}).get("live")
    if ls:
        lines.append(_row(f"live steering (a command every second): frames per CPU s within {ls['within']:.0%} of "
                          f"a fixed path's, {ls['figure']}",
                          f"{ls['of_fixed']:.0%} ({ls['steered_cpu_fps']:,.0f} against {ls['fixed_cpu_fps']:,.0f}; "
                          f"a command {ls['command_cpu_s'] * 1e3:.0f} ms CPU)", ls["met"]))
    su = results.get("setup")
    if su:
        rows = su["rows"].values()
        worst = max(rows, key=lambda r: r["setup_cpu_s"])
        lines.append(_row(f"Engine set-up ≤ {su['setup_target_s'] * 1e3:.0f} ms, every figure (issue 18)",
                          f"worst {worst['figure']} {worst['setup_cpu_s'] * 1e3:.1f} ms CPU "
                          f"({worst['setup_s'] * 1e3:.1f} wall)", all(r["setup_met"] for r in rows)))
        kind, row = max(((k, r) for r in rows for k in r["command_s"]), key=lambda kr: kr[1]["command_s"][kr[0]])
        lines.append(_row(f"re-validating command ≤ {su['command_target_s'] * 1e3:.0f} ms (issue 18)",
                          f"worst {row['figure']} {kind} {row['command_s'][kind] * 1e3:.1f} ms",
                          all(r["command_met"] for r in rows)))
        if "studio_target_s" in su:
            row = max(rows, key=lambda r: r["studio_s"])
            lines.append(_row(f"studio parameter change → first new frame ≤ {su['studio_target_s'] * 1e3:.0f} ms, "
                              f"engine side (issue 18)", f"worst {row['figure']} {row['studio_s'] * 1e3:.1f} ms CPU",
                              all(r["studio_met"] for r in rows)))
    cs = results.get("cold")
    if cs:
        lines.append(_row(f"first `poda walk servo_quadruped --seconds 1` after `make venv` ≤ {cs['walk_target_s']:g} "
                          f"s wall", f"{cs['walk_wall_s']:.1f} s ({cs['walk_cpu_s']:.1f} s CPU)"
                          + (f"; with an empty cache {cs['cold_wall_s']:.0f} s" if "cold_wall_s" in cs else ""),
                          cs["walk_wall_s"] <= cs["walk_target_s"]))
        lines.append(_row(f"later runs ≤ {cs['first_frame_target_s']:g} s to the first frame",
                          f"{cs['first_frame_wall_s']:.2f} s ({cs['first_frame_cpu_s']:.2f} s CPU)",
                          cs["first_frame_wall_s"] <= cs["first_frame_target_s"]))
    lv = results.get("live")
    if lv:
        lines.append(_row(f"OSC message → first goals that differ, p99 ≤ one frame + the write at {lv['rate_hz']:g} "
                          f"Hz (issue 14)", f"p50 {lv['p50_s'] * 1e3:.0f} ms, p99 {lv['p99_s'] * 1e3:.0f} ms",
                          lv["p99_s"] <= lv["target_s"] + 0.002))
    st = results.get("stream", {}).get("target")
    if st:
        lines.append(_row(f"stream ≥ 90 % of the wire limit (Fast Sync Read, {st['wire_limit_hz']:.0f} Hz)",
                          f"{st['sustained_hz']:.0f} Hz, {st['of_wire_limit']:.0%}", st["met"]))
    mem = results.get("memory")
    if mem:
        e, f = mem["engine"], mem["fast_path"]
        lines.append(_row("memory flat over 10⁶ frames", f"fast path {f['frames']:,} frames "
                          f"{f['growth_after_first_sample_bytes'] / 2**10:+.0f} KiB; public engine "
                          f"{e['frames'] + e['traced_frames']:,} frames, RSS "
                          f"{e['rss_later_half_peak_growth_bytes'] / 2**10:+.0f} KiB", f["flat"] and e["flat"],
                          "" if f["frames"] >= 10**6 else " (shorter run)"))
        lm = mem.get("live")
        if lm:
            lines.append(_row("memory flat over 10⁶ frames with live commands every second",
                              f"{lm['frames']:,} frames, {lm['commands']:,} commands, RSS later half's peak "
                              f"{lm['rss_later_half_peak_growth_bytes'] / 2**10:+.0f} KiB", lm["flat"],
                              "" if lm["frames"] >= 10**6 else " (shorter run)"))
    return lines


#: each section's markdown table: title, function of its results
TABLES = {"engine": ("Engine frames per CPU second", engine_fps.table),
          "setup": ("Engine set-up, live commands, the studio's change (medians)", setup.table),
          "posture": ("A posture command's preparation (medians)", posture.table),
          "cold": ("Cold start", cold_start.table),
          "live": ("Live latency (OSC → servo goals)", osc_latency.table),
          "ik": ("Leg IK step", _ik_table), "stream": ("Stream rate", _stream_table),
          "memory": ("Memory", _memory_table), "previews": ("Physics previews per second", previews.table),
          "studio": ("The studio in the headless browser (issue 19)", studio.table)}


def markdown(results: dict) -> str:
    """The report of a results dict (the JSON's): the header, the targets, each section's tables."""
    kept = results.get("kept", [])
    tables = []
    for section, (title, table) in TABLES.items():
        if section in results:
            tables += [f"## {title}" + (" (kept from the last run)" if section in kept else ""), ""] \
                + table(results[section]) + [""]
    m = results["machine"]
    header = [f"# poda_hw benchmarks — Python {m['python']}, NumPy {m['numpy']}, {m['cpus']} CPUs, "
              f"load average {m['load_average'][0]:.1f} at the start, numba {'on' if m['numba'] else 'off'}, "
              f"{results['repeats']} repeats (medians)", ""]
    failed = [f"- {section}: {why}" for section, why in results.get("failed", {}).items()]
    if failed:
        header += ["## Failed sections (their results, if any, kept from the last run)", ""] + failed + [""]
    return "\n".join(header + ["## Targets", ""] + _targets(results) + [""] + tables)


def _runs(args, repeats: int) -> dict:
    """Each section's heading and its run (a function of no arguments returning its results), in order."""
    quick = args.quick

    def ik():
        from . import ik_step
        return ik_step.run(repeats, 0.02 if quick else 0.1)

    def stream():
        from . import stream_rate
        return stream_rate.run(seconds=0.7 if quick else 1.5, repeats=1 if quick else 3)

    def memory():
        from . import memory
        return memory.run(args.frames or (100_000 if quick else 1_000_000),
                          args.engine_seconds or (5.0 if quick else 60.0),
                          args.live_frames or (10_000 if quick else 100_000))

    return {"engine": ("engine frames per CPU second (public API):",
                       lambda: engine_fps.run(repeats, 256 if quick else 1024)),
            "setup": ("engine set-up, live commands, the studio's change, deep copy:",
                      lambda: setup.run(5 if quick else 15)),
            "posture": ("a posture command's preparation:", lambda: posture.run(3 if quick else 7)),
            "cold": ("cold start:", lambda: cold_start.run(1 if quick else 3, cold=not quick)),
            "live": ("live latency, OSC message to the servos' goals:",
                     lambda: osc_latency.run(8 if quick else 20, realtime=10)),       # SCHED_FIFO: load
            "ik": ("leg IK step, PODA animal:", ik), "stream": ("stream rate on the emulated bus:", stream),
            "memory": ("memory over a long run:", memory),
            "previews": ("physics previews per second (poda tune's):",
                         lambda: previews.run(repeats=1 if quick else 3, count=2 if quick else 4)),
            "studio": ("the studio in the headless browser:",
                       lambda: studio.run(changes=3 if quick else 5, window_s=3.0 if quick else 5.0))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, shorter runs (a smoke run)")
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated subset of {','.join(SECTIONS)} "
                    "(the other sections already in --out are kept)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    ap.add_argument("--frames", type=int, default=None, help="fast-path memory run length (default 10⁶)")
    ap.add_argument("--engine-seconds", type=float, default=None, help="public-engine memory run (default 60 s)")
    ap.add_argument("--live-frames", type=int, default=None,
                    help="memory run with live commands (default 10⁵ frames; the issue's 10⁶ takes some minutes)")
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = set(only) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown sections {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    repeats = 3 if args.quick else 7
    from poda_hw.compiled.backend import HAVE_NUMBA
    results = {"machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                           "load_average": os.getloadavg(), "numba": HAVE_NUMBA,
                           "time": time.strftime("%Y-%m-%d %H:%M:%S %Z")}, "repeats": repeats}
    out = Path(args.out)
    kept = {}
    if set(only) != set(SECTIONS) and out.exists():      # a partial run keeps the other sections' results
        old = json.loads(out.read_text())
        # every other result kept, the sections not run and the keys bench/studio.py writes beside its own
        kept = {k: v for k, v in old.items()
                if k not in only and k not in ("machine", "repeats", "elapsed_s", "kept", "markdown")}
    t0 = time.perf_counter()
    failed = {}
    for section, (title, run) in _runs(args, repeats).items():
        if section not in only:
            continue
        print(title, flush=True)
        try:
            results[section] = run()
        except Exception as e:                 # one section's failure (a loaded machine's) spares the others
            failed[section] = f"{type(e).__name__}: {e}"[:2000]
            print(f"bench: section {section} failed: {failed[section]}", file=sys.stderr, flush=True)
            if out.exists() and section in (old := json.loads(out.read_text())):
                kept[section] = old[section]      # the last run's result stays in the file, listed as kept
    results["elapsed_s"] = time.perf_counter() - t0
    results.update(kept)
    results["kept"] = sorted(kept)
    results["failed"] = failed
    text = markdown(results)
    results["markdown"] = text
    out.write_text(jsonout.dumps(results))
    print()
    print(text)
    print(f"(written to {out}; {results['elapsed_s']:.0f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
