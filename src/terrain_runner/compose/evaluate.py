"""Composition measured (paper §7): the robustness test and random courses.

- ``terrain-runner evaluate SKILL --stage compose [--step D] [--height H]``: the skill's
  obstacle at its default height (that of its clip) at x = d, the runner starting at x = 0, for every d in [30, 100] m
  every D (0.1 m: 701 starts). ``success_rate``: the fraction of starts whose obstacle
  is cleared and the run regained (the obstacle report's ``success``).
- ``terrain-runner evaluate SKILL --stage placement [--step D]``: the planner's
  take-off placement on flat ground (§6). The obstacle stands 8, 15 and 30 m ahead,
  each moved by 0, D, 2D ... over one run cycle, so that every gait phase at the plan
  is seen. Reported per approach length: the median and 95th percentile of
  |actual − planned take-off distance|, over the starts that reach the take-off.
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


def _median(xs) -> float | None:
    """The median of the values that are not None; None where there are none."""
    v = [float(x) for x in xs if x is not None]
    return float(np.median(v)) if v else None


def start_distances(step: float, lo: float = START_RANGE[0], hi: float = START_RANGE[1]):
    """d = lo, lo + step, ... up to hi (inclusive within round-off)."""
    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


def robustness_start(
    skill: str, height: float, d: float, skills_dir: str, threads: int = 1, escalate=True
):
    """One start of the §7 test (a task of :func:`robustness`): the runner from x = 0 to
    ``skill``'s obstacle of ``height`` at x = ``d``; its row of the report. ``escalate``:
    :attr:`RunnerConfig.escalate`."""
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import single_obstacle_course

    cfg = RunnerConfig(skills_dir=Path(skills_dir), threads=threads, escalate=escalate)
    rep = CourseRunner(single_obstacle_course(skill, height, x=float(d)), cfg).cross().report
    o = rep.obstacles[0].to_dict()
    return {
        "start_distance_m": round(float(d), 4), "success": rep.obstacles[0].success,
        "reason": rep.obstacles[0].reason,
        "planned_takeoff_distance": o["planned_takeoff_distance"],
        "actual_takeoff_distance": o["actual_takeoff_distance"],
        "planned_takeoff_speed": o["planned_takeoff_speed"],
        "actual_takeoff_speed": o["actual_takeoff_speed"],
        "handover_in_sigma": o["handover_in_sigma"],
        "handover_out_sigma": o["handover_out_sigma"],
        "escalated": o["escalated"],
        "realtime_factor": rep.realtime_factor,
        "fall": rep.to_dict()["fall"],
    }  # fmt: skip


def robustness(
    skill: str, step: float, skills_dir: Path, *, height: float | None = None, engine=None,
    progress: bool = False, escalate: bool = True,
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
        {"skill": skill, "height": h, "d": float(d), "skills_dir": str(skills_dir),
         "escalate": escalate}
        for d in ds
    ]  # fmt: skip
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
        "sampling": "escalated" if escalate else "recipe",
        "height_m": h,
        "start_range_m": list(START_RANGE),
        "step_m": step,
        "starts": len(rows),
        "successes": int(sum(ok)),
        "success_rate": float(np.mean(ok)),
        "paper_success_rate": {"jump": 0.87, "vault": 0.90, "drop-roll": 0.83}[skill],
        "failures": dict(Counter(r["reason"] for r in rows if not r["success"])),
        # the gap at each seam (σ), median over the starts that reached it
        "handover_in_sigma": _median(r["handover_in_sigma"] for r in rows),
        "handover_out_sigma": _median(r["handover_out_sigma"] for r in rows),
        "median_realtime_factor": float(np.median([r["realtime_factor"] for r in rows])),
        "core_seconds": time.process_time() - c0
        + (res.core_seconds if res.engine["engine"] != "in-process" else 0.0),
        "wall_seconds": time.perf_counter() - t0,
        "parallel": res.engine,
        "runs": rows,
    }


#: The placement test's approach lengths (m): the obstacle this far from the start.
PLACEMENT_APPROACHES = (8.0, 15.0, 30.0)


def placement(
    skill: str, step: float, skills_dir: Path, *, height: float | None = None, engine=None,
    span: float = 3.0, progress: bool = False, escalate: bool = True,
) -> dict:  # fmt: skip
    """How far the runner misses a planned take-off spot (module docstring): for each of
    :data:`PLACEMENT_APPROACHES` A, the obstacle at A, A + step, ... below A + span (3 m:
    about one run cycle, two steps), each start a :func:`robustness_start`."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.plan.speed import StepLengthModel

    skills_dir = Path(skills_dir).resolve()
    h = _h0(skills_dir / skill) if height is None else float(height)
    offsets = start_distances(step, 0.0, span)
    offsets = offsets[offsets < span - 1e-9]
    t0, c0 = time.perf_counter(), time.process_time()
    tasks = [
        {"skill": skill, "height": h, "d": float(a + o), "skills_dir": str(skills_dir),
         "escalate": escalate}
        for a in PLACEMENT_APPROACHES
        for o in offsets
    ]
    res = map_tasks(
        "terrain_runner.compose.evaluate:robustness_start", tasks, engine=engine or SERIAL,
        desc=f"placement {skill}", label=lambda i, t: f"{i} (d = {t['d']:g} m)",
        progress=progress, cost=lambda t: t["d"],
    )  # fmt: skip
    rows = res.results
    by = {}
    for a in PLACEMENT_APPROACHES:
        mine = [r for r, t in zip(rows, tasks, strict=True) if a <= t["d"] < a + span]
        err = np.array([
            r["actual_takeoff_distance"] - r["planned_takeoff_distance"]
            for r in mine if r["actual_takeoff_distance"] is not None
        ])  # fmt: skip
        by[f"{a:g}"] = {
            "starts": len(mine),
            "reached_takeoff": int(len(err)),
            "median_abs_error_m": float(np.median(np.abs(err))) if len(err) else None,
            "p95_abs_error_m": float(np.percentile(np.abs(err), 95)) if len(err) else None,
            "mean_error_m": float(err.mean()) if len(err) else None,
        }
    model = StepLengthModel.from_skill(skills_dir / "run")
    return {
        "skill": skill,
        "stage": "placement",
        "height_m": h,
        "approaches_m": list(PLACEMENT_APPROACHES),
        "step_m": step,
        "span_m": float(span),
        "step_length_model": {"a": float(model.a), "b": float(model.b)},
        "by_approach": by,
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


def course_task(course: dict, skills_dir: str, threads: int = 1, escalate=True) -> dict:
    """One random course crossed (a task of :func:`random_courses`): its row."""
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import Course

    c = Course.from_dict(course)
    cfg = RunnerConfig(skills_dir=Path(skills_dir), threads=threads, escalate=escalate)
    rep = CourseRunner(c, cfg).cross()
    rep = rep.report
    first_fail = next((o for o in rep.obstacles if not o.success), None)
    return {
        "course": course, "completed": rep.completed,
        "failed_at": None if first_fail is None else first_fail.to_dict(),
        "realtime_factor": rep.realtime_factor,
    }  # fmt: skip


def random_courses(
    count: int, seed: int, skills_dir: Path, *, engine=None, progress: bool = False,
    escalate: bool = True,
) -> dict:  # fmt: skip
    """N random courses, drawn here in order from ``seed``; each crossed as a task."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.world.course import random_course

    skills_dir = Path(skills_dir).resolve()
    ranges = held_ranges(skills_dir)
    rng = np.random.default_rng(seed)
    t0, c0 = time.perf_counter(), time.process_time()
    courses = [random_course(rng, ranges, name=f"random-{seed}-{k}") for k in range(count)]
    tasks = [
        {"course": c.to_dict(), "skills_dir": str(skills_dir), "escalate": escalate}
        for c in courses
    ]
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


def _clearing_folder(args, stage: str) -> Path:
    from terrain_runner.feedback.setup import skill_folder

    folder = skill_folder(args.skill)
    if not (folder / "skill.json").is_file():
        raise InputError(folder, "no skill folder here (expected skill.json)")
    if folder.name not in CLEARING_SKILLS:
        raise InputError(
            folder, f"--stage {stage} measures a clearing skill ({', '.join(CLEARING_SKILLS)})"
        )
    if args.step is not None and not args.step > 0:
        raise InputError("--step", f"expected a positive distance in m, got {args.step}")
    return folder


def escalate_of(args: argparse.Namespace) -> bool:
    """``--sampling``: escalated (the runner's default) or recipe (:attr:`RunnerConfig.escalate`)."""
    return getattr(args, "sampling", "escalated") != "recipe"


def run_placement(args: argparse.Namespace) -> int:
    """``evaluate SKILL --stage placement``: the take-off placement table."""
    from terrain_runner.parallel import Engine

    folder = _clearing_folder(args, "placement")
    step = 0.5 if args.step is None else args.step
    out = placement(
        folder.name, step, folder.parent, height=args.height, engine=Engine.from_args(args),
        progress=not getattr(args, "quiet", False), escalate=escalate_of(args),
    )  # fmt: skip
    m = out["step_length_model"]
    print(
        f"{folder.name} take-off placement, l(v) = {m['a']:.3f} v + {m['b']:.3f} m, "
        f"{len(out['runs'])} starts:",
        file=sys.stderr,
    )
    for a, r in out["by_approach"].items():
        med, p95 = r["median_abs_error_m"], r["p95_abs_error_m"]
        txt = "none reached it" if med is None else f"median {med:.2f} m, p95 {p95:.2f} m"
        print(
            f"  {a:>3s} m approach: {r['reached_takeoff']}/{r['starts']} reached the take-off; "
            f"|actual - planned| {txt}",
            file=sys.stderr,
        )
    _write(args, out)
    return 0


def run_compose(args: argparse.Namespace) -> int:
    """``evaluate SKILL --stage compose``."""
    from terrain_runner.parallel import Engine

    folder = _clearing_folder(args, "compose")
    skill = folder.name
    step = 0.1 if args.step is None else args.step

    out = robustness(
        skill, step, folder.parent, height=args.height, engine=Engine.from_args(args),
        progress=not getattr(args, "quiet", False), escalate=escalate_of(args),
    )  # fmt: skip
    print(
        f"{skill} composed ({out['height_m']:g} m), {out['starts']} starts d in [30, 100] m every {step:g} m: "
        f"success_rate {out['success_rate']:.3f} (paper {out['paper_success_rate']}); "
        f"failures {out['failures']}",
        file=sys.stderr,
    )
    hi, ho = out["handover_in_sigma"], out["handover_out_sigma"]
    print(
        "  the gap at the seams (median σ): run → clear "
        + ("not reached" if hi is None else f"{hi:.1f}")
        + ", clear → run "
        + ("not reached" if ho is None else f"{ho:.1f}"),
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
        progress=not getattr(args, "quiet", False), escalate=escalate_of(args),
    )  # fmt: skip
    print(
        f"{out['completed']}/{out['count']} random courses completed (seed {args.seed}): "
        f"completion_rate {out['completion_rate']:.3f}; first failures by obstacle type "
        f"{out['failures_by_obstacle_type']}",
        file=sys.stderr,
    )
    _write(args, out)
    return 0
