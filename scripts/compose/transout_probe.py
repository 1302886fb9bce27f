"""How often the run family takes over from a clearing skill's end (the ceiling of a
direct transOut switch, before any transOut controller).

    python scripts/compose/transout_probe.py SKILL [STARTS] [SEED] [CYCLES] [FORESIGHT ...]

SKILL is a name under skills/ or a skill folder; the run is the folder ``run`` beside
it. The clearing skill's member at its clip height (its own controller where it has no
family) runs from its own noisy starts (its recipe's foresight) on its own course; from
each end state that passes its task check, the run family's controller at the end's
speed (within the speeds the family holds) takes over from the run reference's
fragment whose state matches best (deviations norm), with heights counted from the
landing ground. For each FORESIGHT of the run (``recipe``, the default, or
``N,SIGMA,LOOKAHEAD,ACCEPT``), prints how many run CYCLES cycles, and the match
distances.
"""

import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.compose.runner import MIN_RUN_SPEED, run_speed_bounds
from terrain_runner.feedback.distill import deviations
from terrain_runner.feedback.foresight import ForesightConfig
from terrain_runner.parameterize.model import FAMILY_FILE, family_model, plane_rbf, rbf_model
from terrain_runner.parameterize.train import load_family

arg = Path(sys.argv[1])
folder = arg if arg.is_dir() else Path("skills") / sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 8
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0
cycles = int(sys.argv[4]) if len(sys.argv) > 4 else 3
specs = sys.argv[5:] or ["recipe"]
run_dir = (folder / ".." / "run").resolve()

fam = load_family(folder, nthread=1)
h = fam.h0
if (folder / FAMILY_FILE).is_file():
    t, Zs, _ = family_model(folder, fam.dim)
    z = fam.clip(rbf_model(t, Zs, fam.cfg.step)(h)[0])
else:
    z = fam.zero()
ok, st = fam.run_foresight(
    h, z, fam.noisy_starts(n, np.random.default_rng(seed)), fam.setup.foresight_config()
)
ends = st.boundary_states[ok, -1]
print(f"{folder.name} at {h} m: {ok.sum()}/{n} pass the task check")
landing = fam.course.landing_height(0)
run = load_family(run_dir, nthread=1, scene=fam.model_at(h))
th, Zr, val = family_model(run_dir, run.dim)
lo, hi = run_speed_bounds(th, val, 0.9) if val is not None else (MIN_RUN_SPEED, run.c_v)
v_end = float(np.clip(np.mean(ends[:, 1 + fam.base_model.nq]), lo, hi))
theta = (0.0, round(v_end / 0.05) * 0.05)
print(f"clearing ends at {np.mean(ends[:, 1 + fam.base_model.nq]):.2f} m/s; the run at {theta}")
zr = run.clip(plane_rbf(th, Zr, (run.cfg.grid[1], run.cfg.grid[0]))(np.array(theta))[0], theta)
loop = run.member(1.0, run.ref.F).loop
loop.level = landing
match = []
for s in ends:
    d = np.array([np.linalg.norm(deviations(loop, s[None], k)) for k in range(run.K)])
    match.append((int(np.argmin(d)), float(d.min())))
print("match distances (σ):", " ".join(f"{d:.1f}" for _, d in match))
for spec in specs:
    fs = None if spec == "recipe" else ForesightConfig.from_spec(spec)
    held, t0 = 0, time.process_time()
    for s, (k, _) in zip(ends, match, strict=True):
        ctl = run.controller(theta, zr, fs)
        ctl.loop.level = landing
        r = ctl.run(s[None], cycles * run.K, start_fragment=k)
        held += bool(r.survived[0])
    print(
        f"run foresight {spec}: took over {held}/{len(ends)} clearing ends for {cycles} cycles "
        f"({time.process_time() - t0:.0f} core-s)",
        flush=True,
    )
