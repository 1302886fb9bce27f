"""Matching the run's phase to a clearing end by simulation instead of by the deviation
norm: for each clearing end (16 starts of seed 1000, those passing the task check), every
run phase is tried for half a cycle and the best kept
both matches then run 3 cycles.

    python scripts/compose/transout_match.py SKILL
"""

import sys

import numpy as np

from terrain_runner.compose.transition import TransOut, TransOutConfig
from terrain_runner.feedback.distill import deviations

skill = sys.argv[1]
T = TransOut("skills", skill, TransOutConfig(starts=16, seed=1000))
run, K = T.run, T.run.K
theta, z = T.step_z(T.v_end)
print("ends", len(T.ends), "v_end", T.v_end)
held_dev, held_sim = [], []
for s, kdev in zip(T.ends, T.match, strict=True):
    # simulate each phase k with the foresight controller for half a cycle, keep the best
    best, bestc = None, np.inf
    for k in range(K):
        ctl = run.controller(theta, z)
        ctl.loop.level = T.landing
        st = ctl.run(s[None], K // 2, start_fragment=k)
        if st.survived[0]:
            c = np.linalg.norm(deviations(ctl.loop, st.boundary_states[:, -1], k + K // 2))
            if c < bestc:
                best, bestc = k, c
    out = []
    for k in (kdev, best):
        if k is None:
            out.append(False)
            continue
        ctl = run.controller(theta, z)
        ctl.loop.level = T.landing
        st = ctl.run(s[None], 3 * K, start_fragment=k)
        out.append(bool(st.survived[0]))
    held_dev.append(out[0])
    held_sim.append(out[1])
    print("dev-match k", kdev, out[0], "| sim-match k", best, out[1], flush=True)
print(
    skill,
    "3 cycles held: deviation match",
    np.mean(held_dev),
    "simulation match",
    np.mean(held_sim),
)
