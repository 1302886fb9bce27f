"""The transIn step's reference variants on 16 running states (seed 3) at x = 0:
blending s̃ and/or ã over the step into the clearing start, or only the foresight's
look-ahead into the clearing reference (compose.blend.transin_controller's switches).

    python scripts/compose/blend_variants.py SKILL
"""

import sys

import numpy as np

import terrain_runner.compose.blend as B
from terrain_runner.compose.transition import Transition, TransitionConfig

skill = sys.argv[1]
orig = B.transin_controller
for blend in (False, True):
    T = Transition("skills", skill, TransitionConfig(starts=16, blend=blend, seed=3))
    variants = (
        [(None, None)]
        if not blend
        else [(True, True), (True, False), (False, True), (False, False)]
    )
    for bs, bc in variants:
        if blend:
            B.transin_controller = lambda *a, bs=bs, bc=bc, **k: orig(
                *a, blend_states=bs, blend_ctrl=bc
            )
        c, ok = T.evaluate(np.zeros(T.dim))
        what = "the run's own reference" if not blend else f"blend s~ {bs}, blend a~ {bc}"
        print(
            f"{skill}: {what}: success {ok.sum()}/{len(ok)}, median Eq. 10 cost {np.median(c):.1f}"
        )
