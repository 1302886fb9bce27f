"""Which sensed parts keep the run's state from the clearing reference's start: the
deviation (in σ, the policy's scaled δs) of running states after the transIn step from
the clearing member's start, part by part, beside the clearing skill's own noisy starts.

    python scripts/compose/transin_deviation.py SKILL
"""

import sys

import numpy as np

from terrain_runner.compose.transition import Transition, TransitionConfig
from terrain_runner.feedback.distill import deviations
from terrain_runner.feedback.sensing import SENSOR_PARTS

skill = sys.argv[1]
T = Transition("skills", skill, TransitionConfig(starts=8))
run, K, half = T.run, T.run.K, T.run.K // 2
x = np.zeros(T.dim)
p = T.decode(x)
theta, z = T.step_z(p["v_in"])
ctl = run.controller(theta, z)
ctl.loop.level = T.run_level
st = ctl.run(T.starts, half, start_fragment=K)
s = st.boundary_states[:, half]
ctl2 = run.controller(*T.step_z(p["v_in"], p["dz"]))
ctl2.loop.level = T.run_level
st2 = ctl2.run(s, half, start_fragment=K + half)
e = st2.boundary_states[st2.survived, half]
c, _ = T.skill.family.controller(T.h, T.skill.z(T.h), T.skill.foresight)
c.loop.level = T.clear_level
parts = c.loop.structure.sensors[0]
d_run = deviations(c.loop, e, 0)
fam = T.skill.family
noisy = fam.starts_for(T.h, T.skill.z(T.h)[None], fam.noisy_starts(8, np.random.default_rng(0)))
d_own = deviations(c.loop, noisy, 0)
i = 0
print("part: run->clear start |dev| median  vs  clearing's own noisy starts")
for prt in parts:
    n = SENSOR_PARTS[prt]
    a = np.linalg.norm(d_run[:, i : i + n], axis=1)
    b = np.linalg.norm(d_own[:, i : i + n], axis=1)
    print(
        f"{prt:12s} {np.median(a):6.2f}   {np.median(b):6.2f}   mean signed {np.round(d_run[:, i : i + n].mean(0), 2)}"
    )
    i += n
print("total", np.median(np.linalg.norm(d_run, axis=1)), np.median(np.linalg.norm(d_own, axis=1)))
