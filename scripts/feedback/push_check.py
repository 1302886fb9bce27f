# Measurement script of docs/feedback.md (run from the repository root).
"""One push force of the run's harness, under the skill's controller (law + foresight).

The same draws as `terrain-runner evaluate run --stage feedback --trials T
--push-trials P --seed S` makes for that force: the clean start, a 0.1 s
pelvis push in a random direction at a random time in cycles 2-4; a success
is 20 cycles without a fall.

usage: python scripts/feedback/push_check.py FORCE_N TRIALS PUSH_TRIALS SEED
"""

import sys
from pathlib import Path

import numpy as np

from terrain_runner.feedback.evaluate import PUSH_FORCES, RUN_CYCLES, _noisy_starts, _pushes
from terrain_runner.feedback.foresight import ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop

folder = Path("skills/run")
force, trials, push_trials, seed = float(sys.argv[1]), *map(int, sys.argv[2:5])
skill, _t, model, ref, setup = load_setup(folder)
loop = make_loop(skill, model, ref, setup)
policy = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
rng = np.random.default_rng(seed)
_noisy_starts(model, ref, trials, rng, 1.0)  # the harness draws its noisy starts first
cycle = ref.K * ref.F
push = _pushes(rng, push_trials, cycle, 4 * cycle)[PUSH_FORCES[PUSH_FORCES.index(force)]]
clean = np.repeat(ref.start_state[None], push_trials, axis=0)
st = ForesightController(loop, policy, setup.foresight_config()).run(
    clean, RUN_CYCLES * ref.K, push=push
)
print(
    f"{force:.0f} N, {push_trials} trials (seed {seed}): {st.survived.mean():.1%} ran "
    f"{RUN_CYCLES} cycles; median {np.median(st.survival_steps() / cycle):.2f}"
)
