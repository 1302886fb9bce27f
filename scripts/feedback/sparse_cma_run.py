"""CMA-ES on a sagittal/coronal-decoupled run feedback matrix (a measurement).

The run's 9 × 12 matrix with only the sagittal block (hip and chest pitch
from pitch, forward and vertical CoM terms), the coronal block (hip and chest
roll from roll and lateral terms) and yaw from yaw: 36 gains plus â (9),
acting every C physics steps. CMA-ES (popsize 16) scores each candidate on 12
noisy starts (noise scaled by NOISE) for H cycles: cost = -cycles survived +
0.05 deviation + 0.5 action size. Prints the CMA mean's 20-cycle survival at
the harness's full noise and at 0.3 of it.

Usage: python scripts/feedback/sparse_cma_run.py C NOISE H GENERATIONS
  e.g. python scripts/feedback/sparse_cma_run.py 10 0.5 3 150
"""

import dataclasses
import sys
import time
from pathlib import Path

import cma
import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.feedback.train import load_setup

c = int(sys.argv[1])
NS = float(sys.argv[2])
H = int(sys.argv[3])
gens = int(sys.argv[4])
skill, track, model, ref, setup = load_setup(Path("skills/run"))
ref = dataclasses.replace(ref, phase=np.zeros(ref.K, int))
S = DEFAULT_STRUCTURES["run"]
loop = ClosedLoop(model, ref, S, control_steps=c)
mask = np.zeros((9, 12), bool)
for a in (1, 4, 7):
    mask[a, [1, 3, 5, 6, 8, 9, 11]] = True
for a in (0, 3, 6):
    mask[a, [0, 4, 7, 10]] = True
for a in (2, 5, 8):
    mask[a, 2] = True
AFF = True
npar = mask.sum() + (9 if AFF else 0)
print("params", npar)


def unpack(x):
    M = np.zeros((9, 12))
    M[mask] = x[: mask.sum()]
    ah = x[mask.sum() :] if AFF else np.zeros(9)
    return M, ah


K = ref.K


def score(X, starts):
    P = len(X)
    T = len(starts)
    Ms = np.stack([unpack(x)[0] for x in X])
    Ah = np.stack([unpack(x)[1] for x in X])
    st = np.tile(starts, (P, 1))
    Mb = np.repeat(Ms, T, 0)
    Ab = np.repeat(Ah, T, 0)[:, None, :]
    ep = loop.simulate(st, H * K, M=[Mb], a_hat=Ab)
    cyc = ep.survival_steps() / (K * ref.F)
    cost = -cyc + 0.05 * ep.deviation + 0.5 * ep.action_size
    return cost.reshape(P, T).mean(1), cyc.reshape(P, T)


es = cma.CMAEvolutionStrategy(
    np.zeros(npar), 0.15, {"popsize": 16, "seed": 1, "verb_log": 0, "verbose": -9}
)
rng = np.random.default_rng(5)
t0 = time.process_time()
best = None
for g in range(gens):
    starts = _noisy_starts(model, ref, 12, rng, NS)
    X = es.ask()
    f, cyc = score(np.array(X), starts)
    es.tell(X, f.tolist())
    i = int(np.argmin(f))
    if g % 5 == 0 or g == gens - 1:
        print(
            f"gen {g}: best {f[i]:.2f} cycles mean {cyc[i].mean():.2f} min {cyc[i].min():.2f}; median cand {np.median(cyc.mean(1)):.2f} sigma {es.sigma:.3f} core-s {time.process_time() - t0:.0f}",
            flush=True,
        )
M, ah = unpack(es.mean)
st = _noisy_starts(model, ref, 100, np.random.default_rng(0), 1.0)
ep = loop.simulate(st, 20 * K, M=[M[None]], a_hat=ah[None, None])
cy = ep.survival_steps() / (K * ref.F)
print(f"mean policy at full noise: success {ep.survived.mean():.2f} median {np.median(cy):.2f}")
st = _noisy_starts(model, ref, 100, np.random.default_rng(0), 0.3)
ep = loop.simulate(st, 20 * K, M=[M[None]], a_hat=ah[None, None])
cy = ep.survival_steps() / (K * ref.F)
print(f"mean policy at 0.3 noise: success {ep.survived.mean():.2f} median {np.median(cy):.2f}")
