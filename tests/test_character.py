import mujoco
import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig, ServoGains, build_humanoid_model


def test_skeleton_matches_model(model):
    assert (model.nq, model.nv, model.nu) == (skeleton.NQ, skeleton.NV, skeleton.NU)
    assert [model.body(i).name for i in range(1, model.nbody)] == list(skeleton.BODY_NAMES)
    assert model.nbody - 1 == 15
    for j in skeleton.JOINTS:
        mj = model.joint(j.name)
        assert mj.qposadr[0] == j.qpos_adr and mj.dofadr[0] == j.qvel_adr
        want = (
            mujoco.mjtJoint.mjJNT_BALL if j.kind == skeleton.BALL else mujoco.mjtJoint.mjJNT_HINGE
        )
        assert mj.type[0] == want
        for k in range(j.nv):
            assert model.actuator_trnid[j.ctrl_adr + k, 0] == mj.id
            np.testing.assert_array_equal(
                model.actuator_gear[j.ctrl_adr + k, :3][: j.nv], np.eye(j.nv)[k]
            )


def test_height_mass_and_physics_options(model):
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    assert d.site("head_top").xpos[2] == pytest.approx(1.70, abs=1e-9)
    sole = min(d.site(s).xpos[2] for s in ("right_toe", "right_heel", "left_toe", "left_heel"))
    assert sole == pytest.approx(0.0, abs=1e-9)
    assert model.body_mass.sum() == pytest.approx(70.0)
    assert model.opt.timestep == 0.002
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    floor = model.geom("floor").id
    assert model.geom_friction[floor, 0] == pytest.approx(0.8)
    assert np.allclose(model.geom_friction[model.geom_bodyid > 0, 0], 0.8)


def test_servos_are_pd_with_kd_tenth_of_kp_and_limited(model):
    kp = model.actuator_gainprm[:, 0]
    assert np.allclose(model.actuator_biasprm[:, 1], -kp)
    assert np.allclose(model.actuator_biasprm[:, 2], -0.1 * kp)
    assert model.actuator_forcelimited.all()
    assert (model.actuator_forcerange[:, 1] > 0).all()


def test_mirror_maps_are_involutions():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, skeleton.NQ))
    v = rng.normal(size=(5, skeleton.NV))
    u = rng.normal(size=(5, skeleton.NU))
    np.testing.assert_array_equal(skeleton.mirror_qpos(skeleton.mirror_qpos(q)), q)
    np.testing.assert_array_equal(skeleton.mirror_qvel(skeleton.mirror_qvel(v)), v)
    np.testing.assert_array_equal(skeleton.mirror_action(skeleton.mirror_action(u)), u)


def test_mirrored_pose_is_mirror_image(model):
    """FK of the mirrored pose is the reflection (y -> -y) of FK of the pose, left/right swapped."""
    rng = np.random.default_rng(1)
    from terrain_runner.motion import quat

    q = model.qpos0.copy()
    q[0:3] = [0.3, 0.2, 0.9]
    q[3:7] = quat.from_rotvec(rng.normal(0, 0.3, 3))
    for j in skeleton.JOINTS:
        if j.kind == skeleton.BALL:
            q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec(rng.normal(0, 0.5, 3))
        else:
            q[j.qpos_adr] = 0.7
    d1, d2 = mujoco.MjData(model), mujoco.MjData(model)
    d1.qpos[:] = q
    d2.qpos[:] = skeleton.mirror_qpos(q)
    mujoco.mj_kinematics(model, d1)
    mujoco.mj_kinematics(model, d2)
    for name in ("right_toe", "left_wrist", "head_top", "right_knee", "left_elbow"):
        a = d1.site(name).xpos * [1, -1, 1]
        b = d2.site(skeleton.mirror_name(name)).xpos
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_config_is_validated():
    with pytest.raises(ValueError, match="height"):
        HumanoidConfig(height=-1.0)
    with pytest.raises(ValueError, match="positive"):
        ServoGains(kp=0.0, torque_limit=10.0)
    taller = build_humanoid_model(HumanoidConfig(height=1.9))
    d = mujoco.MjData(taller)
    mujoco.mj_forward(taller, d)
    assert d.site("head_top").xpos[2] == pytest.approx(1.9)
