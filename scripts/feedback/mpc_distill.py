# Measurement script of docs/feedback.md (run from the repository root).
"""Distil sampling-based control of a clearing skill into per-fragment linear feedback.

1. Sampling-based control (as mpc_clearing.py) from B noisy starts records, at
   every fragment start, the state and the action it chose.
2. One ridge regression per fragment fits δa_k = M_k δs/σ_s + â_k: a
   time-varying linear policy (one "phase" per fragment).
3. It is tested on 200 fresh noisy starts against the open loop.
usage: python scripts/feedback/mpc_distill.py SKILL B N LOOKAHEAD RIDGE
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states
from terrain_runner.feedback.phases import ClockPhases
from terrain_runner.feedback.policy import FeedbackStructure
from terrain_runner.feedback.sensing import mirror_sign, scale_vector, sensor_vector
from terrain_runner.feedback.train import load_setup, make_loop

skill = sys.argv[1]
B, N, LA, ridge = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
_, _, model, ref, setup = load_setup(Path("skills") / skill)
loop = make_loop(skill, model, ref, setup, nthread=2)
task = ClearingTask(skill, loop)
s = setup.structure
rng = np.random.default_rng(0)
start = perturb_states(model, ref.start_state, B, np.random.default_rng(11))
X = np.full((B, ref.K, s.n(0)), np.nan)
Y = np.zeros((B, ref.K, s.m))
state = start.copy()
for k in range(ref.K):
    stance = np.full(B, ref.stance[k])
    sens = loop.sense(state, stance, loop.frame_heading)
    ds = (
        sensor_vector(sens, s.sensors[0], stance)
        - loop._s_ref[0][k * (ref.F // loop.control_steps)]
    )
    x = ds / scale_vector(s.sensors[0])
    if s.mirror:
        x = np.where((stance == 1)[:, None], x * mirror_sign(s.sensors[0]), x)
    X[:, k] = x
    L = min(LA, ref.K - 1 - k)
    A = rng.uniform(-s.action_limit, s.action_limit, (B, N, s.m))
    A[:, 0] = 0
    e = loop.simulate(
        np.repeat(state, N, 0), 1 + L, start_fragment=k, first_action=A.reshape(-1, s.m)
    )
    c = (e.deviation + 50 * (e.fall_step >= 0)).reshape(B, N)
    Y[:, k] = A[np.arange(B), c.argmin(1)]
    e1 = loop.simulate(state, 1, start_fragment=k, first_action=Y[:, k], record_states=True)
    nxt = e1.states[:, -1]
    state = np.where(np.isnan(nxt), state, nxt)
    print(f"fragment {k}: labelled {B} states", flush=True)
ok_mpc, _ = task.check(loop.simulate(start, ref.K, first_action=Y, record_steps=True))
good = ok_mpc  # imitate the trials the sampler got right
Ms, As = [], []
for k in range(ref.K):
    xk, yk = X[good, k], Y[good, k]
    Xa = np.hstack([xk, np.ones((len(xk), 1))])
    R = ridge * np.eye(Xa.shape[1])
    R[-1, -1] = 0
    W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ yk)
    Ms.append(W[:-1].T)
    As.append(W[-1])
# the time-varying policy: one phase per fragment, switched by the clock
struct = FeedbackStructure(
    actions=s.actions,
    sensors=(s.sensors[0],) * ref.K,
    rank=s.rank,
    action_limit=s.action_limit,
    mirror=s.mirror,
)
ref_t = dataclasses.replace(ref, phase=np.arange(ref.K))
loop_t = ClosedLoop(
    model,
    ref_t,
    struct,
    control_steps=loop.control_steps,
    nthread=2,
    allowed=tuple(
        b
        for b, bad in zip(
            __import__("terrain_runner.character.skeleton", fromlist=["x"]).BODY_NAMES,
            loop._bad,
            strict=True,
        )
        if not bad
    ),
    fall_height=loop.fall_height,
    phases=ClockPhases(np.arange(ref.K)),
)
task_t = ClearingTask(skill, loop_t)
test = perturb_states(model, ref.start_state, 200, np.random.default_rng(0))
ok_open, _ = task_t.check(loop_t.simulate(test, ref.K, record_steps=True))
ok_lin, det = task_t.check(
    loop_t.simulate(
        test, ref.K, M=[m[None] for m in Ms], a_hat=np.array(As)[None], record_steps=True
    )
)
print(
    f"{skill}: sampled control {ok_mpc.mean():.2f} of {B}; per-fragment linear policy fitted "
    f"on its {good.sum()} successes: {ok_lin.mean():.3f} on 200 fresh noisy starts "
    f"(open loop {ok_open.mean():.3f}); "
    + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in det.items())
)
