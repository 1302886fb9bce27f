# Measurement script of docs/parameterize.md (run from the repository root).
"""The skill's own law (z = 0) at other obstacle heights, alone and under the recipe's foresight.

    python scripts/parameterize/base_foresight_heights.py drop-roll 0.9,1.2,1.5,1.8,2.0 [TRIALS]

For each height: the share of TRIALS (default 40) noisy starts (seed [0, 7], the
grid evaluation's) that do the skill's task, with the law alone and with the
law under the recipe's ``feedback.foresight``, and the task criteria of the
latter. No family is applied: this is how far the base controller reaches
before any continuation. Writes nothing.
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family

skill = sys.argv[1]
heights = [float(h) for h in sys.argv[2].split(",")]
trials = int(sys.argv[3]) if len(sys.argv) > 3 else 40
f = load_family(Path("skills") / skill)
fcfg = f.setup.foresight_config()
if fcfg is None:
    sys.exit(f"{skill}: its recipe sets no feedback.foresight")
starts = f.noisy_starts(trials, np.random.default_rng([0, 7]))
z = f.zero()
for h in heights:
    law = f.simulate(h, z[None], starts)["ok"][0]
    ok, st = f.run_foresight(h, z, starts, fcfg)
    print(
        f"h = {h:g} m: law alone {law.mean():.0%}, under foresight {ok.mean():.0%} "
        f"({st.physics_per_step:.1f} simulations a step)",
        flush=True,
    )
