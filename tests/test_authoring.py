"""Clip edits that need kinematics: lateral CoM smoothing and ballistic flight."""

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.motion.authoring import ballistic_flight, smooth_lateral_com
from terrain_runner.motion.contacts import clip_contacts
from terrain_runner.motion.kinematics import forward_kinematics
from terrain_runner.motion.load import load_clip


def test_ballistic_flight_makes_the_com_fall_at_g():
    clip = load_clip("run").symmetric_cycle()
    kin0 = forward_kinematics(clip)
    out = ballistic_flight(clip)
    kin = forward_kinematics(out)
    stance = clip_contacts(kin0, bodies=skeleton.FOOT_BODIES).masks().any(axis=1)
    flight = np.nonzero(~stance)[0]
    assert len(flight) >= 3
    # second differences of CoM height inside a flight phase: -g dt^2
    dt = 1 / clip.fps
    i = flight[1:-1]
    i = i[(~stance[i - 1]) & (~stance[i + 1])]
    acc = (kin.com[i + 1, 2] - 2 * kin.com[i, 2] + kin.com[i - 1, 2]) / dt**2
    np.testing.assert_allclose(acc, -9.81, atol=0.05)
    before = (kin0.com[i + 1, 2] - 2 * kin0.com[i, 2] + kin0.com[i - 1, 2]) / dt**2
    assert np.abs(before + 9.81).max() > 1.0  # the source was not ballistic
    # stance frames are untouched
    np.testing.assert_array_equal(out.qpos[stance], clip.qpos[stance])


def test_smooth_lateral_com_removes_the_sideways_jump():
    clip = load_clip("run").symmetric_cycle()
    y0 = forward_kinematics(clip).com[:, 1]
    y1 = forward_kinematics(smooth_lateral_com(clip)).com[:, 1]
    assert np.abs(np.diff(y1)).max() < np.abs(np.diff(y0)).max()
    assert abs(y1.mean() - y0.mean()) < 0.01


def test_stride_scaled_shortens_the_stride_with_planted_feet():
    from terrain_runner.motion.authoring import stride_scaled

    clip = smooth_lateral_com(load_clip("run").symmetric_cycle())
    out = stride_scaled(clip, gamma=0.7)
    speed = lambda c: (c.qpos[-1, 0] - c.qpos[0, 0]) / c.duration  # noqa: E731
    assert abs(speed(out) - 0.7 * speed(clip)) < 1e-9
    kin0, kin = forward_kinematics(clip), forward_kinematics(out)
    x0 = clip.qpos[0, 0]
    for side in ("right", "left"):
        for site in ("ankle", "toe", "heel"):
            p0, p = kin0.site(f"{side}_{site}"), kin.site(f"{side}_{site}")
            # every foot point's forward coordinate is the scaled one, its height kept
            np.testing.assert_allclose(p[:, 0] - x0, 0.7 * (p0[:, 0] - x0), atol=0.04)
            np.testing.assert_allclose(p[:, 2], p0[:, 2], atol=0.04)
    # the upper body keeps its joint angles
    for name in ("chest", "neck", "right_shoulder", "left_elbow"):
        j = skeleton.JOINT_BY_NAME[name]
        s = slice(j.qpos_adr, j.qpos_adr + j.nq)
        np.testing.assert_allclose(out.qpos[:, s], clip.qpos[:, s], atol=1e-3)
    # while a foot is planted in the source it is planted in the result
    stance = clip_contacts(kin0, bodies=skeleton.FOOT_BODIES).masks()
    for i, side in enumerate(("right", "left")):
        vx = np.diff(kin.site(f"{side}_heel")[:, 0]) * clip.fps
        planted = stance[:-1, i] & stance[1:, i]
        assert planted.sum() >= 3
        assert np.abs(vx[planted]).max() < 0.5 * np.abs(vx).max()
    assert "stride x0.7" in out.source


def test_stride_scaled_lower_root_reaches_a_long_stride():
    """Past the legs' reach with the root's height held, lowering the root brings the feet there."""
    import re

    from terrain_runner.motion.authoring import stride_scaled

    clip = smooth_lateral_com(load_clip("run").symmetric_cycle())
    held = stride_scaled(clip, gamma=1.3)
    low = stride_scaled(clip, gamma=1.3, lower_root=True)
    miss = lambda c: float(re.search(r"IK miss ([0-9.]+) m", c.source).group(1))  # noqa: E731
    assert miss(held) > 0.15  # out of reach: the source says so
    assert miss(low) < 0.5 * miss(held)
    # the root is only lowered; its forward and lateral position and its orientation are kept
    np.testing.assert_allclose(low.qpos[:, [0, 1, 3, 4, 5, 6]], held.qpos[:, [0, 1, 3, 4, 5, 6]])
    assert np.all(low.qpos[:, 2] <= held.qpos[:, 2] + 1e-12)
    assert (held.qpos[:, 2] - low.qpos[:, 2]).max() > 0.05
    assert "root lowered" in low.source


def test_stride_scaled_refuses_a_bad_gamma():
    import pytest

    from terrain_runner.motion.authoring import stride_scaled

    with pytest.raises(ValueError, match="gamma"):
        stride_scaled(load_clip("run"), gamma=0.0)
