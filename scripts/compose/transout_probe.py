"""How often the run family takes over from a clearing skill's end (the ceiling of a
direct transOut switch, before any transOut controller).

    python scripts/compose/transout_probe.py SKILL [STARTS] [SEED] [CYCLES]

Each clearing skill's family member at its clip height runs from its own noisy starts
(its recipe's foresight) on its own course; from each end state that passes its task
check, the run family's controller at the clip's speed takes over from the run
reference's fragment whose state matches best (deviations norm), with heights counted
from the landing ground. Prints how many run CYCLES cycles, and the match distances.
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.distill import deviations
from terrain_runner.parameterize.model import family_model, plane_rbf, rbf_model
from terrain_runner.parameterize.train import load_family

skill = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 8
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0
cycles = int(sys.argv[4]) if len(sys.argv) > 4 else 3

fam = load_family(Path("skills") / skill, nthread=1)
t, Zs, _ = family_model(Path("skills") / skill, fam.dim)
h = fam.h0
z = fam.clip(rbf_model(t, Zs, fam.cfg.step)(h)[0])
ok, st = fam.run_foresight(
    h, z, fam.noisy_starts(n, np.random.default_rng(seed)), fam.setup.foresight_config()
)
ends = st.boundary_states[ok, -1]
print(f"{skill} at {h} m: {ok.sum()}/{n} pass the task check")
landing = fam.course.landing_height(0)
run = load_family(Path("skills/run"), nthread=1, scene=fam.model_at(h))
th, Zr, _ = family_model(Path("skills/run"), run.dim)
theta = (0.0, round(run.c_v / 0.05) * 0.05)
zr = run.clip(plane_rbf(th, Zr, (run.cfg.grid[1], run.cfg.grid[0]))(np.array(theta))[0], theta)
loop = run.member(1.0, run.ref.F).loop
loop.level = landing
held = []
for s in ends:
    d = np.array([np.linalg.norm(deviations(loop, s[None], k)) for k in range(run.K)])
    k = int(np.argmin(d))
    ctl = run.controller(theta, zr)
    ctl.loop.level = landing
    r = ctl.run(s[None], cycles * run.K, start_fragment=k)
    held.append(bool(r.survived[0]))
    print(
        f"  match fragment {k} at distance {d[k]:.1f} (run's own noisy starts: see below): "
        f"{'ran' if r.survived[0] else 'fell at %.2f s' % (r.fall_step[0] * run.ref.dt)}"
    )
noisy = run.noisy_starts(8, np.random.default_rng(seed))
loop.level = 0.0  # the run's own starts stand on z = 0
dn = np.linalg.norm(deviations(loop, noisy, 0), axis=1)
print(f"run's own noisy starts: distance median {np.median(dn):.1f}")
print(f"{skill}: the run took over {sum(held)}/{len(held)} clearing ends for {cycles} cycles")
