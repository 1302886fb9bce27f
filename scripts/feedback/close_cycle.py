"""Shooting for a closing run cycle: CMA-ES on per-fragment offsets of the actions (a measurement).

Scores each candidate by the one-cycle closure of the full state (tangent
space, scaled) from the reference start, plus the deviation from the
reference and the offsets' size; bakes the best offsets into a reference
(ctrl and per-step states, an npz that `lqr_run.py` takes as REF=) and
prints the clean open loop's cycles with the old and the new controls.

Usage: python scripts/feedback/close_cycle.py SKILL_FOLDER GENERATIONS OUT.npz [EXTRA_ACTIONS]
  e.g. python scripts/feedback/close_cycle.py skills/run 500 /tmp/closed_run.npz
"""

import dataclasses
import sys
import time
from pathlib import Path

import cma
import mujoco
import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop
from terrain_runner.feedback.policy import delta_ctrl_batch
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.feedback.train import load_setup
from terrain_runner.sim.rollout import BatchRollout

folder = Path(sys.argv[1])
gens = int(sys.argv[2])
out = sys.argv[3]
skill, track, model, ref, setup = load_setup(folder)
ref = dataclasses.replace(ref, phase=np.zeros(ref.K, int))
S = DEFAULT_STRUCTURES["run"]
if len(sys.argv) > 4:
    S = dataclasses.replace(S, actions=S.actions + tuple(sys.argv[4].split(",")))
loop = ClosedLoop(model, ref, S)
K, F = ref.K, ref.F
nq, nv, m = model.nq, model.nv, S.m
x0 = ref.states[0]
# tangent-space difference scales: root z, root rot(3), joints; root lin vel(3), ang vel(3), joint vel
sc = np.concatenate([[0.02], [0.03] * 3, [0.05] * (nv - 6), [0.1] * 3, [0.3] * 3, [1.0] * (nv - 6)])


def diff(states, r):
    out = np.empty((len(states), 2 * nv - 2))
    d = np.empty(nv)
    for i, s in enumerate(states):
        mujoco.mj_differentiatePos(model, d, 1.0, r[1 : 1 + nq], s[1 : 1 + nq])
        out[i, : nv - 2] = d[2:]
        out[i, nv - 2 :] = s[1 + nq :] - r[1 + nq :]
    return out / sc


def cost(X):
    A = np.asarray(X).reshape(len(X), K, m)
    ep = loop.simulate(np.repeat(x0[None], len(X), 0), K, first_action=A)
    e = diff(ep.end_state, x0)
    closure = (e**2).mean(1)
    return closure + 100.0 * (ep.fall_step >= 0) + 0.2 * ep.deviation + 2.0 * (A**2).mean(
        (1, 2)
    ) / 0.01, closure


f0, c0 = cost(np.zeros((1, K * m)))
print("start closure", c0, "cost", f0)
es = cma.CMAEvolutionStrategy(
    np.zeros(K * m),
    0.03,
    {"popsize": 24, "seed": 3, "verb_log": 0, "verbose": -9, "bounds": [-0.3, 0.3]},
)
t0 = time.process_time()
for g in range(gens):
    X = es.ask()
    f, c = cost(X)
    es.tell(X, f.tolist())
    if g % 20 == 0 or g == gens - 1:
        i = int(np.argmin(f))
        print(
            f"gen {g}: best cost {f[i]:.3f} closure {c[i]:.3f} sigma {es.sigma:.4f} core-s {time.process_time() - t0:.0f}",
            flush=True,
        )
best = es.result.xbest.reshape(K, m)
# bake into a reference: ctrl' = ã + δctrl(Δ_k), states re-simulated
left = ref.stance == 1
Z = np.zeros((1, m, S.n(0)))
ctrl = ref.ctrl.copy()
for k in range(K):
    da = delta_ctrl_batch(S, Z, best[k][None], np.zeros((1, S.n(0))), 0, left[k : k + 1], model.nu)
    ctrl[k] += da[0]
res = BatchRollout(model).rollout(x0[None], ctrl.reshape(1, K * F, -1))
t = x0[0] + ref.dt * np.arange(K * F + 1)
states = np.concatenate(
    [t[:, None], np.vstack([x0[None, 1:], np.concatenate([res.qpos[0], res.qvel[0]], 1)])], 1
)
print("baked closure", (diff(states[-1:], x0) ** 2).mean(), "failed", res.failed)
np.savez(out, ctrl=ctrl, states=states, offsets=best)
# open-loop cycles from the clean start, old and new
for name, R in (("old", ref), ("new", dataclasses.replace(ref, ctrl=ctrl, states=states))):
    L = ClosedLoop(model, R, S)
    e = L.simulate(x0[None], 20 * K)
    print(name, "clean open loop cycles", e.survival_steps() / (K * F))
