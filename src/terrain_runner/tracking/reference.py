"""The kinematic target that SAMCON tracks, sampled at the physics rate.

A :class:`TrackingReference` holds, for every physics step of the clip's
control fragments, the clip pose and velocity, the base PD targets
``ã⁰(t) = q̃(t) + (kd/kp) q̃̇(t)`` (the velocity lead that removes the servo lag,
``../shared/design/ALGORITHMS.md`` §1), and the quantities the SAMCON cost
compares against: joint rotations, root orientation and angular velocity, CoM
and its velocity, and the positions of the sensor sites (feet, soles, hands,
head).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.kinematics import humanoid_model
from terrain_runner.sim.features import SENSOR_SITES, site_ids
from terrain_runner.sim.simulation import pd_targets


@dataclass(frozen=True)
class TrackingReference:
    """The clip on the physics time grid.

    Step ``i`` is time ``i * dt``; there are ``n_fragments * fragment_steps + 1``
    steps. Fragment ``k`` covers steps ``k*F .. (k+1)*F``.

    Attributes:
      clip: the (edited) clip being tracked.
      dt: physics timestep (s).
      fragment_steps: F, physics steps per control fragment.
      qpos, qvel: ``(S, nq)``, ``(S, nv)`` clip pose and velocity.
      ctrl: ``(S, nu)`` base PD targets with velocity lead.
      com, com_vel: ``(S, 3)`` clip CoM and its velocity (world).
      sites: ``(S, len(SENSOR_SITES), 3)`` clip sensor-site positions.
      angvel: ``(S, 3)`` root angular velocity in the world frame.
    """

    clip: MotionClip
    dt: float
    fragment_steps: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    sites: np.ndarray
    angvel: np.ndarray

    @property
    def n_fragments(self) -> int:
        return (len(self.qpos) - 1) // self.fragment_steps

    @property
    def n_steps(self) -> int:
        return len(self.qpos) - 1

    @property
    def fragment_duration(self) -> float:
        return self.fragment_steps * self.dt

    def fragment_slice(self, k: int) -> slice:
        """Steps of fragment ``k``'s controls: ``k*F .. (k+1)*F - 1``."""
        return slice(k * self.fragment_steps, (k + 1) * self.fragment_steps)


def build_reference(
    clip: MotionClip,
    *,
    dt: float = 0.002,
    fragment_duration: float = 0.1,
    kd_ratio: float = 0.1,
    n_fragments: int | None = None,
) -> TrackingReference:
    """Sample ``clip`` on the physics grid, for as many whole fragments as it holds."""
    F = int(round(fragment_duration / dt))
    if F < 1:
        raise ValueError(f"fragment_duration {fragment_duration} is shorter than dt {dt}")
    K = int(np.floor((clip.duration + dt / 2) / (F * dt)))
    if n_fragments is not None:
        K = min(K, int(n_fragments))
    if K < 1:
        raise ValueError(f"clip {clip.name!r} ({clip.duration:.3f} s) holds no whole fragment")
    t = np.minimum(np.arange(K * F + 1) * dt, clip.duration)
    qpos = clip.sample(t)
    v_clip = clip.qvel()
    qvel = np.stack([np.interp(t, clip.times, v_clip[:, i]) for i in range(v_clip.shape[1])], 1)
    com, com_vel, sites = _sensed(qpos, qvel)
    return TrackingReference(
        clip=clip,
        dt=dt,
        fragment_steps=F,
        qpos=qpos,
        qvel=qvel,
        ctrl=pd_targets(qpos, qvel, kd_ratio=kd_ratio),
        com=com,
        com_vel=com_vel,
        sites=sites,
        angvel=quat.rotate(qpos[:, 3:7], qvel[:, 3:6]),
    )


def _sensed(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CoM, CoM velocity and sensor sites of each (qpos, qvel), as the simulator senses them."""
    m = humanoid_model()
    d = mujoco.MjData(m)
    sid = site_ids(m, SENSOR_SITES)
    com = np.empty((len(qpos), 3))
    com_vel = np.empty((len(qpos), 3))
    sites = np.empty((len(qpos), len(sid), 3))
    for i in range(len(qpos)):
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(m, d)
        com[i] = d.sensor("com").data
        com_vel[i] = d.sensor("com_vel").data
        sites[i] = d.site_xpos[sid]
    return com, com_vel, sites
