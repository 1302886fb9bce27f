# Measurement script of docs/feedback.md (run from the repository root).
import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.closedloop import perturb_states
from terrain_runner.feedback.train import load_setup, make_loop

for f in sys.argv[1:]:
    skill, track, model, ref, setup = load_setup(Path(f))
    loop = make_loop(skill, model, ref, setup)
    task = ClearingTask(skill, loop)
    for sc in (0.1, 0.25, 0.5, 1.0):
        st = perturb_states(
            model,
            ref.start_state,
            100,
            np.random.default_rng(0),
            joint_sigma=0.05 * sc,
            root_vel_sigma=0.2 * sc,
        )
        ep = loop.simulate(st, ref.K, record_steps=True)
        ok, d = task.check(ep)
        print(
            f,
            sc,
            "success",
            round(ok.mean(), 2),
            {k: round(float(v.mean()), 2) for k, v in d.items()},
        )
