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


def ballistic_flight(clip: MotionClip, *, gravity: float = 9.81, min_frames: int = 2) -> MotionClip:
    """Make every flight phase ballistic: the CoM flies a parabola under gravity.

    Flight is where no foot is in contact (:func:`~terrain_runner.motion.contacts.clip_contacts`).
    Between the last stance frame before it and the first one after it, the
    CoM is moved (by shifting the root) onto the unique parabola with
    acceleration ``-gravity`` through both, and onto the straight line between
    them horizontally. Kinematic clips are often far from this (the DeepMimic
    run drops 4.6 cm in one frame after its apex), and a simulated character,
    which does fly ballistically, cannot follow them.
    """
    from terrain_runner.character import skeleton
    from terrain_runner.motion.contacts import clip_contacts

    kin = forward_kinematics(clip)
    contacts = clip_contacts(kin, bodies=skeleton.FOOT_BODIES)
    stance = contacts.masks().any(axis=1)
    T = clip.n_frames
    q = np.array(clip.qpos)
    i = 0
    n_fixed = 0
    while i < T:
        if stance[i]:
            i += 1
            continue
        j = i
        while j < T and not stance[j]:
            j += 1
        a, b = i - 1, j  # stance frames around the flight [i, j)
        if a >= 0 and b < T and j - i >= min_frames:
            t = (np.arange(a, b + 1) - a) / clip.fps
            dur = t[-1]
            c0, c1 = kin.com[a], kin.com[b]
            vz = (c1[2] - c0[2] + 0.5 * gravity * dur**2) / dur
            want = np.empty((len(t), 3))
            want[:, :2] = c0[:2] + np.outer(t / dur, c1[:2] - c0[:2])
            want[:, 2] = c0[2] + vz * t - 0.5 * gravity * t**2
            q[a : b + 1, 0:3] += want - kin.com[a : b + 1]
            n_fixed += 1
        i = j
    return clip.replace(qpos=q, source=f"{clip.source} [ballistic flight x{n_fixed}]")
