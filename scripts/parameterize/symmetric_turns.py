"""Do right turns hold as the left turns do? A short walk of the run family, and each
solved left turn against its mirror image on the same fresh noisy starts.

    python scripts/parameterize/symmetric_turns.py FOLDER TRIALS [PHI,V ...]

FOLDER is a run skill folder with a learned law (for example a copy of
``skills/run`` learned again with ``feedback: {symmetric: true}``). The walk
(:func:`~terrain_runner.parameterize.continuation.continue_plane`, the recipe's
settings) covers only the lattice points given (default: ϕ ∈ {0°, 2°} ×
v ∈ {3.5, 4.0} m/s), in a checkpoint under ``out/``; the folder is not written.
Then each solved left turn's z, and its mirror (a_r and a_l swapped) at −ϕ, run
from TRIALS fresh noisy starts (seed 11) for 6 cycles under the run's foresight.
Prints, per point, the share that stays up and the speed and turn they hold,
and the law's half-cycle difference ‖M_k − M_{k+K/2}‖ / ‖M_k‖.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.continuation import continue_plane
from terrain_runner.parameterize.run_family import mirror_z
from terrain_runner.parameterize.train import load_family


def main() -> None:
    folder = Path(sys.argv[1]).resolve()
    trials = int(sys.argv[2]) if len(sys.argv) > 2 else 24
    points = [tuple(float(x) for x in a.split(",")) for a in sys.argv[3:]] or [
        (0.0, 3.5), (0.0, 4.0), (2.0, 3.5), (2.0, 4.0)
    ]  # fmt: skip
    fam = load_family(folder)
    h = fam.K // 2
    M = fam.policy.M
    diff = [np.linalg.norm(M[k] - M[k + h]) / np.linalg.norm(M[k]) for k in range(h)]
    print("‖M_k − M_{k+K/2}‖ / ‖M_k‖:", ", ".join(f"{d:.2f}" for d in diff), flush=True)
    out = Path("out") / f"symmetric_turns_{folder.name}.json"
    out.parent.mkdir(exist_ok=True)
    t0 = time.process_time()
    walk = continue_plane(
        fam, "predictor-corrector", out, lattice=[fam.theta0, *points],
        progress=lambda m: print(m, flush=True),
    )  # fmt: skip
    print(f"walk: {time.process_time() - t0:.0f} core-s in this process", flush=True)
    starts = fam.noisy_starts(trials, np.random.default_rng([11, 7]))
    rows = []
    for s in walk.solved:
        if s.theta[0] <= 0:
            continue
        for sign in (1, -1):
            theta = (sign * s.theta[0], s.theta[1])
            z = np.array(s.z) if sign > 0 else mirror_z(np.array(s.z), fam.m)
            _st, m = fam.run(theta, z, starts, 6)
            ok = m["survived"]
            row = {
                "phi_deg": theta[0], "v_mps": theta[1], "stay_up": float(ok.mean()),
                "held": fam.point_rate(theta, m),
                "speed_mps": float(np.nanmean(m["speed"][ok])) if ok.any() else None,
                "turn_deg": float(np.nanmean(m["turn"][ok])) if ok.any() else None,
            }  # fmt: skip
            rows.append(row)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
