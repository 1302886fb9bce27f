"""What the balanced run does before it falls (a measurement).

1. From the clean start, every 0.2 s: the deviation from the reference of
   root height, CoM-free root velocity, and pelvis roll/pitch/yaw.
2. Each group of balance gains alone, from the clean start: cycles survived
   and the pelvis orientation after one cycle (the open loop is at the
   reference's own end state there).

Usage: python scripts/feedback/trunk_trace.py RESULT.json
  e.g. python scripts/feedback/trunk_trace.py scripts/feedback/results/trunk_cma_world.json
"""

import json
import sys
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation as R

sys.path.insert(0, str(Path(__file__).parent))
gains_file = sys.argv[1]
sys.argv = sys.argv[:1]
import trunk_run as tr  # noqa: E402

G = np.array(json.loads(Path(gains_file).read_text())["best"])
_step = mujoco.mj_step
record = {"trace": False, "n": 0, "end": None}


def logged_step(m, d):
    _step(m, d)
    record["n"] += 1
    n = record["n"]
    t = n % tr.T
    e = R.from_quat(tr.q_xyzw(d.qpos[3:7])).as_euler("xyz", degrees=True)
    if n == tr.T:
        record["end"] = e
    if record["trace"] and t % 100 == 0:
        er = tr.ref_pel[t].as_euler("xyz", degrees=True)
        rs = tr.ref.states[t]
        rv = rs[1 + m.nq : 1 + m.nq + 3]
        v = d.qvel[:3]
        de = e - er
        print(
            f"{n * tr.dt:5.2f} s  dz {d.qpos[2] - rs[3]:+.3f} m  dv ({v[0] - rv[0]:+.2f}, "
            f"{v[1] - rv[1]:+.2f}, {v[2] - rv[2]:+.2f}) m/s  d(roll, pitch, yaw) "
            f"({de[0]:+5.1f}, {de[1]:+5.1f}, {de[2]:+5.1f}) deg"
        )


tr.mujoco.mj_step = logged_step
record["trace"] = True
print(f"survived {tr.simulate(tr.ref.start_state, G):.2f} cycles")
record["trace"] = False
groups = {
    "all": range(len(G)),
    "none": [],
    "trunk (stance hip)": [0, 1, 2],
    "swing hip in the world": [3],
    "foot placement": [4, 5, 6, 7],
    "chest": [8],
    "lean": [9],
    "knee and ankle": [10, 11, 12, 13],
}
for name, idx in groups.items():
    g = np.zeros_like(G)
    g[list(idx)] = G[list(idx)]
    record["n"] = 0
    c = tr.simulate(tr.ref.start_state, g)
    print(f"{name:24s} {c:5.2f} cycles; pelvis (roll, pitch, yaw) after one cycle {np.round(record['end'], 1)} deg")
