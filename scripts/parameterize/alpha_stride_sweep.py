"""Does the spatial scale α lengthen the run's stride? A sweep at one speed, the step rate held to f*.

    python scripts/parameterize/alpha_stride_sweep.py FOLDER [V] [FROM_V] [TRIALS]

FOLDER is a run skill folder whose walk checkpoint
(``parameterize_predictor_corrector.json``) holds a solved straight centre at
FROM_V m/s (default 4.0). Its z runs at θ = (0°, V) (default 4.5 m/s) with
β = c_f/f*(V) (Eq. 8's step-rate rule) and α from 1.0 to 1.4, from TRIALS
noisy starts (default 8, seed 6) over 4 cycles under the run's foresight.
First, the walk's own searched z at (0°, V), if it has one, on the same starts.
Prints, per run, how many stayed up, their speed and their stride. Writes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family


def main() -> None:
    folder = Path(sys.argv[1])
    v = float(sys.argv[2]) if len(sys.argv) > 2 else 4.5
    v0 = float(sys.argv[3]) if len(sys.argv) > 3 else 4.0
    trials = int(sys.argv[4]) if len(sys.argv) > 4 else 8
    fam = load_family(folder, nthread=1)
    walk = json.loads((folder / "parameterize_predictor_corrector.json").read_text())["walk"]
    z0 = np.array(next(s["z"] for s in walk["samples"] if s["theta"] == [0.0, v0] and s["solved"]))
    starts = fam.noisy_starts(trials, np.random.default_rng([6, 7]))
    theta = (0.0, v)
    beta = fam.c_f / fam.f_star(v)

    def show(name: str, z: np.ndarray) -> None:
        _st, m = fam.run(theta, z, starts, 4)
        ok = m["survived"]
        sp = float(np.nanmean(m["speed"][ok])) if ok.any() else float("nan")
        rate = 2.0 / (fam.ref.duration * z[-1])
        print(
            f"{name}, α {z[-2]:.3f}, β {z[-1]:.3f}: {int(ok.sum())} of {trials} stayed up, "
            f"{sp:.2f} m/s, stride {sp / rate:.2f} m",
            flush=True,
        )

    own = [s["z"] for s in walk["samples"] if s["theta"] == [0.0, v]]
    if own:
        show("the walk's own z", np.array(own[-1]))
    for alpha in (1.0, 1.1, 1.2, 1.3, 1.4):
        z = z0.copy()
        z[-2], z[-1] = alpha, beta
        show("sweep", z)


if __name__ == "__main__":
    main()
