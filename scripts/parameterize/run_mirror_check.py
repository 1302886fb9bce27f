"""Right turns of the run family: the mirrored z, and the mirrored z on the law's other half cycle.

    python scripts/parameterize/run_mirror_check.py [TRIALS] [PHI,V ...]

For each right turn (ϕ < 0) it runs the family's interpolant from TRIALS noisy
starts (the grid evaluation's draws, seed 0) for 10 cycles, two ways:

- ``swap``: the family as built: the left turn's z with a_r and a_l swapped;
- ``half``: the same z, and every fragment k gets the law of fragment
  k + K/2 (M_{k+K/2}, â_{k+K/2}), the exact mirror if the reference were
  left/right symmetric (the learned per-fragment laws are not).

It prints each one's share of runs that stay up, speed and turn, and the
relative difference ‖M_k − M_{k+K/2}‖ / ‖M_k‖ of the laws. Writes nothing.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.model import family_model, plane_rbf
from terrain_runner.parameterize.train import load_family

RUN = Path(__file__).resolve().parents[2] / "skills" / "run"


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    points = [tuple(float(x) for x in a.split(",")) for a in sys.argv[2:]] or [
        (-2.0, 4.0), (-4.0, 3.5), (-2.0, 3.5)
    ]  # fmt: skip
    fam = load_family(RUN)
    K, h = fam.K, fam.K // 2
    M = fam.policy.M
    diff = [np.linalg.norm(M[k] - M[k + h]) / np.linalg.norm(M[k]) for k in range(h)]
    print("‖M_k − M_{k+K/2}‖ / ‖M_k‖:", ", ".join(f"{d:.2f}" for d in diff))
    th, Z, _ = family_model(RUN, fam.dim)
    pred = plane_rbf(th, Z, (fam.cfg.grid[1], fam.cfg.grid[0]))
    starts = fam.noisy_starts(trials, np.random.default_rng([0, 7]))
    order = (np.arange(K) + h) % K
    half_policy = dataclasses.replace(
        fam.policy,
        M=tuple(M[i] for i in order),
        a_hat=np.array(fam.policy.a_hat)[order],
    )
    for theta in points:
        z = fam.clip(pred(np.array(theta))[0], theta)
        for name in ("swap", "half"):
            base = fam.policy
            if name == "half":
                fam.policy = half_policy
            try:
                _st, m = fam.run(theta, z, starts, 10)
            finally:
                fam.policy = base
            ok = m["survived"]
            sp = np.nanmean(m["speed"][ok]) if ok.any() else float("nan")
            tu = np.nanmean(m["turn"][ok]) if ok.any() else float("nan")
            print(
                f"ϕ={theta[0]:g}° v={theta[1]:g} m/s {name}: {ok.mean():.0%} stay up 10 cycles, "
                f"{sp:.2f} m/s, {tu:.2f}° a step",
                flush=True,
            )


if __name__ == "__main__":
    main()
