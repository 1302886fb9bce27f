"""CMA-ES over the gains of the package's balance (a measurement).

The balance is :mod:`terrain_runner.feedback.balance`; a candidate is a
vector in the order of ``BalanceGains``' fields. Objective: mean cycles
survived (capped at CAP) over TRIALS noisy starts, fresh starts every
generation, all starts of a candidate in one batched simulation. Logs each
generation; writes CMA-ES's mean (``best``) to OUT (JSON) after each
generation and resumes from it. The deviation-weighted (LAMBDA) and
one-cycle-contraction (CONTRACT) objectives ran in
``git show 65c3cab:scripts/feedback/trunk_cma.py``.

Usage: python scripts/feedback/trunk_cma.py TRIALS NOISE CAP GENERATIONS OUT [START.json]
"""

import json
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import cma
import numpy as np

from terrain_runner.feedback.balance import (
    BalanceGains,
    balance_reference,
    cycles_survived,
    simulate_balance,
)
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.train import load_setup

RUN_FOLDER = Path(os.environ.get("RUN_FOLDER", "skills/run"))
_, _, model, ref, _ = load_setup(RUN_FOLDER)
bref = balance_reference(model, ref)


def _eval(args):
    x, starts, cap = args
    G = cap * ref.K
    return cycles_survived(
        simulate_balance(model, bref, BalanceGains.from_vector(x), starts, G), G, bref
    )


if __name__ == "__main__":
    n, noise, cap, gens, out = (
        int(sys.argv[1]),
        float(sys.argv[2]),
        int(sys.argv[3]),
        int(sys.argv[4]),
        Path(sys.argv[5]),
    )
    x0 = [1, 1, 1, 1, 0.3, 0.1, 0.3, 0.1, 0.0, 0.0]
    if len(sys.argv) > 6:  # start from another run's result
        x0 = json.loads(Path(sys.argv[6]).read_text())["best"]
    if out.exists():
        x0 = json.loads(out.read_text())["best"]
    x0 = list(x0) + [0.0] * (len(BalanceGains.names()) - len(x0))
    sigma0 = float(os.environ.get("SIGMA", "0.3"))  # smaller to continue a result
    es = cma.CMAEvolutionStrategy(
        x0, sigma0, {"seed": 1, "verb_log": 0, "verbose": -9, "popsize": 12}
    )
    rng = np.random.default_rng(int(time.time()))
    with Pool(2) as pool:
        for gen in range(gens):
            starts = _noisy_starts(model, ref, n, rng, noise)
            X = es.ask()
            c = np.array(pool.map(_eval, [(x, starts, cap) for x in X]))
            f = -c.mean(1)
            es.tell(X, f.tolist())
            i = int(np.argmin(f))
            print(
                f"gen {gen} best {-f[i]:.2f} mean {-f.mean():.2f} x {np.round(X[i], 2).tolist()}",
                flush=True,
            )
            m = es.result.xfavorite.tolist()
            out.write_text(json.dumps({"best": m, "gen_best": list(X[i]), "score": float(-f[i])}))
