"""Forward kinematics of a :class:`~terrain_runner.motion.clip.MotionClip` on our humanoid.

:func:`forward_kinematics` sets every frame's ``qpos`` on a cached model of the
character (:func:`~terrain_runner.character.humanoid.build_humanoid_model`),
runs ``mj_kinematics`` + ``mj_comPos`` and gathers, per frame:

* site positions (``root``, ``chest``, ..., ``left_wrist``),
* body positions and rotation matrices,
* the whole-body centre of mass (``subtree_com`` of the pelvis) and its
  velocity (central differences),
* the eight corners of each foot box and each hand sphere's lowest point, from
  which the sole heights and the contact-point velocities follow.

Everything is in the world frame, metres, seconds. A 900-frame clip takes a
few tens of milliseconds.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import build_humanoid_model
from terrain_runner.motion.clip import MotionClip

#: Effectors whose lowest point is tracked, in this order.
EFFECTORS: tuple[str, ...] = skeleton.FOOT_BODIES + skeleton.HAND_BODIES

# Signs of the eight corners of a box, (8, 3).
_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
)


@functools.lru_cache(maxsize=1)
def humanoid_model() -> mujoco.MjModel:
    """The default character (``HumanoidConfig()``) on a floor, compiled once.

    Treat the returned model as read-only: it is shared by every caller.
    """
    return build_humanoid_model()


@dataclass(frozen=True)
class ModelInfo:
    """Names and ids of the model's sites, bodies and effector geoms."""

    site_names: tuple[str, ...]
    body_names: tuple[str, ...]
    body_ids: np.ndarray  # (B,) MuJoCo ids of body_names
    foot_geom_ids: np.ndarray  # (2,) box geoms of right_foot, left_foot
    foot_half_size: np.ndarray  # (2, 3) box half extents (m)
    hand_geom_ids: np.ndarray  # (2,) sphere geoms of right_hand, left_hand
    hand_radius: np.ndarray  # (2,) sphere radii (m)
    pelvis_id: int


@functools.lru_cache(maxsize=4)
def _model_info(model: mujoco.MjModel) -> ModelInfo:
    def name(obj, i):
        return mujoco.mj_id2name(model, obj, i)

    sites = tuple(name(mujoco.mjtObj.mjOBJ_SITE, i) for i in range(model.nsite))
    bodies = skeleton.BODY_NAMES
    bid = np.array([model.body(b).id for b in bodies])
    foot_g = np.array([model.geom(b).id for b in skeleton.FOOT_BODIES])
    hand_g = np.array([model.geom(b).id for b in skeleton.HAND_BODIES])
    return ModelInfo(
        site_names=sites,
        body_names=bodies,
        body_ids=bid,
        foot_geom_ids=foot_g,
        foot_half_size=np.array(model.geom_size[foot_g]),
        hand_geom_ids=hand_g,
        hand_radius=np.array(model.geom_size[hand_g, 0]),
        pelvis_id=model.body(skeleton.ROOT_BODY).id,
    )


def model_info(model: mujoco.MjModel | None = None) -> ModelInfo:
    """Names, ids and effector sizes of ``model`` (default: :func:`humanoid_model`)."""
    return _model_info(model if model is not None else humanoid_model())


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of ``T`` frames.

    Attributes:
      fps: frames per second of the source clip.
      site_names: ``S`` site names, in model order.
      site_pos: ``(T, S, 3)`` site positions (m).
      body_names: ``B`` body names (:data:`skeleton.BODY_NAMES` order).
      body_pos: ``(T, B, 3)`` body frame origins (m).
      body_rot: ``(T, B, 3, 3)`` body rotation matrices (body -> world).
      com: ``(T, 3)`` whole-body centre of mass (m).
      com_vel: ``(T, 3)`` CoM velocity (m/s), central differences.
      foot_corners: ``(T, 2, 8, 3)`` corners of the right and left foot boxes (m).
      hand_low: ``(T, 2, 3)`` lowest points of the right and left hand spheres (m).
    """

    fps: float
    site_names: tuple[str, ...]
    site_pos: np.ndarray
    body_names: tuple[str, ...]
    body_pos: np.ndarray
    body_rot: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    foot_corners: np.ndarray
    hand_low: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.site_pos)

    def site(self, name: str) -> np.ndarray:
        """``(T, 3)`` positions of one site."""
        return self.site_pos[:, self.site_names.index(name)]

    def sites(self, names) -> np.ndarray:
        """``(T, len(names), 3)`` positions of several sites."""
        return self.site_pos[:, [self.site_names.index(n) for n in names]]

    def body_position(self, name: str) -> np.ndarray:
        """``(T, 3)`` origin of one body."""
        return self.body_pos[:, self.body_names.index(name)]

    def body_rotation(self, name: str) -> np.ndarray:
        """``(T, 3, 3)`` rotation matrices of one body."""
        return self.body_rot[:, self.body_names.index(name)]

    @property
    def sole_height(self) -> np.ndarray:
        """``(T, 2)`` height of the lowest corner of the right and left foot (m)."""
        return self.foot_corners[..., 2].min(axis=2)

    def effector_points(self) -> list[np.ndarray]:
        """Material points of each effector of :data:`EFFECTORS`: ``(T, n, 3)`` each.

        Feet: the 8 box corners. Hands: the lowest point of the sphere.
        """
        return [
            self.foot_corners[:, 0],
            self.foot_corners[:, 1],
            self.hand_low[:, 0:1],
            self.hand_low[:, 1:2],
        ]


def forward_kinematics(
    clip: MotionClip | np.ndarray,
    *,
    fps: float | None = None,
    model: mujoco.MjModel | None = None,
) -> Kinematics:
    """Forward kinematics of every frame of a clip.

    Args:
      clip: a :class:`MotionClip`, or ``(T, nq)`` generalized positions.
      fps: frame rate when ``clip`` is an array (default 30); ignored for a clip.
      model: the character model (default: the cached :func:`humanoid_model`).

    Returns:
      A :class:`Kinematics` with per-frame site/body poses, CoM and effector points.
    """
    if isinstance(clip, MotionClip):
        qpos, rate = clip.qpos, clip.fps
    else:
        qpos = np.atleast_2d(np.asarray(clip, float))
        rate = float(fps) if fps is not None else 30.0
    m = model if model is not None else humanoid_model()
    info = model_info(m)
    d = mujoco.MjData(m)
    T = len(qpos)
    nb = len(info.body_ids)
    site_pos = np.empty((T, m.nsite, 3))
    xpos = np.empty((T, m.nbody, 3))
    xmat = np.empty((T, m.nbody, 9))
    gpos = np.empty((T, 2, 3))
    gmat = np.empty((T, 2, 9))
    hpos = np.empty((T, 2, 3))
    com = np.empty((T, 3))
    fg, hg = info.foot_geom_ids, info.hand_geom_ids
    # -- one kinematics pass per frame ---------------------------------------
    for t in range(T):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        site_pos[t] = d.site_xpos
        xpos[t] = d.xpos
        xmat[t] = d.xmat
        gpos[t] = d.geom_xpos[fg]
        gmat[t] = d.geom_xmat[fg]
        hpos[t] = d.geom_xpos[hg]
        com[t] = d.subtree_com[info.pelvis_id]
    # -- foot box corners: centre + R @ (sign * half size) --------------------
    R = gmat.reshape(T, 2, 3, 3)
    local = _CORNER_SIGNS[None, :, :] * info.foot_half_size[:, None, :]  # (2, 8, 3)
    corners = gpos[:, :, None, :] + np.einsum("tfij,fcj->tfci", R, local)
    hand_low = hpos.copy()
    hand_low[..., 2] -= info.hand_radius[None, :]
    com_vel = central_difference(com, rate)
    return Kinematics(
        fps=rate,
        site_names=info.site_names,
        site_pos=site_pos,
        body_names=info.body_names,
        body_pos=xpos[:, info.body_ids],
        body_rot=xmat[:, info.body_ids].reshape(T, nb, 3, 3),
        com=com,
        com_vel=com_vel,
        foot_corners=corners,
        hand_low=hand_low,
    )


def central_difference(x: np.ndarray, fps: float) -> np.ndarray:
    """Time derivative of ``(T, ...)`` samples at ``fps``: central inside, one-sided at the ends."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, 1.0 / fps, axis=0)


def lowest_point(points: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The lowest of several material points, and that point's own velocity.

    Args:
      points: ``(T, n, 3)`` positions of ``n`` points rigidly attached to one body
        (e.g. foot-box corners or foot keypoints).
      fps: frame rate.

    Returns:
      ``(pos, vel)``: ``(T, 3)`` position of the lowest point of each frame and
      ``(T, 3)`` the velocity of *that* point (central differences of its own
      track), so a foot rolling over its toe has a contact-point speed near 0.
    """
    p = np.asarray(points, float)
    idx = np.argmin(p[..., 2], axis=1)
    v = central_difference(p, fps)
    r = np.arange(len(p))
    return p[r, idx], v[r, idx]


def zero_pose_qpos(*, root_height: float | None = None) -> np.ndarray:
    """``(nq,)`` zero pose standing on the floor (identity rotations, straight limbs)."""
    m = humanoid_model()
    q = np.array(m.qpos0)
    if root_height is not None:
        q[2] = root_height
    return q
