"""Forward kinematics of clips on our humanoid."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.kinematics import (
    central_difference,
    forward_kinematics,
    humanoid_model,
    lowest_point,
    model_info,
    zero_pose_qpos,
)


def _still(q: np.ndarray, n: int = 3, fps: float = 30.0) -> MotionClip:
    return MotionClip(qpos=np.repeat(q[None], n, axis=0), fps=fps)


def _random_qpos(rng: np.random.Generator) -> np.ndarray:
    q = zero_pose_qpos()
    q[0:3] += rng.normal(scale=0.2, size=3)
    q[3:7] = quat.from_rotvec(rng.normal(scale=0.5, size=3))
    for j in skeleton.JOINTS:
        if j.kind == skeleton.BALL:
            q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec(rng.normal(scale=0.6, size=3))
        else:
            q[j.qpos_adr] = rng.uniform(0.0, 2.0)
    return q


def test_zero_pose_head_top_soles_and_com():
    kin = forward_kinematics(_still(zero_pose_qpos()))
    cfg = HumanoidConfig()
    np.testing.assert_allclose(kin.site("head_top")[:, 2], cfg.height, atol=1e-9)
    np.testing.assert_allclose(kin.sole_height, 0.0, atol=1e-9)
    # toe and heel sites are on the sole
    for s in ("right_toe", "right_heel", "left_toe", "left_heel"):
        np.testing.assert_allclose(kin.site(s)[:, 2], 0.0, atol=1e-9)
    # whole-body CoM of an adult standing: about 55 % of the height
    assert 0.90 <= kin.com[0, 2] <= 1.00
    assert abs(kin.com[0, 1]) < 1e-9  # left/right symmetric
    np.testing.assert_allclose(kin.com_vel, 0.0, atol=1e-12)
    # hands hang beside the hips, above the floor
    assert np.all(kin.hand_low[0, :, 2] > 0.5)


def test_shapes_and_names():
    rng = np.random.default_rng(0)
    q = np.stack([_random_qpos(rng) for _ in range(5)])
    kin = forward_kinematics(MotionClip(qpos=q, fps=50.0))
    m = humanoid_model()
    assert kin.site_pos.shape == (5, m.nsite, 3)
    assert kin.body_pos.shape == (5, len(skeleton.BODY_NAMES), 3)
    assert kin.body_rot.shape == (5, len(skeleton.BODY_NAMES), 3, 3)
    assert kin.foot_corners.shape == (5, 2, 8, 3)
    assert kin.hand_low.shape == (5, 2, 3)
    assert kin.com.shape == kin.com_vel.shape == (5, 3)
    assert "head_top" in kin.site_names and "left_wrist" in kin.site_names
    # rotations are proper rotations
    R = kin.body_rot.reshape(-1, 3, 3)
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    # an array works too
    kin2 = forward_kinematics(q, fps=50.0)
    np.testing.assert_allclose(kin2.site_pos, kin.site_pos, atol=1e-12)


def test_matches_a_plain_mujoco_loop():
    rng = np.random.default_rng(1)
    q = np.stack([_random_qpos(rng) for _ in range(4)])
    kin = forward_kinematics(q, fps=30.0)
    m = humanoid_model()
    d = mujoco.MjData(m)
    pelvis = m.body("pelvis").id
    for t in range(4):
        d.qpos[:] = q[t]
        mujoco.mj_forward(m, d)
        np.testing.assert_array_equal(kin.site_pos[t], d.site_xpos)
        np.testing.assert_allclose(kin.com[t], d.subtree_com[pelvis], atol=1e-12)
        np.testing.assert_allclose(
            kin.body_position("right_shin")[t], d.xpos[m.body("right_shin").id]
        )


def test_sole_is_the_lowest_box_corner():
    rng = np.random.default_rng(2)
    q = np.stack([_random_qpos(rng) for _ in range(20)])
    kin = forward_kinematics(q, fps=30.0)
    info = model_info()
    m = humanoid_model()
    d = mujoco.MjData(m)
    for t in range(20):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        for f, g in enumerate(info.foot_geom_ids):
            R = d.geom_xmat[g].reshape(3, 3)
            # lowest point of a box: centre minus |R_z| . half sizes
            low = d.geom_xpos[g, 2] - np.abs(R[2]) @ info.foot_half_size[f]
            assert kin.sole_height[t, f] == pytest.approx(low, abs=1e-12)
    # never above the toe or heel sites (which lie on the sole)
    assert np.all(kin.sole_height[:, 0] <= kin.site("right_toe")[:, 2] + 1e-12)
    assert np.all(kin.sole_height[:, 1] <= kin.site("left_heel")[:, 2] + 1e-12)


def test_tilted_foot_sole_is_below_the_sites():
    q = zero_pose_qpos()
    j = skeleton.JOINT_BY_NAME["right_ankle"]
    # rolled about its long axis: a side edge of the box, not the toe/heel
    # sites on the sole's centre line, touches first
    q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec([0.4, 0.0, 0.0])
    kin = forward_kinematics(_still(q))
    sites = min(kin.site("right_toe")[0, 2], kin.site("right_heel")[0, 2])
    assert kin.sole_height[0, 0] < sites - 0.005
    assert kin.sole_height[0, 1] == pytest.approx(0.0, abs=1e-9)


def test_com_velocity_of_a_translating_clip():
    T, fps = 30, 60.0
    q = np.repeat(zero_pose_qpos()[None], T, axis=0)
    q[:, 0] = 2.0 * np.arange(T) / fps  # 2 m/s forward
    kin = forward_kinematics(MotionClip(qpos=q, fps=fps))
    np.testing.assert_allclose(kin.com_vel, np.broadcast_to([2.0, 0.0, 0.0], (T, 3)), atol=1e-9)


def test_central_difference_and_lowest_point_velocity():
    fps = 10.0
    t = np.arange(11) / fps
    x = np.stack([t**2, 3 * t, np.zeros_like(t)], axis=1)
    v = central_difference(x, fps)
    np.testing.assert_allclose(v[1:-1, 0], 2 * t[1:-1], atol=1e-12)
    np.testing.assert_allclose(v[:, 1], 3.0)
    # two points of a rolling body: the lowest one's own velocity is reported
    still = np.zeros((11, 3))
    moving = np.stack([t, np.zeros_like(t), 0.1 + 0 * t], axis=1)
    pos, vel = lowest_point(np.stack([still, moving], axis=1), fps)
    np.testing.assert_allclose(pos, still)
    np.testing.assert_allclose(vel, 0.0)


def test_model_is_cached_and_fk_is_fast():
    assert humanoid_model() is humanoid_model()
    rng = np.random.default_rng(3)
    q = np.repeat(_random_qpos(rng)[None], 900, axis=0)
    clip = MotionClip(qpos=q, fps=60.0)
    forward_kinematics(clip)  # warm up
    t0 = time.perf_counter()
    forward_kinematics(clip)
    assert time.perf_counter() - t0 < 0.5
