"""The run family's f*-rule guess along the speed axis: does the stride change with speed?

    python scripts/parameterize/stride_guess.py FOLDER [TRIALS] [V ...]

For each v* (default 2.0, 2.5, ..., 5.0 m/s) the family's own starting z at
θ = (0°, v*) (``RunFamily.guess``: β = c_f/f*, and γ from the stride bases'
speeds, or α where the folder has none), with no offsets, runs from TRIALS
noisy starts (default 12, seed 6) over 6 cycles under the run's foresight.
Prints who stayed up, their speed, step rate and step length, and the
least-squares l(v) over the runs that stayed up. Writes nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family


def main() -> None:
    folder = Path(sys.argv[1])
    trials = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    speeds = [float(v) for v in sys.argv[3:]] or list(np.arange(2.0, 5.01, 0.5))
    fam = load_family(folder, nthread=2)
    starts = fam.noisy_starts(trials, np.random.default_rng([6, 9]))
    print("| v* (m/s) | γ | α | β | stayed up | speed (m/s) | step rate (steps/s) | step (m) |")
    print("|---|---|---|---|---|---|---|---|")
    v_all, l_all = [], []
    for v in speeds:
        z = fam.guess((0.0, v))
        _st, m = fam.run((0.0, v), z, starts, 6)
        ok = m["survived"]
        rate = fam.c_f / z[-1]
        sp = m["speed"][ok]
        v_all.extend(sp)
        l_all.extend(sp / rate)
        mean = f"{np.mean(sp):.2f}" if ok.any() else "-"
        step = f"{np.mean(sp) / rate:.2f}" if ok.any() else "-"
        print(
            f"| {v:g} | {fam.gamma(z):.3f} | {z[-2]:.3f} | {z[-1]:.3f} | {int(ok.sum())} of {trials} "
            f"| {mean} | {rate:.2f} | {step} |",
            flush=True,
        )
    if len(v_all) > 1:
        v_all, l_all = np.array(v_all), np.array(l_all)
        a, b = np.polyfit(v_all, l_all, 1)
        resid = l_all - (a * v_all + b)
        r2 = 1.0 - (resid**2).sum() / ((l_all - l_all.mean()) ** 2).sum()
        print(f"l(v) = {a:.3f} v + {b:.3f} m, R² {r2:.3f}, over {len(v_all)} runs")


if __name__ == "__main__":
    main()
