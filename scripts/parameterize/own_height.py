"""The walk's first sample (the skill's own height) on 100 fresh noisy starts, against z = 0.

    python scripts/parameterize/own_height.py drop-roll

The starts are the grid evaluation's (seed [0, 7]), which no search saw.
"""

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family

folder = Path("skills") / (sys.argv[1] if len(sys.argv) > 1 else "drop-roll")
f = load_family(folder)
s = json.loads((folder / "parameterize_predictor_corrector.json").read_text())["walk"]["samples"][0]
starts = f.noisy_starts(100, np.random.default_rng([0, 7]))
for name, z in (("searched z", np.array(s["z"])), ("z = 0", f.zero())):
    ok, ep = f.episode(f.h0, z, starts)
    crit = f.variant(f.h0, int(f.frames(z[-3:-2])[0])).task.check(ep)[1]
    u, v = f.uv(z)
    print(
        f"{name:10s} at h = {f.h0:g} m: {ok.mean():.0%} "
        f"({', '.join(f'{k} {x.mean():.0%}' for k, x in crit.items())}); u_h {u:.2f} m, v_h {v:.2f} m/s"
    )
