"""The ceiling for turning at speed: a run family's interpolated member at θ under its
own foresight and under stronger sampling, on the grid's starts.

    python scripts/parameterize/turn_ceiling.py FOLDER PHI V [SAMPLES,SIGMA,LOOKAHEAD ...]

FOLDER is a run skill folder with a family (``family.npz``). At θ = (PHI°, V m/s) the
member the grid measures (Eq. 7 over the mirrored centres) runs from the grid's 20
noisy starts (seed 0) for 10 cycles, first under the family's foresight, then under
each given foresight (default 32,0.2,3: 32 samples, σ 0.2 rad, 3 fragments ahead).
Prints the share of runs that stay up, their mean speed and turn per step, and the
core-seconds each took. Writes nothing.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.model import family_model, plane_rbf
from terrain_runner.parameterize.run_evaluate import CYCLES
from terrain_runner.parameterize.train import load_family

folder, phi, v = Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
configs = [tuple(a.split(",")) for a in sys.argv[4:]] or [("32", "0.2", "3")]
fam = load_family(folder, nthread=1)
thetas, Z, _ = family_model(folder, fam.dim)
predict = plane_rbf(thetas, Z, (fam.cfg.grid[1], fam.cfg.grid[0]))
theta = (phi, v)
z = fam.clip(predict(np.array(theta))[0], theta)
starts = fam.noisy_starts(20, np.random.default_rng([0, 7]))
runs = [("the family's", fam.foresight)] + [
    (f"{n} samples, σ {s}, {la} ahead",
     dataclasses.replace(fam.foresight, samples=int(n), sigma=float(s), lookahead=int(la)))
    for n, s, la in configs
]  # fmt: skip
for name, fs in runs:
    t0 = time.process_time()
    st, m = fam.run(theta, z, starts, CYCLES, foresight=fs)
    ok = m["survived"]
    moved = (
        f"speed {np.mean(m['speed'][ok]):.2f} m/s, turn {np.mean(m['turn'][ok]):.2f}°/step"
        if ok.any()
        else "none stayed up"
    )
    print(
        f"θ = ({phi:g}°, {v:g} m/s), foresight {name}: {ok.mean():.0%} of {len(ok)} up "
        f"{CYCLES} cycles; {moved}; {time.process_time() - t0:.0f} core-s",
        flush=True,
    )
