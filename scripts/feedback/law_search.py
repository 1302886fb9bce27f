# Measurement script of docs/feedback.md (run from the repository root).
"""CMA-ES on the run law's own survival, around a guided fit (not kept in the package).

The search vector is one correction (ΔM, Δâ) shared by every fragment's law;
each generation scores it by the mean log of the cycles the law alone
survives (8 cycles) from 12 fresh full-noise starts. Every 10 generations it
prints the CMA-ES mean's survival on 24 fixed validation starts and writes
the mean's law to OUT.npz (for foresight_sweep.py).

usage: python scripts/feedback/law_search.py LAW.npz GENERATIONS OUT.npz
"""

import sys
import time
from pathlib import Path

import cma
import numpy as np

from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import load_setup, make_loop

skill, _t, model, ref, setup = load_setup(Path("skills/run"))
loop = make_loop(skill, model, ref, setup, nthread=2)
base = FeedbackPolicy.load(sys.argv[1], setup.structure)
gens, out = int(sys.argv[2]), sys.argv[3]
K = ref.K
m, n = base.M[0].shape
Mb = np.stack(base.M)


def unpack(x):
    return Mb + x[: m * n].reshape(m, n), base.a_hat + x[m * n :]


def survival(X, starts, cycles):
    B, T = len(X), len(starts)
    Ms, As = zip(*[unpack(x) for x in X], strict=True)
    Ms, As = np.stack(Ms), np.stack(As)
    M = [np.repeat(Ms[:, k], T, axis=0) for k in range(K)]
    ep = loop.simulate(np.tile(starts, (B, 1)), cycles * K, M=M, a_hat=np.repeat(As, T, axis=0))
    return (ep.survival_steps() / (K * ref.F)).reshape(B, T)


val = _noisy_starts(model, ref, 24, np.random.default_rng(999), 1.0)
x0 = np.zeros(m * n + m)
print(f"guided fit: validation median {np.median(survival([x0], val, 8)):.2f} cycles", flush=True)
es = cma.CMAEvolutionStrategy(x0, 0.02, {"seed": 1, "popsize": 16, "verb_log": 0, "verbose": -9})
t0 = time.time()
for g in range(gens):
    X = es.ask()
    S = survival(X, _noisy_starts(model, ref, 12, np.random.default_rng([5, g]), 1.0), 8)
    es.tell(X, (-np.log(S).mean(1)).tolist())
    if g % 10 == 9 or g == gens - 1:
        v = survival([es.mean], val, 8)[0]
        print(
            f"generation {g + 1}: validation median {np.median(v):.2f}, mean {v.mean():.2f} "
            f"cycles; sigma {es.sigma:.4f}; {time.time() - t0:.0f} s",
            flush=True,
        )
        Mx, Ax = unpack(es.mean)
        np.savez(out, **{f"M_{k}": Mx[k] for k in range(K)}, a_hat=Ax)
