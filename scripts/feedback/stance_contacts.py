"""Where the run reference's feet lose contact during stance (a measurement).

For one cycle of a tracked run, per foot: the stance (first to last contact
step) and every gap inside it, in ms, from `sim_contacts` in tracking.npz.

Usage: python scripts/feedback/stance_contacts.py [FOLDER]   (default skills/run)
"""

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.tracking import artifact

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "skills/run")
metrics = json.loads((folder / "skill.json").read_text())["stages"]["track"]["metrics"]
F = 50  # 0.1 s fragments of 2 ms steps
i0, K = int(metrics["cycle_start_fragment"]), int(metrics["cycle_fragments"])
con = artifact.load_tracking(folder)["sim_contacts"][i0 * F : (i0 + K) * F + 1]
for foot in skeleton.FOOT_BODIES:
    c = con[:, skeleton.BODY_NAMES.index(foot)].astype(bool)
    on = np.flatnonzero(c)
    first, last = on[0], on[-1]
    inside = c[first : last + 1]
    edges = np.flatnonzero(np.diff(inside.astype(int)))
    gaps = [int(edges[k + 1] - edges[k]) * 2 for k in range(0, len(edges) - 1, 2)]
    print(
        f"{foot}: stance {(last - first + 1) * 2} ms (steps {first}-{last}); "
        f"gaps inside it: {gaps or 'none'} ms"
    )
