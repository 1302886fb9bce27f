# Measurement script of docs/feedback.md (run from the repository root).
"""Foresight around a run law: 20-cycle survival from full-noise starts, per setting.

usage: python scripts/feedback/foresight_sweep.py LAW.npz TRIALS CYCLES SEED N,SIGMA,LOOKAHEAD,ACCEPT ...

LAW.npz is a per-fragment law (skills/run/feedback.npz, or one written by
terrain-runner feedback into another folder); ACCEPT is a cost or "none".
Prints, per setting, the median cycles survived, how many ran all CYCLES, the
simulations per simulated step and the fraction of fragments that sampled.
"""

import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import load_setup, make_loop

skill, _t, model, ref, setup = load_setup(Path("skills/run"))
loop = make_loop(skill, model, ref, setup, nthread=2)
law = FeedbackPolicy.load(sys.argv[1], setup.structure)
trials, cycles, seed = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
starts = _noisy_starts(model, ref, trials, np.random.default_rng(seed), 1.0)
for spec in sys.argv[5:]:
    cfg = ForesightConfig.from_spec(spec)
    t = time.time()
    st = ForesightController(loop, law, cfg).run(starts, cycles * ref.K)
    cy = st.survival_steps() / (ref.K * ref.F)
    print(
        f"{spec}: median {np.median(cy):.2f} cycles, {st.survived.sum()}/{trials} ran {cycles}, "
        f"{st.physics_per_step:.1f} simulations per step, sampled {st.sample_fraction:.2f}, "
        f"wall {time.time() - t:.0f} s",
        flush=True,
    )
