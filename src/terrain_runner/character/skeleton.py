"""The skeleton of our humanoid: joints, their order in qpos/qvel/ctrl, and the
left/right mirror map.

The character is the DeepMimic 15-body humanoid (Peng et al. 2018), the closest
common model to the paper's character, rebuilt Z-up (x forward, y left, z up).
All body frames are aligned with the world frame in the zero pose, which is a
neutral stance with the arms hanging down.

Joint order is MuJoCo's depth-first body order of the model that
:mod:`terrain_runner.character.humanoid` builds (tested against it):

    root (free), chest, neck, right_shoulder, right_elbow, left_shoulder,
    left_elbow, right_hip, right_knee, right_ankle, left_hip, left_knee,
    left_ankle

Ball joints hold a quaternion in qpos (4 values) and a 3-vector in qvel; hinges
hold one angle. Knees and elbows are hinges whose positive angle flexes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BALL = "ball"
HINGE = "hinge"


@dataclass(frozen=True)
class JointInfo:
    """One actuated joint of the skeleton.

    ``qpos_adr``/``qvel_adr``/``ctrl_adr`` index into the full MuJoCo vectors
    (the free root joint takes qpos[0:7] and qvel[0:6]).
    """

    name: str
    kind: str  # BALL or HINGE
    body: str
    parent: str
    qpos_adr: int
    qvel_adr: int
    ctrl_adr: int

    @property
    def nq(self) -> int:
        return 4 if self.kind == BALL else 1

    @property
    def nv(self) -> int:
        return 3 if self.kind == BALL else 1


# (joint, kind, body, parent body)
_JOINT_TABLE = (
    ("chest", BALL, "torso", "pelvis"),
    ("neck", BALL, "head", "torso"),
    ("right_shoulder", BALL, "right_upper_arm", "torso"),
    ("right_elbow", HINGE, "right_forearm", "right_upper_arm"),
    ("left_shoulder", BALL, "left_upper_arm", "torso"),
    ("left_elbow", HINGE, "left_forearm", "left_upper_arm"),
    ("right_hip", BALL, "right_thigh", "pelvis"),
    ("right_knee", HINGE, "right_shin", "right_thigh"),
    ("right_ankle", BALL, "right_foot", "right_shin"),
    ("left_hip", BALL, "left_thigh", "pelvis"),
    ("left_knee", HINGE, "left_shin", "left_thigh"),
    ("left_ankle", BALL, "left_foot", "left_shin"),
)


def _build_joints() -> tuple[JointInfo, ...]:
    joints = []
    qa, va, ca = 7, 6, 0
    for name, kind, body, parent in _JOINT_TABLE:
        j = JointInfo(name, kind, body, parent, qa, va, ca)
        joints.append(j)
        qa += j.nq
        va += j.nv
        ca += j.nv
    return tuple(joints)


JOINTS: tuple[JointInfo, ...] = _build_joints()
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
JOINT_BY_NAME: dict[str, JointInfo] = {j.name: j for j in JOINTS}

ROOT_BODY = "pelvis"
#: Bodies in MuJoCo order (world excluded); the hands are welded to forearms.
BODY_NAMES: tuple[str, ...] = (
    "pelvis",
    "torso",
    "head",
    "right_upper_arm",
    "right_forearm",
    "right_hand",
    "left_upper_arm",
    "left_forearm",
    "left_hand",
    "right_thigh",
    "right_shin",
    "right_foot",
    "left_thigh",
    "left_shin",
    "left_foot",
)
FOOT_BODIES = ("right_foot", "left_foot")
HAND_BODIES = ("right_hand", "left_hand")
END_EFFECTORS = FOOT_BODIES + HAND_BODIES

NQ = 7 + sum(j.nq for j in JOINTS)  # 43
NV = 6 + sum(j.nv for j in JOINTS)  # 34
NU = sum(j.nv for j in JOINTS)  # 28


def mirror_name(name: str) -> str:
    """Swap a ``left_``/``right_`` prefix; other names are their own mirror."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


# ---------------------------------------------------------------------------
# Mirror map. Mirroring reflects y -> -y (the sagittal plane). A position
# (x, y, z) becomes (x, -y, z); an axial vector (rotation vector, angular
# velocity) becomes (-x, y, -z); a quaternion (w, x, y, z) becomes
# (w, -x, y, -z). Left and right joints swap.
# ---------------------------------------------------------------------------

_POS_SIGN = np.array([1.0, -1.0, 1.0])
_AXIAL_SIGN = np.array([-1.0, 1.0, -1.0])
_QUAT_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def _qpos_mirror_map() -> tuple[np.ndarray, np.ndarray]:
    perm = np.arange(NQ)
    sign = np.ones(NQ)
    sign[0:3] = _POS_SIGN
    sign[3:7] = _QUAT_SIGN
    for j in JOINTS:
        m = JOINT_BY_NAME[mirror_name(j.name)]
        perm[j.qpos_adr : j.qpos_adr + j.nq] = np.arange(m.qpos_adr, m.qpos_adr + m.nq)
        sign[j.qpos_adr : j.qpos_adr + j.nq] = _QUAT_SIGN if j.kind == BALL else 1.0
    return perm, sign


def _qvel_mirror_map() -> tuple[np.ndarray, np.ndarray]:
    perm = np.arange(NV)
    sign = np.ones(NV)
    sign[0:3] = _POS_SIGN
    sign[3:6] = _AXIAL_SIGN
    for j in JOINTS:
        m = JOINT_BY_NAME[mirror_name(j.name)]
        perm[j.qvel_adr : j.qvel_adr + j.nv] = np.arange(m.qvel_adr, m.qvel_adr + m.nv)
        sign[j.qvel_adr : j.qvel_adr + j.nv] = _AXIAL_SIGN if j.kind == BALL else 1.0
    return perm, sign


QPOS_MIRROR_PERM, QPOS_MIRROR_SIGN = _qpos_mirror_map()
QVEL_MIRROR_PERM, QVEL_MIRROR_SIGN = _qvel_mirror_map()
# Actions (ctrl) are joint rotation vectors and hinge angles, laid out like the
# joint part of qvel.
CTRL_MIRROR_PERM = QVEL_MIRROR_PERM[6:] - 6
CTRL_MIRROR_SIGN = QVEL_MIRROR_SIGN[6:]


def mirror_qpos(qpos: np.ndarray) -> np.ndarray:
    """Mirror ``(..., nq)`` generalized positions left/right."""
    q = np.asarray(qpos)
    return q[..., QPOS_MIRROR_PERM] * QPOS_MIRROR_SIGN


def mirror_qvel(qvel: np.ndarray) -> np.ndarray:
    """Mirror ``(..., nv)`` generalized velocities left/right."""
    v = np.asarray(qvel)
    return v[..., QVEL_MIRROR_PERM] * QVEL_MIRROR_SIGN


def mirror_action(ctrl: np.ndarray) -> np.ndarray:
    """Mirror ``(..., nu)`` PD targets (rotation vectors and hinge angles)."""
    a = np.asarray(ctrl)
    return a[..., CTRL_MIRROR_PERM] * CTRL_MIRROR_SIGN


def mirror_points(p: np.ndarray) -> np.ndarray:
    """Mirror ``(..., 3)`` positions or linear velocities."""
    return np.asarray(p) * _POS_SIGN


def mirror_axial(w: np.ndarray) -> np.ndarray:
    """Mirror ``(..., 3)`` axial vectors (angular velocity, rotation vectors)."""
    return np.asarray(w) * _AXIAL_SIGN
