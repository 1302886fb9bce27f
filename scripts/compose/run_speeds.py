"""Which straight-run speeds the run family holds for long approaches: its controller at
(0°, v) from 6 noisy starts for 15 cycles, for v from 2.5 to 3.5 m/s.

    python scripts/compose/run_speeds.py

Measured (seed 5): cycles survived of 15 (a member slowed by beta runs longer fragments,
so a full run shows as more than 15): 2.5 m/s 4 of 6 ran all; 2.75 and 3.25 m/s 6 of 6;
3.0 and 3.5 m/s 5 of 6. The runner's speed floor (compose.runner.MIN_RUN_SPEED) is 2.75.
"""

from pathlib import Path

import numpy as np

from terrain_runner.parameterize.model import family_model, plane_rbf
from terrain_runner.parameterize.train import load_family

run = load_family(Path("skills/run"), nthread=1)
th, Z, _ = family_model(Path("skills/run"), run.dim)
m = plane_rbf(th, Z, (run.cfg.grid[1], run.cfg.grid[0]))
starts = run.noisy_starts(6, np.random.default_rng(5))
for v in (2.5, 2.75, 3.0, 3.25, 3.5):
    z = run.clip(m(np.array((0.0, v)))[0], (0.0, v))
    st, meas = run.run((0.0, v), z, starts, 15)
    print(
        f"v {v}: cycles survived {np.round(st.survival_steps() / (run.K * run.ref.F), 1)}, speed {np.nanmean(meas['speed']):.2f}",
        flush=True,
    )
