"""Selected points of the run family's grid, measured exactly as the grid measures
them (20 noisy starts × 10 cycles under the family's foresight, seed 0), in parallel.

    python scripts/parameterize/grid_points.py [--workers N] FOLDER -- PHI,V [PHI,V ...]

Prints, per point, the % of runs up and whether it holds; used to check one change
(the member laws' fade past their centres) on the rows it moves without a 20-minute grid.
"""

import argparse

from terrain_runner.parallel import Engine, map_tasks

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("folder")
    p.add_argument("points", nargs="+")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    tasks = [
        {"folder": a.folder, "theta": [float(x) for x in pt.split(",")], "trials": 20,
         "cycles": 10, "seed": 0}
        for pt in a.points
    ]  # fmt: skip
    eng = Engine(workers=a.workers)
    res = map_tasks("terrain_runner.workers:run_grid_point", tasks, engine=eng, desc="points")
    for t, r in zip(tasks, res.results, strict=True):
        print(
            f"ϕ {t['theta'][0]:+g}°, v {t['theta'][1]:g}: {100 * r['success']:.0f} % up, "
            f"{'holds' if r['ok'] else 'does not hold'} (turn {r['turn_deg_per_step']}, speed {r['speed_mps']})"
        )
