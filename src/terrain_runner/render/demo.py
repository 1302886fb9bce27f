"""``terrain-runner demo``: what works today, in one video, one strip and one report.

The course runner (``terrain-runner run``) does not yet get across a course, so
the demo shows what works on its own: the three clearing skills that have learned
feedback, the jump onto its 0.31 m step, the speed vault over its 0.7 m box
and the drop-roll off its 0.9 m ledge. Each runs from the start of its
tracked reference (its run-up) on the course it was tracked on, under its
committed controller (the law ``skills/SKILL/feedback.npz`` under the
recipe's sampled foresight, :mod:`terrain_runner.feedback.foresight`), exactly as
``terrain-runner play skills/SKILL --feedback`` simulates it: the character
moves only by its servos, from the exact reference start, with no noise.

Each skill's outcome is judged by the skill's own task check
(:class:`terrain_runner.feedback.clearing.ClearingTask`, the check that the
robustness harness counts), and the JSON report says what it found, failures
included.

The video plays the skills one after the other; each segment holds its last
pose for ``--hold`` seconds. The camera follows a point between the character
and the obstacle's edge, so both stay in view. The strip has one row per
skill.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.render.argtypes import even_size, non_negative, positive, prepare_outputs
from terrain_runner.render.video import (
    SceneRenderer,
    TrackingCamera,
    VideoWriter,
    compose_strip,
    label,
    strip_indices,
    write_png,
)

#: The skills shown, in order: those with learned feedback that clear an obstacle.
DEMO_SKILLS = ("jump", "vault", "drop-roll")
#: Tiles per skill in the strip.
STRIP_TILES = 6
#: What each skill's obstacle is called, for the labels.
OBSTACLE_NAME = {"jump": "step", "vault": "box", "drop-roll": "drop"}


# ---------------------------------------------------------------------------
# simulation
# ---------------------------------------------------------------------------


@dataclass
class SkillRun:
    """One skill, simulated under its feedback policy from the exact reference start.

    Attributes:
      skill: the skill's name.
      folder: its skill folder.
      course: the course it was tracked on (and runs on here).
      obstacle_height_m: the course's obstacle height (step-up, box, drop).
      obstacle_edge: ``(3,)`` the point the skill happens at: the step's riser
        top, the box top's centre, the ledge's edge (m, world).
      dt: physics step (s).
      qpos: ``(S + 1, nq)`` the scene's poses at every physics step from the
        start; after a fall, the last pose before it.
      fell_at_s: time (s from the start) the skill's fall rule fired, or None.
      success: the task check's verdict.
      task_check: the task check's criteria, each True or False.
      controller: what acted: the law alone, or its foresight's settings.
    """

    skill: str
    folder: Path
    course: str
    obstacle_height_m: float
    obstacle_edge: np.ndarray
    dt: float
    qpos: np.ndarray
    fell_at_s: float | None
    success: bool
    task_check: dict[str, bool] = field(default_factory=dict)
    controller: str | dict = "law"

    @property
    def duration(self) -> float:
        return (len(self.qpos) - 1) * self.dt


def _hold_after_fall(q: np.ndarray) -> np.ndarray:
    """Rows with NaN (after a fall) replaced by the last finite row."""
    q = np.array(q)
    ok = ~np.isnan(q).any(axis=1)
    last = np.maximum.accumulate(np.where(ok, np.arange(len(q)), 0))
    return q[last]


def simulate_skill(folder: str | os.PathLike) -> SkillRun:
    """Simulate a clearing skill's controller once, from its exact reference start.

    The same setup as ``play SKILL --feedback`` (the skill's recipe, tracked
    reference, fall rule and policy), one rollout of the whole reference: the
    law under the recipe's foresight where it sets one, else the law alone.

    Raises:
      InputError: the folder has no policy, or it is not a clearing skill.
    """
    from terrain_runner.feedback.clearing import ClearingTask, obstacle
    from terrain_runner.feedback.policy import FeedbackPolicy
    from terrain_runner.feedback.train import POLICY_FILE, load_setup, make_loop, require_policy
    from terrain_runner.world.course import get_course

    folder = Path(folder)
    require_policy(folder)
    skill, track, model, ref, setup = load_setup(folder)
    if ref.cyclic or skill not in OBSTACLE_NAME:
        raise InputError(folder, f"the demo shows clearing skills ({', '.join(DEMO_SKILLS)})")
    course = track["config"]["course"]
    policy = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
    loop = make_loop(skill, model, ref, setup, nthread=1)
    start = ref.start_state[None]
    fcfg = setup.foresight_config()
    if fcfg is None:
        ep = loop.simulate(
            start,
            ref.K,
            M=[Mk[None] for Mk in policy.M],
            a_hat=policy.a_hat[None],
            record_steps=True,
        )
    else:
        from terrain_runner.feedback.foresight import ForesightController

        ep = ForesightController(loop, policy, fcfg).run(start, ref.K, record_steps=True).episode()
    ok, details = ClearingTask(skill, loop).check(ep)
    nq = model.nq
    q = np.concatenate([start[:, 1 : 1 + nq], ep.steps["qpos"][0]], axis=0)
    o = obstacle(model)
    if o is None:
        raise InputError(folder, f"course {course!r} has no obstacle to show")
    edge_x = {"jump": o.x0, "vault": 0.5 * (o.x0 + o.x1), "drop-roll": o.x1}[skill]
    heights = [ob.height for ob in get_course(course).obstacles]
    fall = int(ep.fall_step[0])
    return SkillRun(
        skill=skill,
        folder=folder,
        course=course,
        obstacle_height_m=float(heights[0]),
        obstacle_edge=np.array([edge_x, 0.0, o.top]),
        dt=float(ref.dt),
        qpos=_hold_after_fall(q),
        fell_at_s=None if fall < 0 else fall * float(ref.dt),
        success=bool(ok[0]),
        task_check={k: bool(v[0]) for k, v in details.items()},
        controller="law" if fcfg is None else {"law + foresight": fcfg.to_dict()},
    )


def verdict(r: SkillRun) -> str:
    """One line: what happened to the skill."""
    if r.success:
        return "succeeds"
    if r.fell_at_s is not None:
        return f"fails: fell at {r.fell_at_s:.2f} s"
    failed = [k.replace("_", " ") for k, v in r.task_check.items() if not v]
    return "fails: not " + ", not ".join(failed) if failed else "fails"


# ---------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------


class FramingCamera(TrackingCamera):
    """A :class:`TrackingCamera` that keeps a fixed point (the obstacle) in view too.

    It follows, along x, the point ``weight`` of the way from the character's
    root to ``focus``; across and up it follows the root, as its parent does.
    """

    def __init__(self, focus: np.ndarray, *, weight: float = 0.5, **kw):
        super().__init__(**kw)
        self.focus = np.asarray(focus, float).reshape(3)
        self.weight = float(weight)

    def _mix(self, target: np.ndarray) -> np.ndarray:
        t = np.array(target, float).reshape(3)
        t[0] += self.weight * (self.focus[0] - t[0])
        return t

    def reset(self, target: np.ndarray, velocity: np.ndarray | None = None) -> None:
        v = None if velocity is None else np.asarray(velocity, float) * (1.0 - self.weight)
        super().reset(self._mix(target), v)

    def update(self, target: np.ndarray, dt: float) -> np.ndarray:
        return super().update(self._mix(target), dt)


def skill_title(r: SkillRun) -> str:
    return f"{r.skill}, {r.obstacle_height_m:g} m {OBSTACLE_NAME[r.skill]}: {verdict(r)}"


def segment_times(duration: float, fps: float) -> np.ndarray:
    """``(n,)`` frame times (s) of a segment: ``0, 1/fps, ...`` up to ``duration``."""
    n = int(math.floor(duration * fps + 1e-6)) + 1
    return np.arange(n) / fps


def render_skill(
    r: SkillRun,
    video: VideoWriter | None,
    *,
    width: int,
    height: int,
    fps: float,
    hold_frames: int,
    strip_tiles: int,
    distance: float,
) -> tuple[int, list[np.ndarray]]:
    """Render one skill's segment into ``video``; its frame count and strip tiles."""
    from terrain_runner.character.humanoid import HumanoidConfig
    from terrain_runner.world.build import build_scene
    from terrain_runner.world.course import get_course

    times = segment_times(r.duration, fps)
    idx = np.clip(np.round(times / r.dt).astype(int), 0, len(r.qpos) - 1)
    qpos = r.qpos[idx]
    keep = set(strip_indices(len(times), strip_tiles).tolist())
    title = skill_title(r)
    spec = build_scene(get_course(r.course), humanoid_cfg=HumanoidConfig())
    cam = FramingCamera(r.obstacle_edge, distance=distance, elevation=-12.0)
    tiles = []
    n = 0
    dt = 1.0 / fps
    with SceneRenderer(spec, width=width, height=height, camera=cam) as rend:
        v0 = (qpos[min(1, len(qpos) - 1), :3] - qpos[0, :3]) / dt
        rend.set_state(qpos[0])
        cam.reset(rend.target, velocity=v0)
        frame = None
        for i in range(len(times)):
            frame = rend.render(qpos[i], dt=dt)
            if i in keep:
                tiles.append(frame)
            if video is not None:
                video.append(label(frame, title))
            n += 1
        for _ in range(hold_frames):
            if video is not None:
                video.append(label(rend.render(qpos[-1], dt=dt), title))
            n += 1
    return n, tiles


def compose_rows(rows: list[list[np.ndarray]], titles: list[str], *, crop: float) -> np.ndarray:
    """One labelled strip row per skill, stacked (rows padded to one width)."""
    strips = [
        label(compose_strip(t, crop=crop), s, scale=1.2) for t, s in zip(rows, titles, strict=True)
    ]
    w = max(s.shape[1] for s in strips)
    gap = 4
    out = []
    for i, s in enumerate(strips):
        if s.shape[1] < w:
            s = np.concatenate([s, np.full((s.shape[0], w - s.shape[1], 3), 255, np.uint8)], 1)
        out.append(s)
        if i < len(strips) - 1:
            out.append(np.full((gap, w, 3), 255, np.uint8))
    return np.concatenate(out, 0)


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--video", metavar="OUT.mp4", help="write the mp4 here")
    p.add_argument(
        "--strip", metavar="OUT.png", help="film strip, a row per skill (default: VIDEO with .png)"
    )
    p.add_argument("--json", metavar="OUT.json", help="write the report (each skill's result)")
    p.add_argument(
        "--skills",
        nargs="+",
        default=list(DEMO_SKILLS),
        metavar="SKILL",
        help=f"skill names or folders to show, in order (default: {' '.join(DEMO_SKILLS)})",
    )
    p.add_argument("--fps", type=positive, default=30.0, help="video frame rate (default 30)")
    p.add_argument("--width", type=even_size, default=640, help="frame width (default 640)")
    p.add_argument("--height", type=even_size, default=360, help="frame height (default 360)")
    p.add_argument(
        "--hold",
        type=non_negative,
        default=0.5,
        metavar="S",
        help="hold each skill's last pose this long (s, default 0.5)",
    )
    p.add_argument(
        "--distance",
        type=positive,
        default=5.0,
        metavar="M",
        help="camera distance (m, default 5)",
    )


def _skill_folder(name: str) -> Path:
    from terrain_runner.tracking import artifact

    if os.path.isdir(name):
        return Path(name)
    folder = artifact.skill_dir(name)
    if not folder.is_dir():
        raise InputError(name, f"no skill folder {folder}")
    return folder


def _outputs(args: argparse.Namespace) -> str | None:
    return prepare_outputs("demo", args.video, args.strip, args.json)


def run(args: argparse.Namespace) -> int:
    strip_path = _outputs(args)
    folders = [_skill_folder(s) for s in args.skills]
    t0 = time.perf_counter()
    runs = []
    for folder in folders:
        r = simulate_skill(folder)
        runs.append(r)
        print(
            f"{r.skill} ({r.obstacle_height_m:g} m {OBSTACLE_NAME[r.skill]}, course {r.course}): "
            f"{verdict(r)} ({r.duration:.2f} s simulated)",
            file=sys.stderr,
        )
    sim_wall = time.perf_counter() - t0

    hold_frames = int(round(args.hold * args.fps))
    segments = []
    rows = []
    t1 = time.perf_counter()
    first = 0
    if args.video:
        with VideoWriter(args.video, fps=args.fps) as video:
            for r in runs:
                n, tiles = render_skill(
                    r,
                    video,
                    width=args.width,
                    height=args.height,
                    fps=args.fps,
                    hold_frames=hold_frames,
                    strip_tiles=STRIP_TILES,
                    distance=args.distance,
                )
                segments.append((first, n))
                rows.append(tiles)
                first += n
            total = video.n_frames
        if total != first:  # the writer's own count is the truth
            raise RuntimeError(f"wrote {total} frames, counted {first}")
        write_png(strip_path, compose_rows(rows, [skill_title(r) for r in runs], crop=0.85))
        print(
            f"wrote {args.video} ({total} frames, {total / args.fps:.2f} s at {args.fps:g} fps, "
            f"{args.width}x{args.height}) and {strip_path} "
            f"({time.perf_counter() - t1:.1f} s to render)",
            file=sys.stderr,
        )
    else:
        for r in runs:
            n = len(segment_times(r.duration, args.fps)) + hold_frames
            segments.append((first, n))
            first += n
        total = first

    if args.json:
        report = {
            "demo": "clearing skills under their learned feedback, from the exact reference start",
            "controller": "each skill's committed controller (its law feedback.npz, under "
            "its recipe's foresight), as `terrain-runner play skills/SKILL --feedback`",
            "skills": [
                {
                    "skill": r.skill,
                    "folder": str(r.folder),
                    "course": r.course,
                    "obstacle": OBSTACLE_NAME[r.skill],
                    "obstacle_height_m": r.obstacle_height_m,
                    "simulated_s": r.duration,
                    "success": r.success,
                    "fell": r.fell_at_s is not None,
                    "fell_at_s": r.fell_at_s,
                    "task_check": r.task_check,
                    "controller": r.controller,
                    "result": verdict(r),
                    "first_frame": f0,
                    "frames": n,
                    "hold_frames": hold_frames,
                }
                for r, (f0, n) in zip(runs, segments, strict=True)
            ],
            "succeeded": sum(r.success for r in runs),
            "fps": args.fps,
            "frames": total,
            "video_s": total / args.fps,
            "width": args.width,
            "height": args.height,
            "video": args.video,
            "strip": strip_path if args.video else None,
            "simulation_wall_s": sim_wall,
            "wall_s": time.perf_counter() - t0,
        }
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
