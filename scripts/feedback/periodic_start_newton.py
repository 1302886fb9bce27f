# Measurement script of docs/feedback.md (run from the repository root).
import time

import mujoco
import numpy as np

from terrain_runner.feedback.closedloop import run_reference
from terrain_runner.motion import quat
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.tracking.track import scene_model

m = scene_model("flat")
ref = run_reference("skills/run", cycle_start=0, cycle_fragments=8, F=50, dt=m.opt.timestep)
ctrl = ref.ctrl.reshape(-1, m.nu)
r = BatchRollout(m, nthread=2)
nq, nv = m.nq, m.nv
FREE = [0, 1, 5]  # tangent dims fixed by symmetry: x, y, yaw (world z rotation ~ local? use world)


def cycle(states):
    """Fragment-wise rollout of one cycle (as the reference is simulated)."""
    s = states
    for k in range(ref.K):
        s = r.rollout(s, ref.ctrl[k][None].repeat(len(s), 0)).end_state
    return s


def canon(s_end, s0):
    """Translate/rotate s_end so its root x,y and yaw match s0."""
    out = s_end.copy()
    q = out[:, 1 : 1 + nq]
    v = out[:, 1 + nq :]
    y0 = quat.yaw(s0[None, 4:8])[0]
    y1 = quat.yaw(q[:, 3:7])
    d = y0 - y1
    q[:, 3:7] = quat.mul(quat.yaw_quat(d), q[:, 3:7])
    c, sn = np.cos(d), np.sin(d)
    vx, vy = v[:, 0].copy(), v[:, 1].copy()
    v[:, 0] = c * vx - sn * vy
    v[:, 1] = sn * vx + c * vy
    q[:, 0:2] = s0[1:3]
    out[:, 0] = s0[0]
    return out


def tangent(sa, sb):
    """sb - sa in tangent coordinates (2 nv)."""
    dq = np.zeros(nv)
    mujoco.mj_differentiatePos(m, dq, 1.0, sa[1 : 1 + nq], sb[1 : 1 + nq])
    return np.concatenate([dq, sb[1 + nq :] - sa[1 + nq :]])


def apply(s, d):
    out = s.copy()
    q = out[1 : 1 + nq].copy()
    mujoco.mj_integratePos(m, q, d[:nv], 1.0)
    out[1 : 1 + nq] = q
    out[1 + nq :] += d[nv:]
    return out


def residual(s0):
    e = canon(cycle(s0[None]), s0)[0]
    return tangent(s0, e)


def world_yaw_dim():
    return None


s = ref.start_state.copy()
keep = [i for i in range(2 * nv) if i not in (0, 1)]  # x, y positions fixed; yaw handled by canon
res = residual(s)
print("start residual", np.linalg.norm(res), "com-ish v", np.round(res[nv : nv + 3], 3))
eps = 1e-4
for it in range(8):
    t = time.time()
    P = np.stack([apply(s, eps * np.eye(2 * nv)[i]) for i in keep])
    E = canon(cycle(P), s)  # note canon to s (the base), fine for small eps
    base = canon(cycle(s[None]), s)[0]
    J = np.stack(
        [(tangent(s, E[j]) - tangent(s, base)) / eps for j in range(len(keep))], axis=1
    )  # (2nv, len(keep))
    r0 = tangent(s, base)
    # solve (J - I_keep) d = -r0 in least squares
    eye = np.eye(2 * nv)[:, keep]
    A = J - eye
    d, *_ = np.linalg.lstsq(A, -r0, rcond=1e-6)
    best = None
    for alpha in (1.0, 0.5, 0.25, 0.1):
        dd = np.zeros(2 * nv)
        dd[keep] = alpha * d
        sn = apply(s, dd)
        rn = residual(sn)
        if best is None or np.linalg.norm(rn) < best[0]:
            best = (np.linalg.norm(rn), sn, alpha)
    print(
        it,
        "residual",
        round(best[0], 5),
        "alpha",
        best[2],
        "step",
        round(np.linalg.norm(d), 4),
        round(time.time() - t, 1),
        flush=True,
    )
    if best[0] < np.linalg.norm(residual(s)):
        s = best[1]
    else:
        print("no progress")
        break
np.save("/tmp/fixed_start.npy", s)
res = residual(s)
print("final v residual", np.round(res[nv : nv + 6], 4), "joint pos resid", np.abs(res[6:nv]).max())
