# Measurement script of docs/feedback.md (run from the repository root).
import dataclasses
import sys

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states, run_reference
from terrain_runner.feedback.guided import GuidedConfig, GuidedLearner
from terrain_runner.feedback.policy import FeedbackPolicy, FeedbackStructure
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES, RUN_SENSORS
from terrain_runner.tracking.track import scene_model

m = scene_model("flat")
ref = run_reference("skills/run", cycle_start=0, cycle_fragments=8, F=50, dt=m.opt.timestep)
s1 = DEFAULT_STRUCTURES["run"]
cl = ClosedLoop(m, ref, s1, nthread=1)
G = GuidedLearner(
    cl,
    ref.start_state,
    GuidedConfig(
        states=int(sys.argv[1]),
        samples=64,
        lookahead=2,
        label="linear",
        eval_starts=2,
        eval_fragments=2,
    ),
    FeedbackPolicy.zero(s1),
)
P = 4
ref4 = dataclasses.replace(ref, phase=np.arange(ref.K) % P)
s4 = FeedbackStructure(actions=s1.actions, sensors=(RUN_SENSORS,) * P, rank=3)
cl4 = ClosedLoop(m, ref4, s4, nthread=1)
evals = perturb_states(m, ref.start_state, 32, np.random.default_rng([0, 999]))


def survive(M, a):
    ep = cl4.simulate(evals, 80, M=[x[None] for x in M], a_hat=a[None])
    return np.mean(ep.survival_steps() / 50), np.median(ep.survival_steps() / 50)


print("open loop", survive([np.zeros((9, 12))] * P, np.zeros((P, 9))))
pol4 = None
for rnd in range(int(sys.argv[2])):
    if pol4 is not None:
        # collect with the per-phase policy: swap in a 1-phase proxy is not possible; keep G's policy = pooled fit
        pass
    G.step()
    X = np.concatenate(G.X)
    Y = np.concatenate(G.Y)
    K = np.concatenate(G.K_labels)
    Ms, As = [], []
    for p in range(P):
        sel = (K % P) == p
        Xa = np.hstack([X[sel], np.ones((sel.sum(), 1))])
        R = float(sys.argv[3]) * np.eye(13)
        R[-1, -1] = 0
        W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ Y[sel])
        Ms.append(W[:-1].T)
        As.append(W[-1])
    print(
        rnd,
        "labels",
        len(X),
        "per-phase policy (mean, median fragments)",
        survive(Ms, np.array(As)),
        "pooled",
        G.history[-1]["mean_fragments"],
        flush=True,
    )
