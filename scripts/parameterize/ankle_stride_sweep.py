"""Does a stance-ankle offset lengthen the run's stride? A sweep at one speed, the step rate held to f*.

    python scripts/parameterize/ankle_stride_sweep.py FOLDER [V] [FROM_V] [TRIALS]

FOLDER is a run skill folder whose recipe adds ``stance_ankle`` to the
family's actions (``parameterize: {actions: [stance_ankle]}``) and whose walk
checkpoint holds a solved straight centre at FROM_V m/s (default 4.0) of the
law's own action set. That z, with zero ankle entries, runs at θ = (0°, V)
(default 4.5 m/s) with β = c_f/f*(V) and α = 1, and then with the stance
ankle's pitch offset (rad, both half cycles) from −0.2 to 0.2, from TRIALS
noisy starts (default 8, seed 6) over 4 cycles under the run's foresight.
Prints, per run, how many stayed up, their speed and their stride. Writes nothing.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family


def main() -> None:
    folder = Path(sys.argv[1])
    v = float(sys.argv[2]) if len(sys.argv) > 2 else 4.5
    v0 = float(sys.argv[3]) if len(sys.argv) > 3 else 4.0
    trials = int(sys.argv[4]) if len(sys.argv) > 4 else 8
    fam = load_family(folder, nthread=2)
    if "stance_ankle" not in fam.cfg.actions:
        sys.exit(f"{folder}: its recipe's parameterize.actions has no stance_ankle")
    walk = json.loads((folder / "parameterize_predictor_corrector.json").read_text())["walk"]
    z_law = np.array(next(s["z"] for s in walk["samples"] if s["theta"] == [0.0, v0] and s["solved"]))
    m0 = (len(z_law) - 2) // 2
    m, extra = fam.m, fam.m - m0
    pitch = m0 + fam.cfg.actions.index("stance_ankle") * 3 + 1  # the ball joint's y axis
    z0 = fam.zero()
    z0[:m0], z0[m : m + m0] = z_law[:m0], z_law[m0 : 2 * m0]
    z0[-2], z0[-1] = 1.0, fam.c_f / fam.f_star(v)
    starts = fam.noisy_starts(trials, np.random.default_rng([6, 7]))
    theta = (0.0, v)
    print(f"θ = (0°, {v} m/s), f* {fam.f_star(v):.2f} steps/s, β {z0[-1]:.3f}; {extra} ankle entries")
    for off in (0.0, -0.2, -0.1, 0.1, 0.2):
        z = z0.copy()
        z[pitch] = z[m + pitch] = off
        t = time.perf_counter()
        _st, meas = fam.run(theta, z, starts, 4)
        ok = meas["survived"]
        sp = float(np.nanmean(meas["speed"][ok])) if ok.any() else float("nan")
        rate = 2.0 / (fam.ref.duration * z[-1])
        print(
            f"ankle pitch {off:+.2f} rad: {int(ok.sum())} of {trials} stayed up, "
            f"{sp:.2f} m/s, stride {sp / rate:.2f} m ({time.perf_counter() - t:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
