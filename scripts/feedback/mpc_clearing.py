# Measurement script of docs/feedback.md (run from the repository root).
"""Sampling-based control on a clearing skill: can its action set fix noisy starts at all?

Per fragment: N random offsets of the policy's actions, each simulated for the
fragment and ``lookahead`` more (open loop), keep the lowest scaled deviation
from the reference (a fall costs 50). Reports the task success of 16 noisy
starts against the open loop from the same starts.
usage: python scripts/feedback/mpc_clearing.py SKILL N LOOKAHEAD [NOISE_SCALE]
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.closedloop import perturb_states
from terrain_runner.feedback.train import load_setup, make_loop

skill = sys.argv[1]
N, LA = int(sys.argv[2]), int(sys.argv[3])
scale = float(sys.argv[4]) if len(sys.argv) > 4 else 1.0
_, _, model, ref, setup = load_setup(Path("skills") / skill)
loop = make_loop(skill, model, ref, setup, nthread=2)
task = ClearingTask(skill, loop)
s = setup.structure
rng = np.random.default_rng(0)
B = 16
start = perturb_states(
    model,
    ref.start_state,
    B,
    np.random.default_rng(5),
    joint_sigma=0.05 * scale,
    root_vel_sigma=0.2 * scale,
)
# open loop from the same starts
ok_open, _ = task.check(loop.simulate(start, ref.K, record_steps=True))
# MPC: choose each fragment's action by sampling; record the actions, then replay them
acts = np.zeros((B, ref.K, s.m))
state = start.copy()
for k in range(ref.K):
    L = min(LA, ref.K - 1 - k)
    A = rng.uniform(-s.action_limit, s.action_limit, (B, N, s.m))
    A[:, 0] = 0
    e = loop.simulate(
        np.repeat(state, N, 0), 1 + L, start_fragment=k, first_action=A.reshape(-1, s.m)
    )
    c = (e.deviation + 50 * (e.fall_step >= 0)).reshape(B, N)
    acts[:, k] = A[np.arange(B), c.argmin(1)]
    e1 = loop.simulate(state, 1, start_fragment=k, first_action=acts[:, k], record_states=True)
    nxt = e1.states[:, -1]
    state = np.where(np.isnan(nxt), state, nxt)
# replay the whole clip with the chosen actions as a schedule, and check the task
ok, details = task.check(loop.simulate(start, ref.K, first_action=acts, record_steps=True))
print(
    f"{skill}: open loop success {ok_open.mean():.2f}; sampled control {ok.mean():.2f} "
    f"of {B} noisy starts (noise x{scale}, N={N}, look-ahead {LA}); "
    + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in details.items())
)
