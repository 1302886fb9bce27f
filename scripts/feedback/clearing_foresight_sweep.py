# Measurement script of docs/feedback.md (run from the repository root).
"""Foresight around a clearing skill's law: task success from full-noise starts, and speed.

usage: python scripts/feedback/clearing_foresight_sweep.py SKILL TRIALS SEED N,SIGMA,LOOKAHEAD,ACCEPT ...

For each setting (ACCEPT a cost or "none"): the share of TRIALS noisy starts
(the harness's noise, drawn from SEED) whose run does the skill's task, each
task criterion, the simulations per simulated step, the fraction of
fragments that sampled, and the real-time factor of the controller on one
core (4 of the starts, one at a time, one simulation thread). The law alone
is printed first. Writes nothing.
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop

folder = Path("skills") / sys.argv[1]
trials, seed = int(sys.argv[2]), int(sys.argv[3])
skill, _t, model, ref, setup = load_setup(folder)
law = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
loop = make_loop(skill, model, ref, setup, nthread=2)
one_core = make_loop(skill, model, ref, setup, nthread=1)
task = ClearingTask(skill, loop)
starts = _noisy_starts(model, ref, trials, np.random.default_rng(seed), 1.0)
K = ref.K


def show(name: str, ok, crit, extra: str = "") -> None:
    c = ", ".join(f"{k} {np.mean(v):.0%}" for k, v in crit.items())
    print(f"{name}: {ok.sum()}/{trials} did the task ({c}){extra}", flush=True)


ep = loop.simulate(starts, K, M=[m[None] for m in law.M], a_hat=law.a_hat[None], record_steps=True)
show("law alone", *task.check(ep))
for spec in sys.argv[4:]:
    cfg = ForesightConfig.from_spec(spec)
    st = ForesightController(loop, law, cfg).run(starts, K, record_steps=True)
    ok, crit = task.check(st.episode())
    sim_s = wall_s = 0.0
    rt = ForesightController(one_core, law, cfg)
    for s in starts[:4]:
        r = rt.run(s[None], K)
        sim_s += float(r.survival_steps()[0]) * ref.dt
        wall_s += r.wall_seconds
    show(
        spec,
        ok,
        crit,
        f"; {st.physics_per_step:.1f} simulations per step, sampled "
        f"{st.sample_fraction:.2f}, real-time factor on one core {sim_s / wall_s:.2f}",
    )
