"""The hand-chosen sensory vectors s of the feedback policies (§3), in the facing frame.

Each skill's s is a concatenation of named 3-vectors (``SENSOR_PARTS``):

- ``root_orient``: q_0, the root's tilt (rotation vector, heading removed);
- ``com``: c, the CoM relative to the root's ground projection;
- ``com_vel``: ċ, the CoM velocity;
- ``d_stance``: d, the vector from the CoM to the stance ankle;
- ``swing_foot``: the swing ankle relative to the root (jump, §3);
- ``stance_hand``/``feet``: the supporting hand, or both feet, relative to the
  CoM (vault phase 1 and drop-roll phases 2-3);
- ``hands``: both hands relative to the CoM (right, left; for a vault whose
  supporting hand is not tied to the stance side);
- ``root_angvel``: the root's angular velocity (an option beyond the paper's sets).

A deviation δs = s − s̃ is divided by each part's typical size
(``SENSOR_SCALE``) before it meets the policy matrix, so that one CMA step size
suits every entry. For a left-stance phase the deviation is mirrored into the
right-stance frame (y → −y), so one matrix serves both sides (ALGORITHMS.md §2).
"""

from __future__ import annotations

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.sim.features import SENSOR_SITES, Sensors, compute_sensors

#: Length of each named sensory part.
SENSOR_PARTS = {
    "root_orient": 3,
    "com": 3,
    "com_vel": 3,
    "d_stance": 3,
    "swing_foot": 3,
    "stance_hand": 3,
    "feet": 6,
    "hands": 6,
    "root_angvel": 3,
    "swing_foot_vel": 3,
}
#: Typical size of each part's deviation (rad, m, m/s): the unit of the policy's input.
SENSOR_SCALE = {
    "root_orient": 0.1,
    "com": 0.05,
    "com_vel": 0.3,
    "d_stance": 0.05,
    "swing_foot": 0.05,
    "stance_hand": 0.05,
    "feet": 0.05,
    "hands": 0.05,
    "root_angvel": 0.5,
    "swing_foot_vel": 0.5,
}
#: Whether each part is a position-like vector (mirrors y) or axial (mirrors x and z).
_AXIAL = {"root_orient", "root_angvel"}


def vector_size(parts: tuple[str, ...]) -> int:
    return sum(SENSOR_PARTS[p] for p in parts)


def scale_vector(parts: tuple[str, ...]) -> np.ndarray:
    return np.concatenate([np.full(SENSOR_PARTS[p], SENSOR_SCALE[p]) for p in parts])


def mirror_sign(parts: tuple[str, ...]) -> np.ndarray:
    """Elementwise sign that mirrors a sensory vector of these parts left/right."""
    out = []
    for p in parts:
        sign = (
            skeleton.mirror_axial(np.ones(3)) if p in _AXIAL else skeleton.mirror_points(np.ones(3))
        )
        out.append(np.tile(sign, SENSOR_PARTS[p] // 3))
    return np.concatenate(out)


def sensor_vector(s: Sensors, parts: tuple[str, ...], stance: np.ndarray) -> np.ndarray:
    """``(..., n)`` sensory vector of ``parts`` (``stance``: 0 right, 1 left, per row).

    For a left stance the feet are given in stance-first order, so that the
    mirrored vector means the same as a right-stance one.
    """
    stance = np.asarray(stance)
    left = (stance == 1)[..., None]
    out = []
    for p in parts:
        if p in ("root_orient", "com", "com_vel", "d_stance", "root_angvel"):
            out.append(getattr(s, p))
        elif p == "swing_foot":
            out.append(np.where(left, s.feet[..., 0, :], s.feet[..., 1, :]))
        elif p == "stance_hand":
            hand = np.where(left, s.hands[..., 1, :], s.hands[..., 0, :])
            out.append(hand - s.com)
        elif p == "hands":
            out.append(np.concatenate([s.hands[..., 0, :] - s.com, s.hands[..., 1, :] - s.com], -1))
        elif p == "feet":
            st = np.where(left, s.feet[..., 1, :], s.feet[..., 0, :])
            sw = np.where(left, s.feet[..., 0, :], s.feet[..., 1, :])
            out.append(np.concatenate([st - s.com, sw - s.com], axis=-1))
        else:
            raise ValueError(f"unknown sensory part {p!r}; known: {sorted(SENSOR_PARTS)}")
    return np.concatenate(out, axis=-1)


class StateSensor:
    """Sensors of full-physics states (one ``mj_forward`` each, on one ``MjData``)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self._sites = [model.site(n).id for n in SENSOR_SITES]
        self._com = model.sensor("com").adr[0]
        self._comv = model.sensor("com_vel").adr[0]

    def __call__(
        self, states: np.ndarray, stance: np.ndarray, frame_heading=None, level: float = 0.0
    ) -> Sensors:
        """Sensors of ``(n, nstate)`` states with the given ``(n,)`` stance sides.

        ``frame_heading`` (rad, scalar or ``(n,)``): the sensing frame's heading,
        the root's own yaw if None (:func:`~terrain_runner.sim.features.compute_sensors`).
        ``level`` (m): the ground level the heights are measured from, where the
        skill's own world had its floor (a run on a raised platform, a jump
        from it): the root, the CoM and the sites are lowered by it.
        """
        m, d = self.model, self.data
        states = np.atleast_2d(states)
        n = len(states)
        qpos = np.empty((n, m.nq))
        qvel = np.empty((n, m.nv))
        com = np.empty((n, 3))
        comv = np.empty((n, 3))
        sites = np.empty((n, len(self._sites), 3))
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        for i, s in enumerate(states):
            mujoco.mj_setState(m, d, s, spec)
            mujoco.mj_forward(m, d)
            qpos[i], qvel[i] = d.qpos, d.qvel
            com[i] = d.sensordata[self._com : self._com + 3]
            comv[i] = d.sensordata[self._comv : self._comv + 3]
            sites[i] = d.site_xpos[self._sites]
        if level:
            qpos[:, 2] -= level
            com[:, 2] -= level
            sites[:, :, 2] -= level
        site_map = {name: sites[:, k] for k, name in enumerate(SENSOR_SITES)}
        return compute_sensors(
            qpos, qvel, com, comv, site_map, stance=np.asarray(stance), frame_heading=frame_heading
        )
