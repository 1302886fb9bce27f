from collections import Counter
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.train import load_setup, make_loop

skill, track, model, ref, setup = load_setup(Path("skills/run"))
loop = make_loop(skill, model, ref, setup)
n = 100
st = _noisy_starts(model, ref, n, np.random.default_rng(0), 1.0)
st = np.vstack([ref.start_state[None], st])
ep = loop.simulate(st, 3 * ref.K, record_steps=True)
con = ep.steps["contacts"]
root = ep.steps["root"]
cnt = Counter()
for i in range(len(st)):
    f = ep.fall_step[i]
    if f < 0:
        cnt["survived"] += 1
        continue
    bodies = [
        skeleton.BODY_NAMES[b]
        for b in np.flatnonzero(con[i, f])
        if skeleton.BODY_NAMES[b] not in skeleton.FOOT_BODIES
    ]
    low = root[i, f, 2] < 0.5
    cnt[(tuple(bodies), bool(low))] += 1
    if i < 6:
        print(i, f / 400, bodies, root[i, f], "root z min before", np.nanmin(root[i, :f, 2]))
print(cnt.most_common())
print("FOOT_BODIES", skeleton.FOOT_BODIES)
