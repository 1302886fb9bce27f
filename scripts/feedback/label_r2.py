# Measurement script of docs/feedback.md (run from the repository root).
import sys

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import ClosedLoop, run_reference
from terrain_runner.feedback.guided import GuidedConfig, GuidedLearner
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.motion import quat
from terrain_runner.tracking.track import scene_model

m = scene_model("flat")
ref = run_reference("skills/run", cycle_start=0, cycle_fragments=8, F=50, dt=m.opt.timestep)
s = DEFAULT_STRUCTURES["run"]
cl = ClosedLoop(m, ref, s)
G = GuidedLearner(
    cl,
    ref.start_state,
    GuidedConfig(
        states=int(sys.argv[1]),
        samples=64,
        lookahead=2,
        label="linear",
        eval_starts=2,
        eval_fragments=2,
    ),
    FeedbackPolicy.zero(s),
)
for _ in range(int(sys.argv[2])):
    G.step()
X = np.concatenate(G.X)
Y = np.concatenate(G.Y)
K = np.concatenate(G.K_labels)
S = np.concatenate(G.S_labels)
nq, nv = m.nq, m.nv


def full_features(states, k):
    out = []
    for st, kk in zip(states, k, strict=True):
        r = ref.states[kk * ref.F]
        q, v = st[1 : 1 + nq].copy(), st[1 + nq :].copy()
        qr, vr = r[1 : 1 + nq].copy(), r[1 + nq :].copy()
        # remove heading: rotate root quat & lin vel to the frame heading
        for qq, vv in ((q, v), (qr, vr)):
            yaw = cl.frame_heading
            qq[3:7] = quat.mul(quat.yaw_quat(-yaw), qq[3:7])
            c, sn = np.cos(-yaw), np.sin(-yaw)
            x, y = vv[0], vv[1]
            vv[0], vv[1] = c * x - sn * y, sn * x + c * y
            qq[0:2] = 0
        if ref.stance[kk] == 1:
            q, v, qr, vr = (
                skeleton.mirror_qpos(q),
                skeleton.mirror_qvel(v),
                skeleton.mirror_qpos(qr),
                skeleton.mirror_qvel(vr),
            )
        dq = np.zeros(nv)
        mujoco.mj_differentiatePos(m, dq, 1.0, qr, q)
        out.append(np.concatenate([dq[2:], (v - vr)]))
    return np.array(out)


XF = full_features(S, K)
XF = XF / XF.std(0).clip(1e-6)


def cv_r2(X, Y, lam):
    n = len(X)
    idx = np.random.default_rng(0).permutation(n)
    half = n // 2
    tr, te = idx[:half], idx[half:]
    Xa = np.hstack([X, np.ones((n, 1))])
    R = lam * np.eye(Xa.shape[1])
    R[-1, -1] = 0
    W = np.linalg.solve(Xa[tr].T @ Xa[tr] + R, Xa[tr].T @ Y[tr])
    res = Y[te] - Xa[te] @ W
    return 1 - res.var(0).sum() / Y[te].var(0).sum()


for lam in (1, 10, 30, 100):
    print(
        "lam",
        lam,
        "12-dim held-out R2",
        round(cv_r2(X, Y, lam), 3),
        f" full-state ({XF.shape[1]}) held-out R2",
        round(cv_r2(XF, Y, lam), 3),
        "n",
        len(X),
    )
