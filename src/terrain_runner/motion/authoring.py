"""Clip edits that need the character's kinematics (authoring for tracking).

These are the edits a skill recipe names (``skills/<skill>/recipe.yaml``), so
that every reference can be rebuilt from its source clip.
"""

from __future__ import annotations

import numpy as np

from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.kinematics import forward_kinematics
from terrain_runner.motion.retarget import cleanup_clip


def smooth_lateral_com(clip: MotionClip, *, harmonics: int = 1) -> MotionClip:
    """Shift the root sideways so that the CoM sways smoothly, then re-pin the feet.

    For a looping clip the lateral CoM path (in the clip's mean heading frame)
    is replaced by its first ``harmonics`` Fourier harmonics over the cycle,
    keeping its mean: a running cycle sways once per stride. Clips built from
    mirrored half cycles (the DeepMimic run) otherwise jump several cm sideways
    at every step, which no simulated character can follow.
    """
    if not clip.loop:
        raise ValueError("smooth_lateral_com needs a looping clip")
    kin = forward_kinematics(clip)
    heading = float(np.mean(clip.heading))
    lateral = np.array([-np.sin(heading), np.cos(heading)])
    y = kin.com[:, :2] @ lateral
    # drift of the lateral position over the cycle (a turning clip) stays
    T = clip.n_frames - 1
    trend = np.linspace(0.0, y[-1] - y[0], T + 1)
    r = y - trend
    phase = 2 * np.pi * np.arange(T) / T
    smooth = np.full(T, r[:T].mean())
    for h in range(1, harmonics + 1):
        c = np.cos(h * phase)
        s = np.sin(h * phase)
        smooth += 2 / T * (r[:T] @ c) * c + 2 / T * (r[:T] @ s) * s
    smooth = np.append(smooth, smooth[0]) + trend
    q = np.array(clip.qpos)
    q[:, :2] += (smooth - y)[:, None] * lateral[None]
    edited = clip.replace(
        qpos=q, source=f"{clip.source} [lateral CoM smoothed, {harmonics} harmonic(s)]"
    )
    return cleanup_clip(edited)
