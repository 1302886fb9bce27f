"""One run-walk sample on other sets of noisy starts: why a validation reads 0 %.

    python scripts/parameterize/sample_starts.py FOLDER [INDEX] [KINDS]

FOLDER is a run skill folder with a plane walk checkpoint
(``parameterize_predictor_corrector.json``); INDEX the sample (default the last);
KINDS comma-separated start-set kinds (default 3,4: the walk's own check and
confirmation sets for that sample; other numbers are fresh sets). For each set
prints the validation rate (``RunFamily.validate``: 0 when the runs that stay up
miss ϕ* or v* on average by more than the tolerances), and each standing run's
speed and turn per step. Writes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.run_family import RunFamily, RunFamilyConfig

folder = Path(sys.argv[1])
d = json.loads((folder / "parameterize_predictor_corrector.json").read_text())
cfg = RunFamilyConfig.from_dict(d["meta"]["config"])
fam = RunFamily(folder, cfg, nthread=1)
samples = d["walk"]["samples"]
i = int(sys.argv[2]) if len(sys.argv) > 2 else len(samples) - 1
kinds = [int(k) for k in sys.argv[3].split(",")] if len(sys.argv) > 3 else [3, 4]
s = samples[i]
theta, z = tuple(s["theta"]), np.array(s["z"])
print(f"sample {i}: θ = {theta}, solved {s['solved']}, validation {s['validation']:.2f}")
for kind in kinds:
    starts = fam.noisy_starts(cfg.validation_trials, np.random.default_rng([cfg.seed, kind, i]))
    _, m = fam.run(theta, z, starts, cfg.validation_cycles)
    ok = m["survived"]
    print(
        f"  starts {kind}: rate {fam.point_rate(theta, m):.2f}, {ok.sum()} of {len(ok)} up; "
        f"speed {np.round(m['speed'][ok], 2)} m/s, turn {np.round(m['turn'][ok], 2)} °/step"
    )
