# Measurement script of docs/feedback.md (run from the repository root).
import sys
import time

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states, run_reference
from terrain_runner.feedback.policy import FeedbackStructure
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.tracking.track import scene_model

m = scene_model("flat")
ref = run_reference("skills/run", cycle_start=0, cycle_fragments=8, F=50, dt=m.opt.timestep)
acts = tuple(sys.argv[1].split(","))
s = FeedbackStructure(actions=acts, sensors=DEFAULT_STRUCTURES["run"].sensors)
cl = ClosedLoop(m, ref, s)
N, LA, spread = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
rng = np.random.default_rng(0)
B = 8
state = perturb_states(m, ref.start_state, B, np.random.default_rng(5))
alive = np.ones(B, bool)
life = np.zeros(B)
t = time.time()
for g in range(40):
    k = g % 8
    ids = np.flatnonzero(alive)
    if not len(ids):
        break
    A = rng.uniform(-spread, spread, (len(ids), N, s.m))
    A[:, 0] = 0
    e = cl.simulate(
        np.repeat(state[ids], N, 0), 1 + LA, start_fragment=k, first_action=A.reshape(-1, s.m)
    )
    c = (e.deviation + 50 * (e.fall_step >= 0) * (1 + LA - e.survival_steps() / 50)).reshape(
        len(ids), N
    )
    best = c.argmin(1)
    a = A[np.arange(len(ids)), best]
    e1 = cl.simulate(state[ids], 1, start_fragment=k, first_action=a, record_states=True)
    state[ids] = e1.states[:, -1]
    f = e1.fall_step >= 0
    alive[ids[f]] = False
    life[ids[~f]] += 1
print(
    acts, N, LA, spread, "fragments survived", life, "mean", life.mean(), round(time.time() - t, 1)
)
