"""The run's open loop plus SIMBICON-style balance (a measurement).

The balance is the package's, :mod:`terrain_runner.feedback.balance` (its
docstring describes the law and the variants measured and dropped). This
prints 20-cycle survival from the harness's noisy starts, seed 0.

Usage: python scripts/feedback/trunk_run.py TRIALS NOISE (GAINS… | RESULT.json)

GAINS are in the order of BalanceGains' fields (missing trailing ones are
0); RESULT.json is a trunk_cma.py result, whose ``best`` is used at full
precision.

Environment: RUN_FOLDER=another tracked run (default skills/run);
VARIANT=a contact-model variant of contact_variant.py; CYCLES_JSON=file for
the per-trial cycles (plot_run_cycles.py). The first loop and the variants
(LEGACY, EXACTV, FACING, SEAM, SYNC, CONTROL) ran in
``git show 65c3cab:scripts/feedback/trunk_run.py``.
"""

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.feedback.balance import (
    BalanceGains,
    balance_reference,
    cycles_survived,
    simulate_balance,
)
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.train import load_setup

if os.environ.get("VARIANT"):  # a contact-model variant (contact_variant.py)
    sys.path.insert(0, str(Path(__file__).parent))
    import contact_variant

    contact_variant.apply(os.environ["VARIANT"])
RUN_FOLDER = Path(os.environ.get("RUN_FOLDER", "skills/run"))
CYCLES = 20


def load_gains(args: list[str]) -> BalanceGains:
    if args[0].endswith(".json"):
        return BalanceGains.from_vector(json.loads(Path(args[0]).read_text())["best"])
    return BalanceGains.from_vector([float(x) for x in args])


if __name__ == "__main__":
    n, noise = int(sys.argv[1]), float(sys.argv[2])
    gains = load_gains(sys.argv[3:])
    _, _, model, ref, _ = load_setup(RUN_FOLDER)
    bref = balance_reference(model, ref)
    rng = np.random.default_rng(0)
    starts = _noisy_starts(model, ref, n, rng, noise) if noise > 0 else ref.start_state[None]
    t0 = time.time()
    G = CYCLES * ref.K
    cyc = cycles_survived(simulate_balance(model, bref, gains, starts, G), G, bref)
    g = gains.to_vector().tolist()
    if os.environ.get("CYCLES_JSON"):  # per-trial cycles, for plot_run_cycles.py
        Path(os.environ["CYCLES_JSON"]).write_text(
            json.dumps({"noise": noise, "gains": g, "cycles": cyc.tolist()})
        )
    print(
        f"gains {g} noise {noise}: median {np.median(cyc):.2f} cycles, "
        f"20-cycle {np.mean(cyc >= CYCLES) * 100:.0f} %, {time.time() - t0:.1f} s",
        np.round(cyc, 2)
        if len(cyc) <= 20
        else f"quartiles {np.round(np.percentile(cyc, [25, 75]), 2)}",
    )
