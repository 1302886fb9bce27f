"""The skill's own controller (z = 0) at other obstacle heights, with the jump's two on-top windows.

    python scripts/parameterize/base_at_heights.py jump 0.1,0.21,0.26,0.31,0.36,0.41

Success on 40 noisy starts (seed 0) with the task check's window of 0.1 s (the
old one) and of 0.3 s (the current one). No parameterization is applied.
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.train import load_family
from terrain_runner.tasks import JumpTask

skill = sys.argv[1] if len(sys.argv) > 1 else "jump"
heights = [float(h) for h in (sys.argv[2] if len(sys.argv) > 2 else "0.21,0.26,0.31").split(",")]
f = load_family(Path("skills") / skill)
starts = f.noisy_starts(40, np.random.default_rng(0))
saved = JumpTask.ON_TOP_WINDOW_S  # the closed-loop check's window
for window in (0.1, 0.3):
    JumpTask.ON_TOP_WINDOW_S = window
    rates = [f"{h:g} m {f.simulate(h, f.zero()[None], starts)['ok'].mean():.1%}" for h in heights]
    print(f"window {window:g} s: " + ", ".join(rates))
JumpTask.ON_TOP_WINDOW_S = saved
