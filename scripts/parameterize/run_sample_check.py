"""Walk samples of the run family on fresh noisy starts: who stays up, at what speed and turn.

    python scripts/parameterize/run_sample_check.py [TRIALS] [PHI,V ...]

Runs each named sample's own z (from the committed walk checkpoint; default
the fast left turns (4°, 4.5), (4°, 4.25) and (2°, 4.5) m/s) from TRIALS
noisy starts (seed 11) for 6 cycles, and prints the share that stays up and
each run's speed and turn per step after its first cycle. Writes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family

RUN = Path(__file__).resolve().parents[2] / "skills" / "run"


def main() -> None:
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 6
    want = [[float(x) for x in a.split(",")] for a in sys.argv[2:]] or [
        [4.0, 4.5], [4.0, 4.25], [2.0, 4.5]
    ]  # fmt: skip
    fam = load_family(RUN)
    walk = json.loads((RUN / "parameterize_predictor_corrector.json").read_text())["walk"]
    starts = fam.noisy_starts(trials, np.random.default_rng(11))
    for s in walk["samples"]:
        if s["theta"] not in want:
            continue
        _st, m = fam.run(tuple(s["theta"]), np.array(s["z"]), starts, 6)
        print(
            f"θ=({s['theta'][0]:g}°, {s['theta'][1]:g} m/s) sample {s['order']}: "
            f"{m['survived'].mean():.0%} stay up; speed {np.round(m['speed'], 2)} m/s; "
            f"turn {np.round(m['turn'], 2)}° a step (mean {np.nanmean(m['turn']):.2f})",
            flush=True,
        )


if __name__ == "__main__":
    main()
