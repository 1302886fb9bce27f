"""Take-off placement and §7 success under variants of the speed planner (Eq. 15):
the weight of a speed change w_i (RunnerConfig.w_speed, w_u = 1) and the number of
final steps held at the entry speed (RunnerConfig.hold_steps).

    python scripts/compose/planner_sweep.py SKILLS_DIR SKILL D0 D1 STEP W:HOLD [W:HOLD ...]
        [--workers N] [--json F]

For each variant, the obstacle of SKILL at its clip height is placed at D0, D0 + STEP,
... < D1 from the start, and the crossing run as the §7 test runs it. Prints per variant
the take-off error (actual − planned distance to the obstacle) and the successes.
"""

import argparse
import json
import multiprocessing as mp
from pathlib import Path

import numpy as np


def one(task):
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.world.course import single_obstacle_course

    cfg = RunnerConfig(skills_dir=Path(task["dir"]), w_speed=task["w"], hold_steps=task["hold"])
    course = single_obstacle_course(task["skill"], task["h"], x=task["d"])
    o = CourseRunner(course, cfg).cross().report.obstacles[0]
    err = None
    if o.actual_takeoff_distance is not None:
        err = o.actual_takeoff_distance - o.planned_takeoff_distance
    return {
        **task,
        "success": bool(o.success),
        "reason": o.reason,
        "error_m": err,
        "takeoff_speed": o.actual_takeoff_speed,
        "handover_in_sigma": o.handover_in_sigma,
    }


def main():
    from terrain_runner.compose.evaluate import _h0

    ap = argparse.ArgumentParser()
    ap.add_argument("skills_dir")
    ap.add_argument("skill")
    ap.add_argument("d0", type=float)
    ap.add_argument("d1", type=float)
    ap.add_argument("step", type=float)
    ap.add_argument("variants", nargs="+", help="W:HOLD")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args()
    h = _h0(Path(a.skills_dir) / a.skill)
    tasks = [
        {"dir": str(Path(a.skills_dir).resolve()), "skill": a.skill, "h": h, "d": float(d),
         "w": float(v.split(":")[0]), "hold": int(v.split(":")[1])}
        for v in a.variants for d in np.arange(a.d0, a.d1 - 1e-9, a.step)
    ]  # fmt: skip
    with mp.get_context("spawn").Pool(a.workers) as pool:
        rows = pool.map(one, tasks, chunksize=1)
    summary = []
    for v in a.variants:
        w, hold = float(v.split(":")[0]), int(v.split(":")[1])
        mine = [r for r in rows if r["w"] == w and r["hold"] == hold]
        e = np.array([r["error_m"] for r in mine if r["error_m"] is not None])
        s = {
            "w_speed": w, "hold_steps": hold, "starts": len(mine),
            "successes": sum(r["success"] for r in mine),
            "median_abs_error_m": float(np.median(np.abs(e))) if len(e) else None,
            "p95_abs_error_m": float(np.percentile(np.abs(e), 95)) if len(e) else None,
            "mean_error_m": float(e.mean()) if len(e) else None,
        }  # fmt: skip
        summary.append(s)
        print(json.dumps(s))
    if a.json:
        Path(a.json).write_text(json.dumps({"summary": summary, "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
