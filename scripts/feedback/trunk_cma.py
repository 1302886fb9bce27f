"""CMA-ES over the gains of scripts/feedback/trunk_run.py (a measurement).

Objective: mean cycles survived (capped at CAP) over TRIALS noisy starts,
fresh starts every generation. Logs each generation; writes the best gains to
OUT (JSON) after each generation and resumes from it.

Usage: python scripts/feedback/trunk_cma.py TRIALS NOISE CAP GENERATIONS OUT
"""

import json
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import cma
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import trunk_run as tr  # noqa: E402


#: weight of the mean deviation from the reference (COST=track); 0 scores survival only
LAMBDA = float(__import__("os").environ.get("LAMBDA", "0"))


def _eval(args):
    g, start, cap = args
    c = tr.simulate(start, g, cycles=cap)
    if CONTRACT:  # deviation at each cycle boundary; a fall costs 2 per cycle short
        b = tr.simulate.boundary
        return -(sum(b) / max(len(b), 1) + 2.0 * (cap - c))
    return c - LAMBDA * tr.simulate.dev


#: score the one-cycle map's contraction instead of survival
CONTRACT = __import__("os").environ.get("CONTRACT", "0") == "1"


if __name__ == "__main__":
    n, noise, cap, gens, out = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])
    x0 = [1, 1, 1, 1, 0.3, 0.1, 0.3, 0.1, 0.0, 0.0]
    if len(sys.argv) > 6:  # start from another run's result
        x0 = json.loads(Path(sys.argv[6]).read_text())["best"]
    if out.exists():
        x0 = json.loads(out.read_text())["best"]
    x0 = list(x0) + [0.0] * (len(tr.GAIN_NAMES) - len(x0))
    sigma0 = float(__import__("os").environ.get("SIGMA", "0.3"))  # smaller to continue a result
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"seed": 1, "verb_log": 0, "verbose": -9, "popsize": 12})
    rng = np.random.default_rng(int(time.time()))
    with Pool(2) as pool:
        best, best_f = x0, None
        for gen in range(gens):
            starts = tr._noisy_starts(tr.model, tr.ref, n, rng, noise)
            X = es.ask()
            jobs = [(x, s, cap) for x in X for s in starts]
            c = np.array(pool.map(_eval, jobs)).reshape(len(X), n)
            f = -c.mean(1)
            es.tell(X, f.tolist())
            i = int(np.argmin(f))
            print(f"gen {gen} best {-f[i]:.2f} mean {-f.mean():.2f} x {np.round(X[i], 2).tolist()}", flush=True)
            m = es.result.xfavorite.tolist()
            out.write_text(json.dumps({"best": m, "gen_best": list(X[i]), "score": float(-f[i])}))
