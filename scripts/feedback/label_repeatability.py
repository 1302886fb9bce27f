# Measurement script of docs/feedback.md (run from the repository root).
import sys

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, run_reference
from terrain_runner.feedback.guided import GuidedConfig, GuidedLearner
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.tracking.track import scene_model

m = scene_model("flat")
ref = run_reference("skills/run", cycle_start=0, cycle_fragments=8, F=50, dt=m.opt.timestep)
s = DEFAULT_STRUCTURES["run"]
cl = ClosedLoop(m, ref, s)
N = int(sys.argv[1])
label = sys.argv[2]
ys = []
for ss in (1, 2):
    G = GuidedLearner(
        cl,
        ref.start_state,
        GuidedConfig(
            states=120,
            samples=N,
            lookahead=2,
            label=label,
            sample_seed=ss,
            eval_starts=2,
            eval_fragments=2,
        ),
        FeedbackPolicy.zero(s),
    )
    G.step()
    ys.append(np.concatenate(G.Y))
a, b = ys
c = [np.corrcoef(a[:, i], b[:, i])[0, 1] for i in range(a.shape[1])]
print(
    N, label, "label repeatability (corr per action)", np.round(c, 2), "mean", round(np.mean(c), 3)
)
