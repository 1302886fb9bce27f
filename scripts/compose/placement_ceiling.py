"""How far from its planned take-off spot a clearing skill still clears: the skill's own
controller from the run's states at the switch, with the obstacle moved (the ceiling of
the clear's tolerance to the runner's placement error, with and without stronger
sampling).

    python scripts/compose/placement_ceiling.py FOLDER STARTS ERRORS [FORESIGHT ...]

FOLDER is a clearing skill re-tracked from the run (its recipe has ``start:``; the run
family is the folder beside it named by that section). STARTS noisy runs at the recipe's
θ_in (seed 1: not the runs the reference was made from) hand over at the switch
fragment; each state is carried so that its stance ankle stands where the reference's
first state has it (the oracle spot), then moved by −E along the course for each take-off
error E in ERRORS (m, comma-separated; actual − planned distance to the obstacle, so a
negative E is nearer the obstacle). The skill's own controller (z = 0 at its clip's
height) then runs its maneuver under each FORESIGHT, ``recipe`` or ``N,SIGMA,LOOKAHEAD,
ACCEPT``; the skill's task check judges it. Prints successes per error and controller.
"""

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.compose.handover import STANCES, HandoverStart, run_switch_states, stance_ankle
from terrain_runner.feedback.foresight import ForesightConfig
from terrain_runner.loader import load_skill
from terrain_runner.parameterize.train import load_family
from terrain_runner.tracking import artifact

folder = Path(sys.argv[1])
n = int(sys.argv[2])
errors = [float(e) for e in sys.argv[3].split(",")]
specs = sys.argv[4:] or ["recipe"]

doc = artifact.read_skill_json(folder)
start = doc["stages"]["track"]["provenance"]["start"]["start"]
cfg = dataclasses.replace(HandoverStart.from_dict(start), starts=n, seed=1)
run = load_family((folder / ".." / cfg.source).resolve(), nthread=1)
states, g, loop = run_switch_states(run, cfg)
print(f"{len(states)} of {n} runs at {cfg.speed} m/s reached the switch (fragment {g})")

fam = load_skill(folder).family(nthread=2)
h, z = fam.h0, fam.zero()
stance = STANCES[cfg.stance]
spot = stance_ankle(loop, np.asarray(fam.ref.start_state, float), stance)
placed = np.array(states, float)
for s in placed:
    s[1:3] += spot - stance_ankle(loop, s, stance)
if fam.rules.starts_on_obstacle:
    placed[:, 3] = float(fam.ref.start_state[3])  # on the ledge, at the reference start's height

for spec in specs:
    fs = fam.setup.foresight_config() if spec == "recipe" else ForesightConfig.from_spec(spec)
    ctl, task = fam.controller(h, z, fs)
    for e in errors:
        s = placed.copy()
        s[:, 1] -= e
        t0 = time.process_time()
        st = ctl.run(s, ctl.loop.ref.K, record_steps=True)
        ok, det = task.check(st.episode())
        print(
            f"{spec:>16}  error {e:+.2f} m: {int(np.sum(ok))}/{len(ok)} cleared "
            f"({time.process_time() - t0:.0f} core-s)",
            flush=True,
        )
