"""The SAMCON sample cost (Liu et al. 2010/2015; ``ALGORITHMS.md`` §1).

A weighted sum of distances between a simulated state and the clip at the
same time: pose (joint rotations), root orientation (heading included) and
angular velocity, end effectors (feet and hands: height, and position relative
to the CoM), balance (horizontal CoM-to-foot vectors) and CoM position and
velocity. Everything is vectorized over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.motion import quat
from terrain_runner.sim.features import SENSOR_SITES
from terrain_runner.tracking.reference import TrackingReference

_ANKLES = [SENSOR_SITES.index(s) for s in ("right_ankle", "left_ankle")]
_WRISTS = [SENSOR_SITES.index(s) for s in ("right_wrist", "left_wrist")]


def _default_joint_weights() -> dict[str, float]:
    return {
        "chest": 1.0,
        "neck": 0.3,
        "right_hip": 1.0,
        "left_hip": 1.0,
        "right_knee": 0.8,
        "left_knee": 0.8,
        "right_ankle": 0.5,
        "left_ankle": 0.5,
        "right_shoulder": 0.4,
        "left_shoulder": 0.4,
        "right_elbow": 0.2,
        "left_elbow": 0.2,
    }


@dataclass(frozen=True)
class CostWeights:
    """Weights of the SAMCON cost terms (errors in rad, m, m/s, rad/s)."""

    pose: float = 10.0
    root: float = 20.0
    angvel: float = 0.5
    end_effector: float = 20.0
    hands: float = 0.5  # hands count this much relative to feet in the end-effector term
    balance: float = 50.0
    com: float = 20.0
    com_vel: float = 2.0
    root_height: float = 0.0
    joints: dict[str, float] = field(default_factory=_default_joint_weights)

    def __post_init__(self) -> None:
        for name in (
            "pose",
            "root",
            "angvel",
            "end_effector",
            "hands",
            "balance",
            "com",
            "com_vel",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"CostWeights.{name} must be >= 0")
        unknown = set(self.joints) - set(skeleton.JOINT_NAMES)
        if unknown:
            raise ValueError(f"CostWeights.joints names unknown joints {sorted(unknown)}")


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between ``(..., 4)`` unit quaternions."""
    d = np.abs(np.sum(a * b, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def joint_errors(qpos: np.ndarray, ref_qpos: np.ndarray) -> np.ndarray:
    """``(..., njoint)`` rotation error (rad) of every joint against the reference."""
    out = []
    for j in skeleton.JOINTS:
        a = j.qpos_adr
        if j.kind == skeleton.BALL:
            out.append(quat_angle(qpos[..., a : a + 4], ref_qpos[..., a : a + 4]))
        else:
            out.append(np.abs(qpos[..., a] - ref_qpos[..., a]))
    return np.stack(out, axis=-1)


@dataclass(frozen=True)
class CostTerms:
    """Each term's unweighted error, ``(n,)``, and the weighted total."""

    pose: np.ndarray
    root: np.ndarray
    angvel: np.ndarray
    end_effector: np.ndarray
    balance: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    root_height: np.ndarray
    total: np.ndarray


def sample_cost(
    w: CostWeights,
    ref: TrackingReference,
    step: int,
    *,
    qpos: np.ndarray,
    qvel: np.ndarray,
    com: np.ndarray,
    com_vel: np.ndarray,
    sites: np.ndarray,
) -> CostTerms:
    """Cost of ``n`` simulated states against the reference at physics step ``step``.

    All inputs describe the same instant ``step * dt``: ``qpos (n, nq)``,
    ``qvel (n, nv)``, ``com``/``com_vel (n, 3)``, ``sites (n, nsite, 3)``.
    """
    jw = np.array([w.joints.get(j.name, 0.0) for j in skeleton.JOINTS])
    pose = joint_errors(qpos, ref.qpos[step]) @ jw / jw.sum()
    root = quat_angle(qpos[:, 3:7], ref.qpos[step, 3:7])
    angvel = np.linalg.norm(quat.rotate(qpos[:, 3:7], qvel[:, 3:6]) - ref.angvel[step], axis=-1)

    c, rc = com, ref.com[step]
    rs = ref.sites[step]
    # end effectors: height, and horizontal position relative to the CoM
    ee = 0.0
    for idx, wt in ((_ANKLES, 1.0), (_WRISTS, w.hands)):
        dz = np.abs(sites[:, idx, 2] - rs[idx, 2]).mean(-1)
        rel = (sites[:, idx, :2] - c[:, None, :2]) - (rs[idx, :2] - rc[:2])
        ee = ee + wt * (dz + np.linalg.norm(rel, axis=-1).mean(-1))
    # balance: horizontal CoM -> foot vectors
    bal = np.linalg.norm(
        (c[:, None, :2] - sites[:, _ANKLES, :2]) - (rc[:2] - rs[_ANKLES, :2]), axis=-1
    ).mean(-1)
    com_e = np.linalg.norm(c - rc, axis=-1)
    comv_e = np.linalg.norm(com_vel - ref.com_vel[step], axis=-1)
    dh = np.abs(qpos[:, 2] - ref.qpos[step, 2])
    total = (
        w.pose * pose
        + w.root * root
        + w.angvel * angvel
        + w.end_effector * ee
        + w.balance * bal
        + w.com * com_e
        + w.com_vel * comv_e
        + w.root_height * dh
    )
    return CostTerms(pose, root, angvel, ee, bal, com_e, comv_e, dh, total)
