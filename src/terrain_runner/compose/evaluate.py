"""Composition measured (paper §7): the robustness test and random courses.

- ``terrain-runner evaluate SKILL --stage compose [--step D] [--height H]``: the skill's
  obstacle at its default height (that of its clip) at x = d, the runner starting at x = 0, for every d in [30, 100] m
  every D (0.1 m: 701 starts). ``success_rate``: the fraction of starts whose obstacle
  is cleared and the run regained (the obstacle report's ``success``).
- ``terrain-runner evaluate courses --count N --seed S``: N random courses
  (:func:`~terrain_runner.world.course.random_course`) with each skill's heights drawn
  from what its family holds; ``completion_rate`` and the failures by obstacle type.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError

#: The robustness test's start distances (m), §7.
START_RANGE = (30.0, 100.0)
CLEARING_SKILLS = ("jump", "vault", "drop-roll")


def start_distances(step: float, lo: float = START_RANGE[0], hi: float = START_RANGE[1]):
    """d = lo, lo + step, ... up to hi (inclusive within round-off)."""
    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


def robustness(
    skill: str, step: float, skills_dir: Path, *, height: float | None = None, progress=None
) -> dict:
    """The §7 robustness test of one clearing skill's composition (module docstring), at
    ``height`` (m; None: the skill's default, the height of its own clip)."""
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import single_obstacle_course

    h = _h0(Path(skills_dir) / skill) if height is None else float(height)
    cfg = RunnerConfig(skills_dir=skills_dir)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = []
    ds = start_distances(step)
    for k, d in enumerate(ds):
        rep = CourseRunner(single_obstacle_course(skill, h, x=float(d)), cfg).cross().report
        o = rep.obstacles[0]
        rows.append({
            "start_distance_m": round(float(d), 4), "success": o.success, "reason": o.reason,
            "planned_takeoff_distance": o.to_dict()["planned_takeoff_distance"],
            "actual_takeoff_distance": o.to_dict()["actual_takeoff_distance"],
            "planned_takeoff_speed": o.to_dict()["planned_takeoff_speed"],
            "actual_takeoff_speed": o.to_dict()["actual_takeoff_speed"],
            "realtime_factor": rep.realtime_factor,
            "fall": rep.to_dict()["fall"],
        })  # fmt: skip
        if progress is not None:
            progress(k + 1, len(ds))
    ok = [r["success"] for r in rows]
    return {
        "skill": skill,
        "stage": "compose",
        "height_m": h,
        "start_range_m": list(START_RANGE),
        "step_m": step,
        "starts": len(rows),
        "successes": int(sum(ok)),
        "success_rate": float(np.mean(ok)),
        "paper_success_rate": {"jump": 0.87, "vault": 0.90, "drop-roll": 0.83}[skill],
        "failures": dict(Counter(r["reason"] for r in rows if not r["success"])),
        "median_realtime_factor": float(np.median([r["realtime_factor"] for r in rows])),
        "core_seconds": time.process_time() - c0,
        "wall_seconds": time.perf_counter() - t0,
        "runs": rows,
    }


def held_ranges(skills_dir: Path) -> dict[str, tuple[float, float]]:
    """Each clearing skill's heights for random courses: what its family holds, else (it
    holds none, or it was not measured) its own clip's height alone."""
    from terrain_runner.compose.runner import ClearingSkill

    out = {}
    for s in CLEARING_SKILLS:
        held = ClearingSkill.read_held(Path(skills_dir) / s)
        out[s] = held if held else (_h0(Path(skills_dir) / s),) * 2
    return out


def _h0(folder: Path) -> float:
    from terrain_runner.tracking import artifact
    from terrain_runner.world.course import get_course

    course = artifact.read_skill_json(folder)["stages"]["track"]["config"]["course"]
    return float(get_course(course).obstacles[0].height)


def random_courses(count: int, seed: int, skills_dir: Path, progress=None) -> dict:
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import random_course

    ranges = held_ranges(skills_dir)
    rng = np.random.default_rng(seed)
    cfg = RunnerConfig(skills_dir=skills_dir)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = []
    fails: Counter = Counter()
    for k in range(count):
        course = random_course(rng, ranges, name=f"random-{seed}-{k}")
        rep = CourseRunner(course, cfg).cross().report
        first_fail = next((o for o in rep.obstacles if not o.success), None)
        if first_fail is not None:
            fails[first_fail.type] += 1
        rows.append({
            "course": course.to_dict(), "completed": rep.completed,
            "failed_at": None if first_fail is None else first_fail.to_dict(),
            "realtime_factor": rep.realtime_factor,
        })  # fmt: skip
        if progress is not None:
            progress(k + 1, count)
    return {
        "count": count,
        "seed": seed,
        "height_ranges_m": {k: list(v) for k, v in ranges.items()},
        "completed": int(sum(r["completed"] for r in rows)),
        "completion_rate": float(np.mean([r["completed"] for r in rows])) if rows else None,
        "failures_by_obstacle_type": dict(fails),
        "core_seconds": time.process_time() - c0,
        "wall_seconds": time.perf_counter() - t0,
        "courses": rows,
    }


def _bar(args, total, desc):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, disable=getattr(args, "quiet", False))


def _write(args, out: dict) -> None:
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2, allow_nan=False)
            f.write("\n")
        print(f"wrote {args.json}", file=sys.stderr)


def run_compose(args: argparse.Namespace) -> int:
    """``evaluate SKILL --stage compose``."""
    from terrain_runner.feedback.setup import skill_folder

    folder = skill_folder(args.skill)
    if not (folder / "skill.json").is_file():
        raise InputError(folder, "no skill folder here (expected skill.json)")
    skill = folder.name
    if skill not in CLEARING_SKILLS:
        raise InputError(
            folder, f"--stage compose measures a clearing skill ({', '.join(CLEARING_SKILLS)})"
        )
    if not args.step > 0:
        raise InputError("--step", f"expected a positive distance in m, got {args.step}")
    n = len(start_distances(args.step))
    bar = _bar(args, n, f"compose {skill}")
    out = robustness(
        skill, args.step, folder.parent, height=args.height, progress=lambda k, _n: bar.update(1)
    )
    bar.close()
    print(
        f"{skill} composed ({out['height_m']:g} m), {out['starts']} starts d in [30, 100] m every {args.step:g} m: "
        f"success_rate {out['success_rate']:.3f} (paper {out['paper_success_rate']}); "
        f"failures {out['failures']}",
        file=sys.stderr,
    )
    _write(args, out)
    return 0


def run_courses(args: argparse.Namespace) -> int:
    """``evaluate courses --count N --seed S``."""
    if args.count < 1:
        raise InputError("--count", f"expected at least 1 course, got {args.count}")
    skills_dir = Path(args.skills_dir)
    bar = _bar(args, args.count, "courses")
    out = random_courses(args.count, args.seed, skills_dir, progress=lambda k, _n: bar.update(1))
    bar.close()
    print(
        f"{out['completed']}/{out['count']} random courses completed (seed {args.seed}): "
        f"completion_rate {out['completion_rate']:.3f}; first failures by obstacle type "
        f"{out['failures_by_obstacle_type']}",
        file=sys.stderr,
    )
    _write(args, out)
    return 0
