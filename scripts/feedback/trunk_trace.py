"""What the balanced run does before it falls (a measurement).

1. From the clean start, every 0.2 s: the deviation from the reference of
   root height, root velocity, and pelvis roll/pitch/yaw.
2. Each group of balance gains alone, from the clean start: cycles survived
   and the pelvis orientation after one cycle (the open loop is at the
   reference's own end state there).

The balance is :mod:`terrain_runner.feedback.balance` (the fixed loop). The
first loop's trace in docs/feedback.md ran with ``LEGACY=1`` in the scripts
of commit 65c3cab.

Usage: python scripts/feedback/trunk_trace.py RESULT.json
  e.g. python scripts/feedback/trunk_trace.py scripts/feedback/results/trunk_cma_v2.json
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation as R

from terrain_runner.feedback.balance import (
    BalanceGains,
    balance_reference,
    cycles_survived,
    simulate_balance,
)
from terrain_runner.feedback.train import load_setup

_, _, model, ref, _ = load_setup(Path("skills/run"))
bref = balance_reference(model, ref)
T, G, nq = bref.T, 20 * ref.K, model.nq


def euler(q_wxyz):
    return R.from_quat(np.asarray(q_wxyz)[..., [1, 2, 3, 0]]).as_euler("xyz", degrees=True)


def run(gains):
    fall, steps = simulate_balance(model, bref, gains, ref.start_state[None], G, return_steps=True)
    return cycles_survived(fall, G, bref)[0], steps["qpos"][0], steps["qvel"][0]


g = BalanceGains.from_vector(json.loads(Path(sys.argv[1]).read_text())["best"])
c, qpos, qvel = run(g)
for n in range(100, int(c * T), 100):  # after n steps
    t = n % T
    rs = ref.states[t]
    de = euler(qpos[n - 1, 3:7]) - euler(bref.pelvis_quat[t])
    dv = qvel[n - 1, :3] - rs[1 + nq : 1 + nq + 3]
    print(
        f"{n * bref.dt:5.2f} s  dz {qpos[n - 1, 2] - rs[3]:+.3f} m  dv ({dv[0]:+.2f}, {dv[1]:+.2f}, "
        f"{dv[2]:+.2f}) m/s  d(roll, pitch, yaw) ({de[0]:+5.1f}, {de[1]:+5.1f}, {de[2]:+5.1f}) deg"
    )
print(f"survived {c:.2f} cycles")
groups = {
    "all": BalanceGains.names(),
    "none": (),
    "trunk (stance hip)": ("k_roll", "k_pitch", "k_yaw"),
    "swing hip in the world": ("k_swing",),
    "foot placement": ("cd_x", "cv_x", "cd_y", "cv_y"),
    "chest": ("k_chest",),
    "lean": ("lean_v",),
    "knee and ankle": ("knee_z", "knee_vz", "ankle_vx", "ankle_vy", "ankle_z", "ankle_vz"),
}
for name, keep in groups.items():
    c, qpos, _ = run(BalanceGains(**{k: getattr(g, k) for k in keep}))
    print(
        f"{name:24s} {c:5.2f} cycles; pelvis (roll, pitch, yaw) after one cycle {np.round(euler(qpos[T - 1, 3:7]), 1)} deg"
    )
