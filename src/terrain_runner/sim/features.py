"""The paper's sensory quantities, in the character's facing frame.

The facing frame is the world frame rotated by the root's heading (yaw) and
centred on the root's ground projection: x forward, y left, z up. Removing the
heading makes feedback policies independent of the running direction (§3;
``../shared/design/ALGORITHMS.md`` §2).

Everything here is vectorized over leading dimensions, so the same code serves
one ``MjData`` and a ``(nbatch, nstep)`` rollout record.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.motion import quat

#: Sites whose positions the sensors report.
FEET = ("right_ankle", "left_ankle")
SOLES = ("right_toe", "right_heel", "left_toe", "left_heel")
HANDS = ("right_wrist", "left_wrist")
SENSOR_SITES = FEET + SOLES + HANDS + ("head",)


@dataclass(frozen=True)
class Sensors:
    """Sensory quantities (leading shape ``...``), facing frame unless noted.

    Attributes:
      root_height: ``(...)`` root (pelvis) height above z = 0 (m).
      heading: ``(...)`` root yaw in the world (rad).
      root_vel: ``(..., 3)`` root linear velocity (m/s).
      root_orient: ``(..., 3)`` rotation vector of the root orientation with the
        frame's heading removed (rad): its tilt (and yaw error, in a given
        frame), q_0 of the paper.
      root_angvel: ``(..., 3)`` root angular velocity (rad/s).
      com: ``(..., 3)`` CoM relative to the root's ground projection (m).
      com_vel: ``(..., 3)`` CoM velocity (m/s).
      d_stance: ``(..., 3)`` vector from the CoM to the stance ankle (m), d.
      feet: ``(..., 2, 3)`` right and left ankle relative to the root's ground
        projection (m).
      hands: ``(..., 2, 3)`` right and left wrist, likewise.
      head: ``(..., 3)`` head centre relative to the CoM (m), d_h of Eq. 8.
    """

    root_height: np.ndarray
    heading: np.ndarray
    root_vel: np.ndarray
    root_orient: np.ndarray
    root_angvel: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    d_stance: np.ndarray
    feet: np.ndarray
    hands: np.ndarray
    head: np.ndarray


def to_facing(heading: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world vectors ``(..., 3)`` into the facing frame of ``heading`` (rad)."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    x, y, z = v[..., 0:1], v[..., 1:2], v[..., 2:3]
    return np.concatenate([c * x + s * y, -s * x + c * y, z], axis=-1)


def compute_sensors(
    qpos: np.ndarray,
    qvel: np.ndarray,
    com: np.ndarray,
    com_vel: np.ndarray,
    sites: dict[str, np.ndarray],
    *,
    stance: np.ndarray | int = 0,
    frame_heading: np.ndarray | float | None = None,
) -> Sensors:
    """Sensors from raw arrays.

    Args:
      qpos: ``(..., nq)``; qvel: ``(..., nv)``.
      com, com_vel: ``(..., 3)`` whole-body CoM and its velocity (world).
      sites: world positions ``(..., 3)`` of at least :data:`SENSOR_SITES`.
      stance: 0 for right stance, 1 for left (scalar or ``(...)`` array).
      frame_heading: the heading (rad) of the frame the quantities are given
        in; None is the root's own yaw. A running pelvis yaws ±10° within each
        step, so a feedback policy senses in a steadier frame, the desired
        direction of travel, and sees its yaw error in ``root_orient``.
    """
    qpos = np.asarray(qpos, float)
    qvel = np.asarray(qvel, float)
    root = qpos[..., 0:3]
    q0 = qpos[..., 3:7]
    if frame_heading is None:
        heading = quat.yaw(q0)
    else:
        heading = np.broadcast_to(np.asarray(frame_heading, float), q0.shape[:-1])
    ground = root * np.array([1.0, 1.0, 0.0])

    def rel(p: np.ndarray) -> np.ndarray:
        return to_facing(heading, np.asarray(p) - ground)

    tilt = quat.mul(quat.inv(quat.yaw_quat(heading)), q0)
    angvel_world = quat.rotate(q0, qvel[..., 3:6])  # qvel[3:6] is in the root frame
    feet = np.stack([rel(sites[f]) for f in FEET], axis=-2)
    hands = np.stack([rel(sites[h]) for h in HANDS], axis=-2)
    com_f = rel(com)
    right_stance = (np.asarray(stance) == 0)[..., None]
    d_stance = np.where(right_stance, feet[..., 0, :], feet[..., 1, :]) - com_f
    return Sensors(
        root_height=root[..., 2],
        heading=quat.yaw(q0) if frame_heading is not None else heading,
        root_vel=to_facing(heading, qvel[..., 0:3]),
        root_orient=quat.to_rotvec(tilt),
        root_angvel=to_facing(heading, angvel_world),
        com=com_f,
        com_vel=to_facing(heading, np.asarray(com_vel)),
        d_stance=d_stance,
        feet=feet,
        hands=hands,
        head=to_facing(heading, np.asarray(sites["head"]) - np.asarray(com)),
    )


def sensors_from_data(
    model: mujoco.MjModel, data: mujoco.MjData, *, stance: int | None = None
) -> Sensors:
    """Sensors of one ``MjData`` (after ``mj_forward`` or ``mj_step``).

    With ``stance=None`` the stance foot is the one whose sole is lower.
    """
    sites = {n: np.array(data.site(n).xpos) for n in SENSOR_SITES}
    if stance is None:
        r = min(sites["right_toe"][2], sites["right_heel"][2])
        left = min(sites["left_toe"][2], sites["left_heel"][2])
        stance = 0 if r <= left else 1
    return compute_sensors(
        data.qpos,
        data.qvel,
        np.array(data.sensor("com").data),
        np.array(data.sensor("com_vel").data),
        sites,
        stance=stance,
    )


def site_ids(model: mujoco.MjModel, names=SENSOR_SITES) -> np.ndarray:
    return np.array([model.site(n).id for n in names])


def contact_sensor_slice(model: mujoco.MjModel) -> slice:
    """The sensordata slice holding one 'contact found' count per character body."""
    first = model.sensor(f"contact_{skeleton.BODY_NAMES[0]}").adr[0]
    return slice(first, first + len(skeleton.BODY_NAMES))
