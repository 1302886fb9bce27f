"""Vectorized quaternion helpers in MuJoCo's (w, x, y, z) order.

Thin wrappers over :class:`scipy.spatial.transform.Rotation` (which uses
x, y, z, w), so that the rest of the package never has to reorder components.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def to_rot(q: np.ndarray) -> Rotation:
    """``(..., 4)`` wxyz quaternions -> scipy ``Rotation`` (flattened)."""
    q = np.asarray(q, float).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def from_rot(r: Rotation, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """scipy ``Rotation`` -> wxyz quaternions with w >= 0, reshaped to ``shape + (4,)``."""
    q = np.atleast_2d(r.as_quat())[:, [3, 0, 1, 2]]
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
    return q if shape is None else q.reshape(*shape, 4)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of ``(..., 4)`` wxyz quaternions (broadcasting)."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    shape = a.shape[:-1]
    return from_rot(to_rot(a) * to_rot(b), shape)


def inv(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse) of unit quaternions."""
    q = np.array(q, float)
    q[..., 1:] *= -1
    return q


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """``(..., 4)`` quaternions -> ``(..., 3)`` rotation vectors (radians)."""
    q = np.asarray(q, float)
    return to_rot(q).as_rotvec().reshape(*q.shape[:-1], 3)


def from_rotvec(v: np.ndarray) -> np.ndarray:
    """``(..., 3)`` rotation vectors -> ``(..., 4)`` quaternions."""
    v = np.asarray(v, float)
    return from_rot(Rotation.from_rotvec(v.reshape(-1, 3)), v.shape[:-1])


def from_matrix(m: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 4)`` quaternions."""
    m = np.asarray(m, float)
    return from_rot(Rotation.from_matrix(m.reshape(-1, 3, 3)), m.shape[:-2])


def to_matrix(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    return to_rot(q).as_matrix().reshape(*q.shape[:-1], 3, 3)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 3)`` vectors by ``(..., 4)`` unit quaternions (broadcasting)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def yaw(q: np.ndarray) -> np.ndarray:
    """Heading angle (rad) of ``(..., 4)`` root quaternions: the yaw of the body x axis."""
    q = np.asarray(q, float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    fx = 1 - 2 * (y * y + z * z)  # x axis, world x component
    fy = 2 * (x * y + w * z)  # x axis, world y component
    return np.arctan2(fy, fx)


def yaw_quat(angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by ``angle`` (rad) about world z."""
    a = np.asarray(angle, float) / 2
    return np.stack([np.cos(a), np.zeros_like(a), np.zeros_like(a), np.sin(a)], axis=-1)


def slerp_series(times: np.ndarray, q: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """Slerp a ``(T, 4)`` quaternion series sampled at ``times`` to ``new_times``."""
    s = Slerp(np.asarray(times, float), to_rot(q))
    return from_rot(s(np.clip(new_times, times[0], times[-1])))


def canonical(q: np.ndarray) -> np.ndarray:
    """Normalize and flip each quaternion to w >= 0."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along a ``(T, 4)`` series so neighbours have positive dot products."""
    q = np.array(q, float)
    for t in range(1, len(q)):
        if np.dot(q[t], q[t - 1]) < 0:
            q[t] = -q[t]
    return q
