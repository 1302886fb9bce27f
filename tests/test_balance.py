"""The SIMBICON-style balance (transOut, paper §5.2) on the committed run."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.feedback.balance import (
    BalanceGains,
    BalanceState,
    balance_offsets,
    balance_reference,
    cycles_survived,
    simulate_balance,
    transout_matrix,
)
from terrain_runner.sim.simulation import set_state

REPO = Path(__file__).resolve().parents[1]
V2 = REPO / "scripts" / "feedback" / "results" / "trunk_cma_v2.json"


@pytest.fixture(scope="module")
def run():
    from terrain_runner.feedback.evaluate import _noisy_starts
    from terrain_runner.feedback.train import load_setup

    _, _, model, ref, _ = load_setup(REPO / "skills" / "run")
    starts = _noisy_starts(model, ref, 6, np.random.default_rng(0), 0.5)
    return model, ref, balance_reference(model, ref), starts


@pytest.fixture(scope="module")
def v2():
    return BalanceGains.from_vector(json.loads(V2.read_text())["best"])


def _sense(model, states) -> BalanceState:
    """What the balance senses at full-physics states (kinematics current)."""
    d = mujoco.MjData(model)
    pel = model.body(skeleton.ROOT_BODY).id
    feet = [model.body(b).id for b in skeleton.FOOT_BODIES]
    q, c, v, f = [], [], [], []
    for s in states:
        set_state(model, d, s)
        mujoco.mj_subtreeVel(model, d)
        q.append(d.qpos[3:7].copy())
        c.append(d.subtree_com[pel].copy())
        v.append(d.subtree_linvel[pel].copy())
        f.append(d.xpos[feet].copy())
    return BalanceState(np.array(q), np.array(c), np.array(v), np.array(f))


def test_gains_round_trip(v2):
    assert BalanceGains.from_dict(v2.to_dict()) == v2
    assert BalanceGains.from_dict(json.loads(json.dumps(v2.to_dict()))) == v2
    assert BalanceGains.from_vector(v2.to_vector()) == v2
    assert v2.ankle_z == 0.0 and v2.ankle_vz == 0.0  # v2 learned 14 of the 16
    with pytest.raises(ValueError, match="unknown balance gains"):
        BalanceGains.from_dict({"k_rol": 1.0})
    with pytest.raises(ValueError, match="cd_x must be a finite number"):
        BalanceGains(cd_x=float("nan"))
    with pytest.raises(ValueError, match="at most 16"):
        BalanceGains.from_vector(np.zeros(17))


def test_zero_gains_give_zero_offsets(run):
    model, _, bref, starts = run
    state = _sense(model, starts)
    for t in (0, 1, 199, 399):
        assert np.array_equal(
            balance_offsets(BalanceGains(), bref, state, t), np.zeros((6, model.nu))
        )


def test_batched_offsets_equal_one_at_a_time(run, v2):
    model, _, bref, starts = run
    state = _sense(model, starts)
    t = np.array([0, 37, 150, 201, 300, 399])  # both stance sides
    batched = balance_offsets(v2, bref, state, t, t_kinematics=t - 1)
    for i in range(len(t)):
        one = BalanceState(*(a[i : i + 1] for a in vars(state).values()))
        assert np.array_equal(
            balance_offsets(v2, bref, one, t[i], t_kinematics=t[i] - 1)[0], batched[i]
        )
    assert np.abs(batched).max() > 1e-3  # noisy starts: the balance acts


def test_transout_matrix_is_the_foot_placement(run):
    """With only foot placement, the swing hip turns by S·δs about the world axes."""
    model, _, bref, _ = run
    g = BalanceGains(cd_x=0.5, cv_x=-0.9, cd_y=1.6, cv_y=0.1)
    t = 150
    st = bref.stance[t]
    dc, dv = np.array([0.02, -0.03, 0.0]), np.array([0.1, 0.2, 0.0])
    state = BalanceState(
        bref.pelvis_quat[t][None],
        (bref.com[t] + dc)[None],
        (bref.com_vel[t] + dv)[None],
        bref.feet[t][None],
    )
    delta = balance_offsets(g, bref, state, t)[0]
    from scipy.spatial.transform import Rotation as R

    adr = skeleton.JOINT_BY_NAME[("right_hip", "left_hip")[1 - st]].ctrl_adr
    u0 = bref.ctrl[t, adr : adr + 3]
    q_p = R.from_quat(bref.pelvis_quat[t][[1, 2, 3, 0]])
    world = q_p * R.from_rotvec(u0 + delta[adr : adr + 3]) * R.from_rotvec(u0).inv() * q_p.inv()
    ds = np.concatenate([dv[:2], -dc[:2], np.zeros(2)])  # d_st = foot - CoM
    np.testing.assert_allclose(world.as_rotvec()[:2], transout_matrix(g) @ ds, atol=1e-12)
    assert abs(world.as_rotvec()[2]) < 1e-12
    assert np.count_nonzero(delta) == 3  # nothing but the swing hip


def test_balance_beats_open_loop(run, v2):
    """6 half-noise starts, 5 cycles: v2 survives far longer than zero gains."""
    model, ref, bref, starts = run
    G = 5 * ref.K
    open_loop = cycles_survived(simulate_balance(model, bref, BalanceGains(), starts, G), G, bref)
    balanced = cycles_survived(simulate_balance(model, bref, v2, starts, G), G, bref)
    # measured: open loop 1.40-1.88 cycles, mean 1.54; v2 mean 3.82. Broken laws fail
    # here: cd_y's sign flipped 1.93, the swing hip not held in the world 2.21.
    assert open_loop.mean() < 2.5
    assert balanced.mean() > open_loop.mean() + 1.0
    # batched equals one at a time, bit for bit
    one = simulate_balance(model, bref, v2, starts[2:3], G)
    assert one[0] == simulate_balance(model, bref, v2, starts, G)[2]
