"""How well a tracked reference reproduces its clip (the ``track`` stage metrics).

All metrics compare the simulated reference s̃ with the clip at the same
physics step. See ``terrain-runner evaluate SKILL --stage track``.
"""

from __future__ import annotations

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.contacts import clip_contacts
from terrain_runner.sim.features import to_facing
from terrain_runner.tracking.cost import joint_errors

CONTACT_TOLERANCE_S = 0.05
_EFFECTORS = skeleton.FOOT_BODIES + skeleton.HAND_BODIES


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


HEADING_WINDOW_S = 0.4


def facing_heading(qpos: np.ndarray, dt: float, window: float = HEADING_WINDOW_S) -> np.ndarray:
    """The character's facing direction (rad): root yaw averaged over ``window`` s.

    The pelvis twists back and forth with every step (±5-10° in a run); the
    heading is the direction it faces on average, a centred moving average of
    the unwrapped yaw over one step.
    """
    yaw = np.unwrap(quat.yaw(qpos[:, 3:7]))
    n = max(1, int(round(window / dt)))
    if n >= len(yaw):
        return np.full_like(yaw, yaw.mean())
    pad = np.pad(yaw, (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, np.ones(n) / n, mode="valid")


def tracking_errors(sim_qpos: np.ndarray, ref_qpos: np.ndarray, *, dt: float = 0.002) -> dict:
    """Joint, root-height, heading and drift errors over the whole clip."""
    je = np.degrees(joint_errors(sim_qpos, ref_qpos))
    dz = np.abs(sim_qpos[:, 2] - ref_qpos[:, 2])
    pelvis_yaw = np.degrees(np.abs(wrap(quat.yaw(sim_qpos[:, 3:7]) - quat.yaw(ref_qpos[:, 3:7]))))
    dyaw = np.degrees(np.abs(wrap(facing_heading(sim_qpos, dt) - facing_heading(ref_qpos, dt))))
    drift = np.linalg.norm(sim_qpos[:, :2] - ref_qpos[:, :2], axis=1)
    # distance to the nearest point of the clip's root path (time-free)
    path = ref_qpos[:, :2]
    d_path = np.sqrt(((sim_qpos[:, None, :2] - path[None, ::5]) ** 2).sum(-1)).min(1)
    return {
        "mean_joint_error_deg": float(je.mean()),
        "max_joint_error_deg": float(je.max()),
        "joint_error_deg_by_joint": {
            j.name: float(je[:, i].mean()) for i, j in enumerate(skeleton.JOINTS)
        },
        "max_root_height_error_m": float(dz.max()),
        "mean_root_height_error_m": float(dz.mean()),
        "max_heading_error_deg": float(dyaw.max()),
        "heading_window_s": HEADING_WINDOW_S,
        "max_pelvis_yaw_error_deg": float(pelvis_yaw.max()),
        "max_root_drift_m": float(drift.max()),
        "final_root_drift_m": float(drift[-1]),
        "max_root_path_distance_m": float(d_path.max()),
    }


def contact_timing(
    ref_clip_qpos: np.ndarray, dt: float, sim_contacts: np.ndarray, *, obstacles=()
) -> dict:
    """Each contact of the clip's feet and hands, and whether the simulation has it.

    A clip contact (a segment found by :func:`~terrain_runner.motion.contacts.clip_contacts`)
    is matched when the simulated body touches the world within ±50 ms of the
    clip contact's start, or already touches when it starts at the first step.
    """
    clip = MotionClip(ref_clip_qpos[::5], fps=1.0 / (5 * dt))
    segs = clip_contacts(clip, bodies=_EFFECTORS, obstacles=obstacles).segments
    tol = int(round(CONTACT_TOLERANCE_S / dt))
    out = []
    for s in segs:
        b = skeleton.BODY_NAMES.index(s.body)
        start = s.start * 5
        on = sim_contacts[:, b] > 0
        lo, hi = max(0, start - tol), min(len(on), start + tol + 1)
        hits = np.nonzero(on[lo:hi])[0]
        matched = bool(len(hits))
        offset = None
        if matched:
            # onset: first step of contact in the window that follows no contact
            onsets = [lo + h for h in hits if lo + h == 0 or not on[lo + h - 1]]
            first = onsets[0] if onsets else lo + hits[0]
            offset = (first - start) * dt
        out.append(
            {
                "body": s.body,
                "start_s": start * dt,
                "end_s": s.end * 5 * dt,
                "matched": matched,
                "offset_s": offset,
            }
        )
    n = len(out)
    return {
        "contacts": out,
        "contacts_matched": (sum(c["matched"] for c in out) / n) if n else 1.0,
    }


def fell(
    sim_contacts: np.ndarray,
    sim_qpos: np.ndarray,
    *,
    min_root_height: float = 0.5,
    allowed: tuple[str, ...] = skeleton.FOOT_BODIES,
) -> int | None:
    """First step where a body not ``allowed`` touches the world, or the root is low.

    With every body allowed (a roll), only the root height counts, and only
    at the end of the clip (a roll passes low on purpose).
    """
    not_allowed = np.array([b not in allowed for b in skeleton.BODY_NAMES])
    if not not_allowed.any():
        return len(sim_qpos) - 1 if sim_qpos[-1, 2] < min_root_height else None
    bad = (sim_contacts[:, not_allowed] > 0).any(axis=1) | (sim_qpos[:, 2] < min_root_height)
    idx = np.nonzero(bad)[0]
    return int(idx[0]) if len(idx) else None


def closure(state_a: np.ndarray, state_b: np.ndarray, model, *, mirror: bool = False) -> dict:
    """How far ``state_b`` is from ``state_a`` (optionally mirrored), heading removed.

    Returns the CoM-velocity difference (m/s, facing frame), the root-tilt
    difference (deg) and the mean joint-angle difference (deg).
    """
    import mujoco

    from terrain_runner.sim.simulation import set_state, split_state

    d = mujoco.MjData(model)
    out = []
    for s in (state_a, state_b):
        set_state(model, d, s)
        _, q, _ = split_state(model, s)
        h = quat.yaw(q[3:7])
        v = to_facing(np.array(h), np.array(d.sensor("com_vel").data))
        tilt = quat.mul(quat.inv(quat.yaw_quat(h)), q[3:7])
        out.append((q.copy(), v, tilt))
    (qa, va, ta), (qb, vb, tb) = out
    if mirror:
        qa = skeleton.mirror_qpos(qa)
        va = va * np.array([1.0, -1.0, 1.0])
        ta = ta * np.array([1.0, -1.0, 1.0, -1.0])
    tilt_err = np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(ta, tb))))))
    je = np.degrees(joint_errors(qb[None], qa[None])).mean()
    return {
        "com_vel_mps": float(np.linalg.norm(vb - va)),
        "root_orientation_deg": float(tilt_err),
        "mean_joint_deg": float(je),
    }
