"""Reference blending for transIn (paper §5.3), with the clearing reference in sight.

The run's and the clearing skill's references come from different subjects and
do not meet: the run's state at a step boundary is 10-12 σ (the sensed
deviation norm) from the clearing reference's start, where the clearing
controller holds starts within about 2 σ. For the transIn step the run's
closed loop is given a reference that blends into the clearing's:

- over the step, the sensed reference s̃ at each control point goes from the
  run's to the clearing reference's start, with a smoothstep weight w
  (0 → 1); the open-loop targets ã likewise go from the run's to the clearing
  reference's first targets ("re-calculate ã from the blended s̃": our ã are PD
  targets that offset s̃, so blending both keeps their offset);
- after the step, for the fragments the run's foresight looks ahead, the
  reference *is* the clearing's: its s̃ and its ã, resampled to the run's
  fragment length. The foresight (:mod:`terrain_runner.feedback.foresight`)
  thus picks the transIn step's actions by how well they lead into the
  clearing reference, not back into the run's.

The run's law (M, â) is unchanged; only its reference moves.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop
from terrain_runner.feedback.foresight import ForesightController
from terrain_runner.feedback.sensing import sensor_vector


def smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _resample(ctrl: np.ndarray, n: int) -> np.ndarray:
    """``(S, nu)`` targets at ``n`` evenly spaced times over the same span (linear)."""
    S = len(ctrl)
    t = np.linspace(0.0, S - 1.0, n)
    i0 = np.floor(t).astype(int)
    i1 = np.minimum(i0 + 1, S - 1)
    f = (t - i0)[:, None]
    return (1.0 - f) * ctrl[i0] + f * ctrl[i1]


def transin_controller(
    run_ctl: ForesightController,
    clear_loop: ClosedLoop,
    g: int,
    step_fragments: int,
    *,
    blend_states: bool = False,
    blend_ctrl: bool = False,
) -> ForesightController:
    """The run controller ``run_ctl`` for the transIn step that starts at its global
    fragment ``g`` and lasts ``step_fragments``, its reference blended into
    ``clear_loop``'s (module docstring)."""
    loop = copy.copy(run_ctl.loop)
    ref = loop.ref
    if not ref.cyclic:
        raise ValueError("transIn blends out of the cyclic run")
    K, F, c = ref.K, ref.F, loop.control_steps
    p = F // c  # control points per fragment
    n_ref = K * p
    look = run_ctl.cfg.lookahead if run_ctl.sampling else 0
    if step_fragments + look > K:
        raise ValueError(f"a {step_fragments}-fragment step and {look} ahead exceed the cycle")
    cref = clear_loop.ref
    # the clearing reference sensed with the run's sensory parts, at the run's control
    # points from its start on (its own world: level 0, its own frame)
    n_after = look * p + 1
    t_idx = np.minimum(np.arange(n_after) * c, cref.K * cref.F)
    frag = np.minimum(t_idx // cref.F, cref.K - 1)
    st = cref.stance[frag]
    sens = loop.sense(cref.states[t_idx], st, clear_loop.frame_heading, 0.0)
    k0 = g % K
    # its start sensed as the step's own stance sees it (which foot is the swing foot)
    st_step = ref.stance[k0 : k0 + 1]
    sens0 = loop.sense(cref.states[:1], st_step, clear_loop.frame_heading, 0.0)
    j0 = k0 * p
    n_step = step_fragments * p
    w = smoothstep(np.arange(n_step + 1) / n_step)[:, None]
    s_ref = []
    for v, parts in zip(loop._s_ref, loop.structure.sensors, strict=True):
        v = np.array(v)
        target = sensor_vector(sens, parts, st)
        start = sensor_vector(sens0, parts, st_step)[0]
        for j in range(n_step if blend_states else 0):
            jj = (j0 + j) % n_ref
            v[jj] = (1.0 - w[j, 0]) * v[jj] + w[j, 0] * start
        for j in range(0, n_after):
            v[(j0 + n_step + j) % n_ref] = target[j]
        v[n_ref] = v[0]  # the cycle's closing point stays its first
        s_ref.append(v)
    ctrl = np.array(ref.ctrl)
    first = cref.ctrl[0, 0]
    wf = smoothstep(np.arange(step_fragments * F) / (step_fragments * F))[:, None]
    for f in range(step_fragments if blend_ctrl else 0):
        k = (k0 + f) % K
        ctrl[k] = (1.0 - wf[f * F : (f + 1) * F]) * ctrl[k] + wf[f * F : (f + 1) * F] * first
    if look:
        span = cref.ctrl.reshape(-1, cref.ctrl.shape[-1])[: look * cref.F]
        after = _resample(span, look * F)
        for f in range(look):
            ctrl[(k0 + step_fragments + f) % K] = after[f * F : (f + 1) * F]
    stance = np.array(ref.stance)
    for f in range(look):
        stance[(k0 + step_fragments + f) % K] = cref.stance[min(f, cref.K - 1)]
    loop.ref = dataclasses.replace(ref, ctrl=ctrl, stance=stance)
    loop._s_ref = s_ref
    return ForesightController(loop, run_ctl.policy, run_ctl.cfg)
