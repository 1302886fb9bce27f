"""``terrain-runner run [COURSE] --video OUT.mp4 --json REPORT.json``: cross a course.

Simulates the character crossing the course in physics (:mod:`terrain_runner.compose.runner`)
and writes what happened: the JSON report (:mod:`terrain_runner.compose.report`), an mp4
whose camera follows the character with each phase labelled, and its film strip.
The wall time in the report covers the crossing alone (planner, controllers, foresight
and physics on one thread), not the rendering; the report puts the raw physics
steps/s of ``terrain-runner bench`` (one thread, measured in the same process) beside it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.render.argtypes import even_size, positive, prepare_outputs

#: Frames in the strip.
STRIP_TILES = 10


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "course",
        nargs="?",
        default="default",
        help="a course YAML file or a shipped course's name (default: default)",
    )
    p.add_argument("--video", metavar="OUT.mp4", help="write the mp4 here")
    p.add_argument("--strip", metavar="OUT.png", help="film strip (default: VIDEO with .png)")
    p.add_argument("--json", metavar="OUT.json", help="write the report here")
    p.add_argument(
        "--skills-dir",
        default="skills",
        metavar="DIR",
        help="folder of the skill folders run, jump, vault, drop-roll (default: skills)",
    )
    p.add_argument("--fps", type=positive, default=30.0, help="video frame rate (default 30)")
    p.add_argument("--width", type=even_size, default=640, help="frame width (default 640)")
    p.add_argument("--height", type=even_size, default=360, help="frame height (default 360)")
    p.add_argument("--no-bench", action="store_true", help="skip the physics-only bench")
    p.add_argument(
        "--sampling",
        choices=("escalated", "recipe"),
        default="escalated",
        help="escalated (default): sample harder where a take-off misses its spot and "
        "after each clear; recipe: every phase under its recipe's foresight",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="N",
        help="simulation threads for the foresight's candidates (default 1); with N > 1 the "
        "course is also crossed on one thread, and the report gives both real-time factors",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _outputs(args: argparse.Namespace) -> str | None:
    return prepare_outputs("run", args.video, args.strip, args.json)


def _skills_dir(path: str) -> Path:
    d = Path(path)
    missing = [s for s in ("run", "jump", "vault", "drop-roll") if not (d / s).is_dir()]
    if missing:
        raise InputError(d, f"expected skill folders {', '.join(missing)} in it")
    return d


def phase_at(phases: list[tuple[int, str]], i: int) -> str:
    """The phase that physics step ``i`` belongs to (``phases``: (first step, name))."""
    name = phases[0][1] if phases else ""
    for first, n in phases:
        if first > i:
            break
        name = n
    return name


def render_crossing(crossing, course, video_path: str, strip_path: str, *, fps, width, height):
    """The crossing's mp4 (camera following the character, phases labelled) and strip."""
    from terrain_runner.character.humanoid import HumanoidConfig
    from terrain_runner.render.video import (
        SceneRenderer,
        TrackingCamera,
        VideoWriter,
        compose_strip,
        label,
        strip_indices,
        write_png,
    )
    from terrain_runner.world.build import build_scene

    rep = crossing.report
    t = np.arange(int(np.floor(crossing.duration * fps + 1e-6)) + 1) / fps
    idx = np.clip(np.round(t / crossing.dt).astype(int), 0, len(crossing.qpos) - 1)
    keep = set(strip_indices(len(idx), STRIP_TILES).tolist())
    spec = build_scene(course, humanoid_cfg=HumanoidConfig())
    cam = TrackingCamera(distance=6.0, elevation=-12.0)
    tiles = []
    dt = 1.0 / fps
    with (
        SceneRenderer(spec, width=width, height=height, camera=cam) as rend,
        VideoWriter(video_path, fps=fps) as video,
    ):
        q = crossing.qpos[idx]
        rend.set_state(q[0])
        cam.reset(rend.target, velocity=(q[min(1, len(q) - 1), :3] - q[0, :3]) / dt)
        for k, i in enumerate(idx):
            frame = rend.render(q[k], dt=dt)
            text = (
                f"{course.name}  t {t[k]:.1f} s  x {q[k, 0]:.1f} m  {phase_at(crossing.phases, i)}"
            )
            if k in keep:
                tiles.append(frame)
            video.append(label(frame, text))
    status = "completed" if rep.completed else (
        f"fell at {rep.fall_time:.1f} s, x {rep.fall_x:.1f} m ({rep.fall_phase})"
        if rep.fall_time is not None else "not completed"
    )  # fmt: skip
    title = f"terrain-runner run {course.name}: {status}"
    write_png(strip_path, label(compose_strip(tiles, crop=0.6), title, scale=1.2))


#: report keys that are timings, not the outcome
TIMING_KEYS = ("wall_seconds", "realtime_factor", "physics_steps_per_wall_s", "threads",
               "one_thread", "bench_steps_per_s")  # fmt: skip


def one_thread_check(course, cfg, crossing, *, quiet: bool = False) -> dict:
    """The same course crossed on one thread: its timing beside the threaded one, and
    whether its outcome (report, timings aside, and every pose) was the same."""
    import dataclasses

    from terrain_runner.compose.runner import CourseRunner

    if not quiet:
        print("crossing again on one thread, for the real-time factor", file=sys.stderr)
    one = CourseRunner(course, dataclasses.replace(cfg, threads=1)).cross()
    a, b = crossing.report.to_dict(), one.report.to_dict()
    for d in (a, b):
        for k in TIMING_KEYS:
            d.pop(k, None)
    same = a == b and np.array_equal(crossing.qpos, one.qpos, equal_nan=True)
    rtf = crossing.report.realtime_factor
    return {
        "wall_seconds": one.report.wall_seconds,
        "realtime_factor": one.report.realtime_factor,
        "speedup": None if not one.report.realtime_factor else rtf / one.report.realtime_factor,
        "same_outcome": bool(same),
    }


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import get_course

    strip_path = _outputs(args)
    course = get_course(args.course)
    if args.threads < 1:
        raise InputError("--threads", f"expected at least 1 thread, got {args.threads}")
    cfg = RunnerConfig(
        skills_dir=_skills_dir(args.skills_dir), threads=args.threads,
        escalate=args.sampling != "recipe",
    )  # fmt: skip
    runner = CourseRunner(course, cfg)
    bar = tqdm(
        total=round(course.length, 1), unit="m", desc=f"run {course.name}",
        file=sys.stderr, disable=args.quiet, bar_format="{l_bar}{bar}| {n:.1f}/{total} m "
        "[{elapsed}<{remaining}]",
    )  # fmt: skip

    def progress(x, total):
        bar.n = round(max(bar.n, x), 1)
        bar.refresh()

    crossing = runner.cross(progress=progress)
    bar.close()
    rep = crossing.report
    rep.threads = args.threads
    if args.threads > 1:
        rep.one_thread = one_thread_check(course, cfg, crossing, quiet=args.quiet)
    if not args.no_bench:
        from terrain_runner.sim.bench import measure

        rep.bench_steps_per_s = measure(nsim=16, nstep=500, repeats=3, threads=1)[
            "steps_per_s_1thread"
        ]
    for o in rep.obstacles:
        print(
            f"{o.type} {o.height:g} m at x {o.x:g} ({o.skill}"
            f"{ {True: '', False: ', beyond its family', None: ', family range not measured'}[o.in_range] }): "
            f"{'cleared' if o.success else 'failed: ' + (o.reason or '')}",
            file=sys.stderr,
        )
    rtf = rep.realtime_factor
    print(
        f"{'completed' if rep.completed else 'not completed'}: {rep.sim_seconds:.2f} s simulated "
        f"in {rep.wall_seconds:.2f} s wall, {rtf:.1f}x real time"
        + (
            f" (physics alone: {rep.bench_steps_per_s:.0f} steps/s)"
            if rep.bench_steps_per_s
            else ""
        ),
        file=sys.stderr,
    )
    if rep.one_thread is not None:
        o = rep.one_thread
        print(
            f"{args.threads} threads: {rtf:.1f}x real time; 1 thread: {o['realtime_factor']:.1f}x "
            f"({o['speedup']:.2f}x faster on {args.threads}); same outcome: {o['same_outcome']}",
            file=sys.stderr,
        )
    if args.video:
        t0 = time.perf_counter()
        render_crossing(
            crossing, course, args.video, strip_path, fps=args.fps, width=args.width,
            height=args.height,
        )  # fmt: skip
        rep.video, rep.strip = args.video, strip_path
        print(
            f"wrote {args.video} and {strip_path} ({time.perf_counter() - t0:.1f} s to render)",
            file=sys.stderr,
        )
    if args.json:
        rep.write(args.json)
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
