"""Two transOut offsets x compared on the clearing ends the runner meets: perturbed running
states through the skill's transIn (TransOutConfig.from_runs), a seed no search used.

    python scripts/compose/transout_compare.py SKILL A.npz [B.npz ...]

Each file is a transout.npz (its ``x``); x = 0, the direct switch, is always measured.
"""

import sys

import numpy as np

from terrain_runner.compose.transition import TransOut, TransOutConfig

skill = sys.argv[1]
T = TransOut("skills", skill, TransOutConfig(starts=32, seed=2000, from_runs=True))
print(f"{skill}: {len(T.ends)} clearing ends passed the task check of 32 running states")
for name in ["direct switch", *sys.argv[2:]]:
    x = np.zeros(T.dim)
    if name != "direct switch":
        with np.load(name, allow_pickle=False) as z:
            x = np.array(z["x"])
    c, held = T.evaluate(x)
    print(f"  {name}: held 2 cycles {held.sum()}/{len(held)}, mean cost {c.mean():.2f}")
