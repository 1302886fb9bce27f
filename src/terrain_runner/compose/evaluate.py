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


def robustness_start(skill: str, height: float, d: float, skills_dir: str, threads: int = 1):
    """One start of the §7 test (a task of :func:`robustness`): the runner from x = 0 to
    ``skill``'s obstacle of ``height`` at x = ``d``; its row of the report."""
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import single_obstacle_course

    cfg = RunnerConfig(skills_dir=Path(skills_dir), threads=threads)
    rep = CourseRunner(single_obstacle_course(skill, height, x=float(d)), cfg).cross().report
    o = rep.obstacles[0].to_dict()
    return {
        "start_distance_m": round(float(d), 4), "success": rep.obstacles[0].success,
        "reason": rep.obstacles[0].reason,
        "planned_takeoff_distance": o["planned_takeoff_distance"],
        "actual_takeoff_distance": o["actual_takeoff_distance"],
        "planned_takeoff_speed": o["planned_takeoff_speed"],
        "actual_takeoff_speed": o["actual_takeoff_speed"],
        "realtime_factor": rep.realtime_factor,
        "fall": rep.to_dict()["fall"],
    }  # fmt: skip


def robustness(
    skill: str, step: float, skills_dir: Path, *, height: float | None = None, engine=None,
    progress: bool = False,
) -> dict:  # fmt: skip
    """The §7 robustness test of one clearing skill's composition (module docstring), at
    ``height`` (m; None: the skill's default, the height of its own clip); each start a
    task on ``engine`` (:mod:`terrain_runner.parallel`; default: this process)."""
    from terrain_runner.parallel import SERIAL, map_tasks

    engine = engine or SERIAL
    skills_dir = Path(skills_dir).resolve()
    h = _h0(skills_dir / skill) if height is None else float(height)
    t0, c0 = time.perf_counter(), time.process_time()
    ds = start_distances(step)
    tasks = [
        {"skill": skill, "height": h, "d": float(d), "skills_dir": str(skills_dir)} for d in ds
    ]
    res = map_tasks(
        "terrain_runner.compose.evaluate:robustness_start", tasks, engine=engine,
        desc=f"compose {skill}", label=lambda i, t: f"{i} (d = {t['d']:g} m)", progress=progress,
        cost=lambda t: t["d"],  # a start runs d metres before its obstacle
    )  # fmt: skip
    rows = res.results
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
        "core_seconds": time.process_time() - c0
        + (res.core_seconds if res.engine["engine"] != "in-process" else 0.0),
        "wall_seconds": time.perf_counter() - t0,
        "parallel": res.engine,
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


def course_task(course: dict, skills_dir: str, threads: int = 1) -> dict:
    """One random course crossed (a task of :func:`random_courses`): its row."""
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import Course

    c = Course.from_dict(course)
    rep = CourseRunner(c, RunnerConfig(skills_dir=Path(skills_dir), threads=threads)).cross()
    rep = rep.report
    first_fail = next((o for o in rep.obstacles if not o.success), None)
    return {
        "course": course, "completed": rep.completed,
        "failed_at": None if first_fail is None else first_fail.to_dict(),
        "realtime_factor": rep.realtime_factor,
    }  # fmt: skip


def random_courses(
    count: int, seed: int, skills_dir: Path, *, engine=None, progress: bool = False
) -> dict:
    """N random courses, drawn here in order from ``seed``; each crossed as a task."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.world.course import random_course

    skills_dir = Path(skills_dir).resolve()
    ranges = held_ranges(skills_dir)
    rng = np.random.default_rng(seed)
    t0, c0 = time.perf_counter(), time.process_time()
    courses = [random_course(rng, ranges, name=f"random-{seed}-{k}") for k in range(count)]
    tasks = [{"course": c.to_dict(), "skills_dir": str(skills_dir)} for c in courses]
    res = map_tasks(
        "terrain_runner.compose.evaluate:course_task", tasks, engine=engine or SERIAL,
        desc="courses", label=lambda i, t: f"{i} ({t['course']['name']})", progress=progress,
        cost=lambda t: t["course"].get("length") or 0.0,
    )  # fmt: skip
    rows = res.results
    fails = Counter(r["failed_at"]["type"] for r in rows if r["failed_at"] is not None)
    return {
        "count": count,
        "seed": seed,
        "height_ranges_m": {k: list(v) for k, v in ranges.items()},
        "completed": int(sum(r["completed"] for r in rows)),
        "completion_rate": float(np.mean([r["completed"] for r in rows])) if rows else None,
        "failures_by_obstacle_type": dict(fails),
        "core_seconds": time.process_time() - c0
        + (res.core_seconds if res.engine["engine"] != "in-process" else 0.0),
        "wall_seconds": time.perf_counter() - t0,
        "parallel": res.engine,
        "courses": rows,
    }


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
    from terrain_runner.parallel import Engine

    out = robustness(
        skill, args.step, folder.parent, height=args.height, engine=Engine.from_args(args),
        progress=not getattr(args, "quiet", False),
    )  # fmt: skip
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
    from terrain_runner.parallel import Engine

    skills_dir = Path(args.skills_dir)
    out = random_courses(
        args.count, args.seed, skills_dir, engine=Engine.from_args(args),
        progress=not getattr(args, "quiet", False),
    )  # fmt: skip
    print(
        f"{out['completed']}/{out['count']} random courses completed (seed {args.seed}): "
        f"completion_rate {out['completion_rate']:.3f}; first failures by obstacle type "
        f"{out['failures_by_obstacle_type']}",
        file=sys.stderr,
    )
    _write(args, out)
    return 0
