"""The batched path against a plain Python mj_step loop, bit for bit."""

import mujoco
import numpy as np
import pytest

from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout, rollout_loop
from terrain_runner.sim.simulation import make_state, pd_targets


@pytest.fixture
def inputs(model):
    rng = np.random.default_rng(0)
    states = np.stack(
        [make_state(model, model.qpos0, rng.normal(0, 0.3, model.nv)) for _ in range(5)]
    )
    ctrl = pd_targets(model.qpos0) + rng.normal(0, 0.2, (5, 120, model.nu))
    return states, ctrl


@pytest.mark.parametrize("nthread", [1, 2])
def test_batched_matches_python_loop_bit_for_bit(model, inputs, nthread):
    states, ctrl = inputs
    fast = BatchRollout(model, nthread=nthread).rollout(states, ctrl)
    slow = rollout_loop(model, states, ctrl)
    for field in ("end_state", "qpos", "qvel", "sensordata", "sites"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=field)
    assert not fast.failed.any() and not slow.failed.any()


def test_repeated_calls_are_deterministic(model, inputs):
    states, ctrl = inputs
    r = BatchRollout(model, nthread=2)
    a, b = r.rollout(states, ctrl), r.rollout(states, ctrl)
    np.testing.assert_array_equal(a.end_state, b.end_state)


def test_broadcasting_one_state_many_controls(model, inputs):
    states, ctrl = inputs
    r = BatchRollout(model, nthread=2).rollout(states[:1], ctrl)
    assert r.qpos.shape == (5, 120, model.nq)
    one = BatchRollout(model, nthread=1).rollout(states[0], ctrl[3])
    np.testing.assert_array_equal(one.end_state[0], r.end_state[3])


def test_end_state_continues_the_rollout(model, inputs):
    """Two chained fragments equal one long fragment (state restore is exact)."""
    states, ctrl = inputs
    r = BatchRollout(model, nthread=2)
    whole = r.rollout(states, ctrl)
    first = r.rollout(states, ctrl[:, :60])
    second = r.rollout(first.end_state, ctrl[:, 60:])
    # restoring zeroes the solver warm-start, so allow round-off-level differences
    np.testing.assert_allclose(second.end_state, whole.end_state, atol=1e-6)


def test_blow_up_is_a_failure_of_that_rollout_only(model, inputs):
    states, ctrl = inputs
    bad = states.copy()
    bad[2, 1 + model.nq :] = 1e12  # an exploding velocity
    bad[4, 1 + model.nq] = np.nan
    res = BatchRollout(model, nthread=2).rollout(bad, ctrl)
    assert res.failed.tolist() == [False, False, True, False, True]
    assert (res.fail_step[[2, 4]] >= 0).all() and (res.fail_step[[0, 1, 3]] == -1).all()
    good = BatchRollout(model, nthread=2).rollout(states, ctrl)
    np.testing.assert_array_equal(res.end_state[[0, 1, 3]], good.end_state[[0, 1, 3]])


def test_one_step_rollouts_report_a_blow_up_too(model, inputs):
    """A one-step call (a policy acting every step) fails only the bad rollout, and raises nothing."""
    states, ctrl = inputs
    bad = states.copy()
    bad[1, 1 + model.nq] = np.nan
    res = BatchRollout(model, nthread=1).rollout(bad, ctrl[:, :1])
    assert res.failed.tolist() == [False, True, False, False, False]
    assert res.fail_step[1] == 0 and (res.fail_step[[0, 2, 3, 4]] == -1).all()


def test_contact_sensors_report_feet_on_floor(model):
    s = make_state(model, model.qpos0)
    res = BatchRollout(model, nthread=1).rollout(s, np.tile(pd_targets(model.qpos0), (1, 50, 1)))
    found = res.sensordata[0, -1, contact_sensor_slice(model)]
    from terrain_runner.character.skeleton import BODY_NAMES

    touching = {b for b, n in zip(BODY_NAMES, found, strict=True) if n > 0}
    assert touching == {"right_foot", "left_foot"}


def test_bad_shapes_are_rejected(model, inputs):
    states, ctrl = inputs
    r = BatchRollout(model, nthread=1)
    with pytest.raises(ValueError, match="columns"):
        r.rollout(states[:, :10], ctrl)
    with pytest.raises(ValueError, match="ctrl"):
        r.rollout(states, ctrl[..., :5])


def test_pushes_match_python_loop_and_move_the_root(model, inputs):
    """External wrenches (robustness pushes) take the same path as a plain loop."""
    states, ctrl = inputs
    xfrc = np.zeros((5, ctrl.shape[1], model.nbody, 6))
    pelvis = model.body("pelvis").id
    xfrc[:, 20:70, pelvis, 1] = 300.0  # 300 N sideways for 0.1 s
    fast = BatchRollout(model, nthread=2).rollout(states, ctrl, xfrc=xfrc)
    slow = rollout_loop(model, states, ctrl, xfrc=xfrc)
    np.testing.assert_array_equal(fast.qpos, slow.qpos)
    free = BatchRollout(model, nthread=2).rollout(states, ctrl)
    # 300 N x 0.1 s on 70 kg is about 0.43 m/s of sideways velocity
    dv = fast.qvel[:, 70, 1] - free.qvel[:, 70, 1]
    assert np.all(dv > 0.2), dv


def test_hand_box_joint_holds_the_hand_and_matches_the_loop():
    """The vault's grip (a connect constraint switched per trial) pins the hand where it is."""
    from conftest import REPO

    from terrain_runner.tracking import artifact
    from terrain_runner.tracking.track import scene_model

    m = scene_model("track-vault")
    arrays = artifact.load_tracking(REPO / "skills" / "vault")
    F = 50
    k = 6  # mid-vault: the left hand is near the box top
    state = arrays["frame_states"][k]
    ctrl = arrays["ctrl"][k * F : (k + 2) * F]
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(m, d)
    hand = m.body("left_hand").id
    grip = m.equality("grip_left_hand").id
    data = np.array(m.eq_data)
    data[grip, 3:6] = d.xpos[hand]
    on = np.zeros(m.neq, bool)
    on[grip] = True
    fast = BatchRollout(m, nthread=2).rollout(
        state[None], ctrl[None], eq_active=on[None], eq_data=data[None]
    )
    slow = rollout_loop(m, state[None], ctrl[None], eq_active=on[None], eq_data=data[None])
    np.testing.assert_array_equal(fast.qpos, slow.qpos)
    np.testing.assert_array_equal(
        m.eq_data[grip, 3:6], scene_model("track-vault").eq_data[grip, 3:6]
    )
    free = BatchRollout(m, nthread=2).rollout(state[None], ctrl[None])

    # the hand stays within a few mm of its anchor with the grip, and moves without it
    def hand_path(res):
        q = res.qpos[0, -1]
        dd = mujoco.MjData(m)
        dd.qpos[:] = q
        mujoco.mj_kinematics(m, dd)
        return np.linalg.norm(dd.xpos[hand] - data[grip, 3:6])

    assert hand_path(fast) < 0.01
    assert hand_path(free) > 0.05
