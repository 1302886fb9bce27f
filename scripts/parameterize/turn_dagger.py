"""A member law round by round: how much of the turning ceiling the re-learned law keeps
under the family's own foresight, at one θ of the grid.

    python scripts/parameterize/turn_dagger.py FOLDER PHI V [ROUNDS]

FOLDER is a run skill folder with a family. At θ = (PHI°, V m/s) the grid's member
(Eq. 7 over the mirrored centres) is re-learned as the package does it at a centre
(:func:`terrain_runner.parameterize.member_law.learn_centre`, the recipe's
``parameterize.member_laws`` or its defaults) for ROUNDS rounds (default 4). Before the
first round and after each, the corrected law runs under the family's foresight from the
grid's 20 starts (seed 0) for 10 cycles. Prints the share that stays up, its speed and
turn, and the core-seconds. Writes nothing (the member laws stored in FOLDER are not used).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.feedback.foresight import ForesightController
from terrain_runner.parameterize.member_law import (
    MemberLawConfig,
    corrected,
    fit_correction,
    teacher_round,
)
from terrain_runner.parameterize.model import family_model, plane_rbf
from terrain_runner.parameterize.run_evaluate import CYCLES
from terrain_runner.parameterize.train import load_family

folder, phi, v = Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rounds = int(sys.argv[4]) if len(sys.argv) > 4 else 4
fam = load_family(folder, nthread=1)
cfg = dataclasses.replace(fam.member_law_cfg or MemberLawConfig(), rounds=rounds)
thetas, Z, _ = family_model(folder, fam.dim)
theta = (phi, v)
z = fam.clip(plane_rbf(thetas, Z, (fam.cfg.grid[1], fam.cfg.grid[0]))(np.array(theta))[0], theta)
ctl0 = fam.controller(theta, z, correct=False)
loop, law0, K = ctl0.loop, ctl0.policy, ctl0.loop.ref.K
grid_starts = fam.start_states(z, fam.noisy_starts(20, np.random.default_rng([0, 7])))


def judge(policy, name):
    t0 = time.process_time()
    ctl = ForesightController(loop, policy, fam.foresight)
    st = ctl.run(grid_starts, CYCLES * K)
    m = fam.measure(theta, z, ctl, st)
    ok = m["survived"]
    moved = (
        f"speed {np.mean(m['speed'][ok]):.2f} m/s, turn {np.mean(m['turn'][ok]):.2f}°/step"
        if ok.any()
        else "none stayed up"
    )
    print(
        f"θ = ({phi:g}°, {v:g} m/s) {name}: {ok.mean():.0%} of {len(ok)} up {CYCLES} cycles "
        f"under the family's foresight; {moved}; {time.process_time() - t0:.0f} core-s",
        flush=True,
    )


judge(law0, "member's law")
policy, xs, ys, ks = law0, [], [], []
for r in range(rounds):
    t0 = time.process_time()
    x, y, k, kept = teacher_round(fam, theta, z, policy, cfg, r)
    xs, ys, ks = xs + [x], ys + [y], ks + [k]
    dM, da = fit_correction(
        law0, np.concatenate(xs), np.concatenate(ys), np.concatenate(ks), ridge=cfg.ridge,
        pooled=abs(phi) < 1e-9, action_limit=loop.structure.action_limit,
    )  # fmt: skip
    policy = corrected(law0, dM, da)
    print(
        f"round {r}: {sum(map(len, ks))} labels, the teacher kept {kept:.0%} of {cfg.starts}; "
        f"{time.process_time() - t0:.0f} core-s",
        flush=True,
    )
    judge(policy, f"law after round {r}")
