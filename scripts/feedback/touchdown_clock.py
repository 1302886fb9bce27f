"""The run's open loop with its reference clock reset at each touch-down (a measurement).

A SIMBICON-style state machine for the time-indexed reference: when a foot
lands (after at least 0.1 s off the ground) within WINDOW steps of the
reference's own touch-down of that foot, the reference clock jumps to that
touch-down. Prints 20-cycle survival with and without the reset, from the
harness's noisy starts scaled by NOISE (0: the clean start).

Usage: python scripts/feedback/touchdown_clock.py C WINDOW NOISE
  e.g. python scripts/feedback/touchdown_clock.py 10 75 1.0
"""

import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.train import load_setup
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.tracking import artifact

folder = Path("skills/run")
skill, track, model, ref, setup = load_setup(folder)
K, F = ref.K, ref.F
T = K * F
u_flat = ref.ctrl.reshape(T, -1)
arr = artifact.load_tracking(folder)
i0 = int(track["metrics"]["cycle_start_fragment"])
con = arr["sim_contacts"][i0 * F : i0 * F + T + 1]  # one step behind
feet = [skeleton.BODY_NAMES.index(b) for b in ("right_foot", "left_foot")]
# reference touch-down step per foot (first contact after a gap)
TD = []
for fi in feet:
    c = con[:, fi].astype(bool)
    cc2 = np.concatenate([c[1 : T + 1]] * 2)
    starts = [t for t in range(T, 2 * T) if cc2[t] and not cc2[t - 50 : t].any()]
    starts = [(t % T) + 1 for t in starts]
    TD.append(starts)
print("ref touch-downs", TD, "contacts at 0", con[0, feet])
cs = contact_sensor_slice(model)
cols = np.arange(cs.start, cs.stop)
bad_b = np.array([b not in skeleton.FOOT_BODIES for b in skeleton.BODY_NAMES])
roll = BatchRollout(model)
c = int(sys.argv[1]) if len(sys.argv) > 1 else 10
window = int(sys.argv[2]) if len(sys.argv) > 2 else 75
n = 200
rng = np.random.default_rng(0)
NS = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
noisy = _noisy_starts(model, ref, n, rng, NS) if NS > 0 else np.repeat(ref.start_state[None], n, 0)
for resync in (False, True):
    state = noisy.copy()
    tau = np.zeros(n, int)
    alive = np.ones(n, bool)
    fall = np.full(n, -1)
    off = np.full((n, 2), 50)
    nres = 0
    t0 = time.time()
    for j in range(20 * T // c):
        ids = np.flatnonzero(alive)
        if not len(ids):
            break
        idx = (tau[ids, None] + np.arange(c)) % T
        u = u_flat[idx]
        res = roll.rollout(state[ids], u)
        cc = res.sensordata[:, :, cols] > 0
        bad = cc[:, :, bad_b].any(2) | (res.qpos[:, :, 2] < 0.5) | res.failed[:, None]
        fell = bad.any(1)
        fall[ids[fell]] = j * c + bad.argmax(1)[fell]
        alive[ids[fell]] = False
        newtau = (tau[ids] + c) % T
        if resync:
            for f in range(2):
                fc = cc[:, :, feet[f]]
                o = off[ids, f].copy()
                for i in range(c):
                    td = fc[:, i] & (o >= 50)
                    for r in np.flatnonzero(td):
                        tr = tau[ids[r]] + i
                        for Tf in TD[f]:
                            d = (tr - Tf + T // 2) % T - T // 2
                            if abs(d) <= window:
                                newtau[r] = (Tf + (c - i)) % T
                                nres += 1
                    o = np.where(fc[:, i], 0, o + 1)
                off[ids, f] = o
        tau[ids] = newtau
        state[ids] = res.end_state
    surv = np.where(fall < 0, 20 * T, fall) / T
    print(
        f"resync={resync} c={c} win={window}: success {np.mean(fall < 0):.3f} median cycles {np.median(surv):.2f} mean {surv.mean():.2f} resyncs {nres} ({time.time() - t0:.0f}s)"
    )
