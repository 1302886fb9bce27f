import mujoco
import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.errors import SimulationError
from terrain_runner.motion import quat
from terrain_runner.sim.features import compute_sensors, sensors_from_data, to_facing
from terrain_runner.sim.simulation import (
    Simulation,
    get_state,
    is_blown_up,
    joint_rotations,
    make_state,
    pd_targets,
    set_state,
)
from terrain_runner.sim.stand import standing_test


def random_pose(model, rng):
    q = model.qpos0.copy()
    for j in skeleton.JOINTS:
        if j.kind == skeleton.BALL:
            q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec(rng.normal(0, 0.4, 3))
        else:
            q[j.qpos_adr] = rng.uniform(0.1, 1.5)
    return q


def test_pd_targets_roundtrip_and_hold_pose(model):
    rng = np.random.default_rng(0)
    q = random_pose(model, rng)
    u = pd_targets(q)
    back = joint_rotations(u)
    for j in skeleton.JOINTS:
        a, b = back[j.qpos_adr - 7 : j.qpos_adr - 7 + j.nq], q[j.qpos_adr : j.qpos_adr + j.nq]
        if j.kind == skeleton.BALL:
            assert abs(abs(np.dot(a, b)) - 1) < 1e-12
        else:
            assert a[0] == pytest.approx(b[0])
    # the servo's actuator length equals the target when the joint is at the pose
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_forward(model, d)
    np.testing.assert_allclose(d.actuator_length, u, atol=1e-9)


def test_velocity_lead_makes_true_pd(model):
    """target = pose + (kd/kp) * velocity gives zero servo force on the reference."""
    rng = np.random.default_rng(1)
    q = random_pose(model, rng)
    v = rng.normal(0, 1.0, model.nv)
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, v
    d.ctrl[:] = pd_targets(q, v, kd_ratio=0.1)
    mujoco.mj_forward(model, d)
    np.testing.assert_allclose(d.actuator_force, 0.0, atol=1e-7)


def test_state_roundtrip_replays_identically(model):
    rng = np.random.default_rng(2)
    sim = Simulation(model)
    sim.reset(model.qpos0, rng.normal(0, 0.2, model.nv))
    u = pd_targets(model.qpos0)
    for _ in range(50):
        sim.step(u)
    saved = sim.get_state()
    for _ in range(100):
        sim.step(u)
    end_a = sim.get_state()
    other = Simulation(model)
    other.set_state(saved)
    for _ in range(100):
        other.step(u)
    # two fresh MjData replaying from the saved state (warm-start zeroed) agree
    # exactly, and agree with the original run up to its warm-start difference
    third = Simulation(model)
    third.set_state(saved)
    for _ in range(100):
        third.step(u)
    np.testing.assert_array_equal(other.get_state(), third.get_state())
    np.testing.assert_allclose(other.get_state(), end_a, atol=1e-6)


def test_blow_up_is_detected(model):
    assert is_blown_up(np.full(model.nq, np.nan), np.zeros(model.nv))
    assert is_blown_up(model.qpos0, np.full(model.nv, 1e4))
    assert not is_blown_up(model.qpos0, np.zeros(model.nv))
    sim = Simulation(model)
    q = model.qpos0.copy()
    sim.reset(q, np.full(model.nv, 1e12))
    with pytest.raises(SimulationError, match="blew up"):
        sim.step(pd_targets(q), nstep=5)


def test_contacts_of_standing_character(model):
    sim = Simulation(model)
    sim.reset(model.qpos0)
    sim.step(pd_targets(model.qpos0), nstep=20)
    assert sim.bodies_in_contact() == {"right_foot", "left_foot"}
    assert all(c.other == "floor" and c.force > 0 for c in sim.contacts())


def test_facing_frame_removes_heading(model):
    rng = np.random.default_rng(3)
    q = random_pose(model, rng)
    q[0:3] = [1.0, 2.0, 0.9]
    v = rng.normal(0, 1, model.nv)
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_forward(model, d)
    a = sensors_from_data(model, d, stance=0)
    # turn the whole state by 70 degrees about z through the origin
    yaw = np.deg2rad(70)
    rz = quat.yaw_quat(yaw)
    q2 = q.copy()
    q2[0:3] = quat.rotate(rz, q[0:3])
    q2[3:7] = quat.mul(rz, q[3:7])
    v2 = v.copy()
    v2[0:3] = quat.rotate(rz, v[0:3])  # angular velocity is in the root frame: unchanged
    d.qpos[:], d.qvel[:] = q2, v2
    mujoco.mj_forward(model, d)
    b = sensors_from_data(model, d, stance=0)
    assert b.heading == pytest.approx(a.heading + yaw)
    for f in (
        "root_height",
        "root_vel",
        "root_orient",
        "root_angvel",
        "com",
        "com_vel",
        "d_stance",
        "feet",
        "hands",
        "head",
    ):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), atol=1e-9, err_msg=f)


def test_sensors_are_vectorized():
    heading = np.array([0.0, np.pi / 2])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(to_facing(heading, v), [[1, 0, 0], [1, 0, 0]], atol=1e-12)
    T = 4
    qpos = np.tile(np.r_[0, 0, 0.9, 1, 0, 0, 0, np.zeros(36)], (T, 1))
    sites = {
        n: np.zeros((T, 3))
        for n in ("right_ankle", "left_ankle", "right_wrist", "left_wrist", "head")
    }
    sites["left_ankle"][:] = [0, 0.1, 0]
    s = compute_sensors(
        qpos,
        np.zeros((T, 34)),
        np.tile([0, 0, 1.0], (T, 1)),
        np.zeros((T, 3)),
        sites,
        stance=np.array([0, 1, 0, 1]),
    )
    np.testing.assert_allclose(s.d_stance[1], [0, 0.1, -1.0])
    np.testing.assert_allclose(s.d_stance[0], [0, 0.0, -1.0])


def test_standing_for_five_seconds_under_pd_alone():
    res = standing_test(seconds=5.0)
    print("root height (m) over time:", [round(h, 4) for h in res["root_height_m"]])
    print("gains:", res["gains"])
    assert res["passed"]
    assert res["max_root_height_change_m"] < 0.03
    assert res["non_foot_contacts"] == []
    assert res["final_head_height_m"] > 1.6


def test_make_and_set_state(model):
    s = make_state(model, model.qpos0, np.ones(model.nv) * 0.1, time=1.5)
    d = mujoco.MjData(model)
    set_state(model, d, s)
    assert d.time == 1.5 and np.allclose(d.qvel, 0.1)
    np.testing.assert_array_equal(get_state(model, d), s)
