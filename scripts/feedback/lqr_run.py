"""Periodic LQR for the run on linear models fitted from rollouts (a measurement).

The run's reference cycle is cut into segments of ``c`` physics steps. Per
segment j, a linear model δx' = A_j δx + B_j u + c_j of the full state
deviation (tangent-space qpos without root x/y, and qvel) is fitted by ridge
regression to rollouts from noisy starts with random action offsets u of the
policy's actions; the periodic Riccati recursion (the affine term as a
constant state) gives one gain per segment, u = -K_j [δx; 1]. Each iteration
adds rollouts under the current gains and refits (local models on the
closed-loop state distribution). Prints open-loop and LQR survival over
20 cycles from the harness's noisy starts, scaled by NOISE.

Usage: [REF=cycle.npz] python scripts/feedback/lqr_run.py C R ITERS NOISE [EXTRA_ACTIONS]
  e.g. python scripts/feedback/lqr_run.py 50 10 3 1.0 stance_knee,stance_ankle
"""

import dataclasses
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.policy import delta_ctrl_batch
from terrain_runner.feedback.train import load_setup
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout

folder = Path("skills/run")
NS = float(sys.argv[4]) if len(sys.argv) > 4 else 1.0
c = int(sys.argv[1])
rr = float(sys.argv[2])
iters = int(sys.argv[3]) if len(sys.argv) > 3 else 4
skill, track, model, ref, setup = load_setup(folder)

if os.environ.get("REF"):  # a reference cycle of its own: an npz with ctrl (K, F, nu) and states
    with np.load(os.environ["REF"], allow_pickle=False) as z:
        ref = dataclasses.replace(ref, ctrl=z["ctrl"], states=z["states"])
S = setup.structure

EXTRA = tuple(a for a in (sys.argv[5].split(",") if len(sys.argv) > 5 else []) if a)
if EXTRA:
    S = dataclasses.replace(S, actions=S.actions + EXTRA)
K, F = ref.K, ref.F
T = K * F
J = T // c
nq, nv, m = model.nq, model.nv, S.m
print("actions", S.actions, m)
u_ref = ref.ctrl.reshape(T, -1)
stance = ref.stance[(np.arange(J) * c) // F]
xr = ref.states[np.arange(J) * c]
roll = BatchRollout(model)
cs = contact_sensor_slice(model)
cols = np.arange(cs.start, cs.stop)
bad_b = np.array([b not in skeleton.FOOT_BODIES for b in skeleton.BODY_NAMES])
Z0 = np.zeros((1, m, S.n(0)))


def dx(states, j):
    r = xr[j % J]
    out = np.empty((len(states), 2 * nv - 2))
    d = np.empty(nv)
    for i, s in enumerate(states):
        mujoco.mj_differentiatePos(model, d, 1.0, r[1 : 1 + nq], s[1 : 1 + nq])
        out[i, : nv - 2] = d[2:]
        out[i, nv - 2 :] = s[1 + nq :] - r[1 + nq :]
    return out


def step(st, j, u):
    """Simulate segment j from states st with actions u (right-stance frame)."""
    jj = j % J
    left = np.full(len(st), stance[jj] == 1)
    da = delta_ctrl_batch(S, Z0, u, np.zeros((len(st), S.n(0))), 0, left, model.nu)
    ctrl = u_ref[jj * c : (jj + 1) * c][None] + da[:, None, :]
    res = roll.rollout(st, ctrl)
    con = res.sensordata[:, :, cols] > 0
    bad = con[:, :, bad_b].any(2) | (res.qpos[:, :, 2] < 0.5) | res.failed[:, None]
    return res.end_state, ~bad.any(1)


def run(policy, n, G, amp, seed, collect=False):
    rng = np.random.default_rng(seed)
    st = _noisy_starts(model, ref, n, np.random.default_rng(seed), NS)
    data = {j: ([], [], []) for j in range(J)}
    alive = np.ones(n, bool)
    surv = np.zeros(n)
    for g in range(G):
        ids = np.flatnonzero(alive)
        if not len(ids):
            break
        j = g % J
        x = dx(st[ids], j)
        u = np.zeros((len(ids), m)) if policy is None else policy(x, j)
        if amp:
            u = u + rng.uniform(-amp, amp, u.shape)
        u = np.clip(u, -0.3, 0.3)
        e, ok = step(st[ids], j, u)
        if collect:
            data[j][0].append(x[ok])
            data[j][1].append(u[ok])
            data[j][2].append(dx(e[ok], j + 1))
        st[ids[ok]] = e[ok]
        alive[ids[~ok]] = False
        surv[ids[ok]] += 1
    return data, surv * c / T


def fit(datas, ridge):
    A, B = [], []
    for j in range(J):
        X = np.concatenate([np.concatenate(d[j][0]) for d in datas if d[j][0]])
        U = np.concatenate([np.concatenate(d[j][1]) for d in datas if d[j][1]])
        Y = np.concatenate([np.concatenate(d[j][2]) for d in datas if d[j][2]])
        Z = np.hstack([X, U, np.ones((len(X), 1))])
        sc = Z.std(0) + 1e-6
        sc[-1] = 1
        Zs = Z / sc
        n = len(Z)
        W = np.linalg.solve(Zs.T @ Zs + ridge * n * np.eye(Z.shape[1]), Zs.T @ Y) / sc[:, None]
        nx = X.shape[1]
        Aa = np.zeros((nx + 1, nx + 1))
        Aa[:nx, :nx] = W[:nx].T
        Aa[:nx, nx] = W[-1]
        Aa[nx, nx] = 1
        Ba = np.zeros((nx + 1, m))
        Ba[:nx] = W[nx : nx + m].T
        A.append(Aa)
        B.append(Ba)
    return A, B


def lqr(A, B, q, rr, cycles=60):
    Q = np.diag(q)
    R = rr * np.eye(m)
    P = Q.copy()
    Ks = [None] * J
    for _ in range(cycles):
        for j in reversed(range(J)):
            Kk = np.linalg.solve(R + B[j].T @ P @ B[j], B[j].T @ P @ A[j])
            P = Q + A[j].T @ P @ (A[j] - B[j] @ Kk)
            P = 0.5 * (P + P.T)
            Ks[j] = Kk
    return Ks


nx = 2 * nv - 2
q = np.full(nx + 1, 0.1)
q[-1] = 0
q[0] = 10
q[1:4] = 10
q[nv - 2 : nv + 1] = 3
q[nv + 1 : nv + 4] = 1
q[nv + 4 : -1] = 0.01
q *= c / 50  # per-segment cost so the per-second weight is the same
t0 = time.process_time()
_, s0 = run(None, 100, 5 * J, 0, 0)
print(f"c={c} rr={rr} open loop median cycles {np.median(s0):.2f}")
datas = []
policy = None
for it in range(iters):
    d, s = run(policy, 400, 4 * J, 0.1, 100 + it, collect=True)
    datas.append(d)
    A, B = fit(datas, 1e-2)
    Ks = lqr(A, B, q, rr)

    def policy(x, j, Ks=Ks):
        return -(x @ Ks[j][:, :-1].T + Ks[j][:, -1])

    _, cyc = run(policy, 100, 20 * J, 0, 0)
    print(
        f"iter {it}: data median {np.median(s):.2f} cyc; LQR success {np.mean(cyc >= 20):.2f} median {np.median(cyc):.2f} mean {cyc.mean():.2f} gain max {max(np.abs(k).max() for k in Ks):.1f} core-s {time.process_time() - t0:.0f}",
        flush=True,
    )
