"""How far the runner's take-offs land from the planned spot: the jump at its clip height
placed at d = 30, 40, ... 100 m, with and without the planner's running correction of
the step-length model (RunnerConfig.step_memory).

    python scripts/compose/takeoff_error.py [SKILL]
"""

import sys

import numpy as np

from terrain_runner.compose.runner import CourseRunner, RunnerConfig
from terrain_runner.world.course import single_obstacle_course

skill = sys.argv[1] if len(sys.argv) > 1 else "jump"
h = {"jump": 0.31, "vault": 0.7, "drop-roll": 0.9}[skill]
for memory in (0, 6):
    err = []
    for d in np.arange(30.0, 101.0, 10.0):
        rep = (
            CourseRunner(
                single_obstacle_course(skill, h, x=float(d)), RunnerConfig(step_memory=memory)
            )
            .cross()
            .report
        )
        o = rep.obstacles[0]
        if o.actual_takeoff_distance is not None:
            err.append(o.actual_takeoff_distance - o.planned_takeoff_distance)
    e = np.array(err)
    print(
        f"{skill}, step_memory {memory}: {len(e)} of 8 reached the take-off; actual - planned "
        f"mean {e.mean():+.2f} m, median |error| {np.median(np.abs(e)):.2f} m, max {np.abs(e).max():.2f} m"
    )
