"""How the last samples of a walk do, criterion by criterion, on 30 noisy starts.

    python scripts/parameterize/failed_sample.py jump 1

For each of the walk's last N samples: success, the task check's criteria,
E_c, the end tilt error of each trial (degrees from the reference's end
tilt) and the sample's α, β, Δu, Δv.
"""

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.motion import quat
from terrain_runner.parameterize.train import load_family
from terrain_runner.sim.simulation import split_state

skill, last = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1
folder = Path("skills") / skill
f = load_family(folder, nthread=1)
walk = json.loads((folder / "parameterize_predictor_corrector.json").read_text())["walk"]
starts = f.noisy_starts(30, np.random.default_rng(5))
for s in walk["samples"][-last:]:
    z, h = np.array(s["z"]), s["theta"]
    ok, ep = f.episode(h, z, starts)
    task = f.variant(h, int(f.frames(z[-3:-2])[0])).task
    crit = {k: round(float(v.mean()), 2) for k, v in task.check(ep)[1].items()}
    _, q, _ = split_state(f.base_model, ep.end_state)
    tilt = quat.to_rotvec(task._tilt(q[:, 3:7]))
    err = np.degrees(np.linalg.norm(tilt - task.ref_end_tilt, axis=1))
    print(
        f"h={h:.3f} solved={s['solved']} success={ok.mean():.0%} {crit} "
        f"E_c={f.contact_term(task, ep).mean():.3f} m; alpha={z[-4]:.2f} beta={z[-3]:.2f} "
        f"du={z[-2]:.2f} dv={z[-1]:.2f}"
    )
    print(f"  end tilt error of the failed trials (deg): {np.round(np.sort(err[~ok]), 0)}")
