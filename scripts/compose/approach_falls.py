"""How often the run falls before it reaches the take-off, against runner settings:
SKILL's obstacle at its clip height at d = 30, 40, ... 100 m, for each setting given
as NAME=VALUE of RunnerConfig (w_speed, max_turn_deg, lookahead_m), or "default".

    python scripts/compose/approach_falls.py SKILL default w_speed=10 max_turn_deg=1
"""

import sys

import numpy as np

from terrain_runner.compose.runner import CourseRunner, RunnerConfig
from terrain_runner.world.course import single_obstacle_course

skill = sys.argv[1]
h = {"jump": 0.31, "vault": 0.7, "drop-roll": 0.9}[skill]
for spec in sys.argv[2:]:
    kw = {} if spec == "default" else {spec.split("=")[0]: float(spec.split("=")[1])}
    reached, dv = 0, []
    ds = np.arange(30.0, 101.0, 10.0)
    for d in ds:
        rep = CourseRunner(single_obstacle_course(skill, h, x=float(d)), RunnerConfig(**kw))
        rep = rep.cross().report
        reached += rep.obstacles[0].actual_takeoff_distance is not None
        v = [s["speed_mps"] for s in rep.steps if s["phase"] in ("run", "transIn")]
        dv.append(np.abs(np.diff(v)).max() if len(v) > 1 else 0.0)
    print(
        f"{skill}, {spec}: reached the take-off {reached}/{len(ds)}, largest speed change "
        f"a step {np.median(dv):.2f} m/s (median over runs)",
        flush=True,
    )
