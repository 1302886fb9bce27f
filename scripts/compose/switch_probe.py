"""How often a direct switch from the run to a clearing skill succeeds, with the obstacle
placed where the skill expects it (an oracle planner): the ceiling of transIn without
composition learning.

    python scripts/compose/switch_probe.py SKILL HEIGHT SPEED [STARTS] [SEED]

For each noisy start, the run family's controller at (0°, SPEED) runs 3 cycles on flat
ground; at every fragment boundary from the second cycle on whose stance matches the
skill's first fragment, the clearing reference's start deviation is measured, and from
the best-matching boundary the skill's family member at HEIGHT (its law under its recipe's
foresight) runs on a course whose obstacle is placed u_h ahead of the stance foot.
Prints the success rate and the deviations.
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.distill import deviations
from terrain_runner.parameterize.model import family_model, plane_rbf, rbf_model
from terrain_runner.parameterize.train import load_family
from terrain_runner.sim.simulation import split_state
from terrain_runner.world.build import compile_scene
from terrain_runner.world.course import single_obstacle_course

skill, h, v = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
n = int(sys.argv[4]) if len(sys.argv) > 4 else 8
seed = int(sys.argv[5]) if len(sys.argv) > 5 else 0

run = load_family(Path("skills/run"), nthread=1)
th, Zr, _ = family_model(Path("skills/run"), run.dim)
theta = (0.0, v)
zr = run.clip(plane_rbf(th, Zr, (run.cfg.grid[1], run.cfg.grid[0]))(np.array(theta))[0], theta)
starts = run.noisy_starts(n, np.random.default_rng(seed))
st, m = run.run(theta, zr, starts, 3)
print(
    f"run at {v} m/s: {st.survived.sum()}/{n} up after 3 cycles, speed {np.nanmean(m['speed']):.2f}"
)

fam = load_family(Path("skills") / skill, nthread=1)
t, Zs, _ = family_model(Path("skills") / skill, fam.dim)
z = fam.clip(rbf_model(t, Zs, fam.cfg.step)(h)[0])
u_h, v_h = fam.uv(z)
fcfg = fam.setup.foresight_config()
ctl0, _ = fam.controller(h, z, fcfg)
stance0 = int(ctl0.loop.ref.stance[0])
print(f"{skill} at {h} m: u_h {u_h:.2f} m, v_h {v_h:.2f} m/s, first stance {stance0}")
ok_all = []
for i in range(n):
    b = st.boundary_states[i]
    gs = [
        g
        for g in range(run.K, b.shape[0])
        if np.isfinite(b[g, 0]) and int(run.ref.stance[g % run.K]) == stance0
    ]
    if not gs:
        print(i, "fell before a switch point")
        ok_all.append(False)
        continue
    d = np.linalg.norm(deviations(ctl0.loop, b[gs], 0), axis=1)
    g = gs[int(np.argmin(d))]
    s = b[g]
    sens = ctl0.loop.sense(s[None], np.array([stance0]), 0.0)
    _, q, _ = split_state(fam.base_model, s[None])
    foot_x = q[0, 0] + sens.com[0, 0] + sens.d_stance[0, 0]
    course = single_obstacle_course(skill, h, x=float(foot_x + u_h))
    if fam.rules.starts_on_obstacle:
        print("drop-roll probe not supported on flat run")
        break
    scene = compile_scene(course)
    f2 = load_family(Path("skills") / skill, nthread=1, scene=scene)
    ctl, _ = f2.controller(h, z, fcfg)
    stt = ctl.run(s[None], ctl.loop.ref.K, record_steps=True)
    task = ClearingTask(skill, ctl.loop)
    ok, det = task.check(stt.episode())
    ok_all.append(bool(ok[0]))
    print(
        f"start {i}: switch at fragment {g}, deviation {d.min():.1f} (median {np.median(d):.1f}), "
        f"speed {sens.com_vel[0, 0]:.2f}: {'ok' if ok[0] else 'FAIL ' + str({k: bool(x[0]) for k, x in det.items()})}"
    )
print(f"{skill} {h} m from the run at {v} m/s: {np.mean(ok_all):.2f} of {n}")
