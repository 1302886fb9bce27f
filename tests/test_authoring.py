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
