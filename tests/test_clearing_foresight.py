"""Foresight around a clearing skill's law: the task check over its run, the box rule, the family."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.feedback.clearing import ClearingTask
from terrain_runner.feedback.closedloop import perturb_states
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop

REPO = Path(__file__).resolve().parents[1]
SKILLS = REPO / "skills"


def _setup(skill: str):
    name, _track, model, ref, setup = load_setup(SKILLS / skill)
    loop = make_loop(name, model, ref, setup, nthread=2)
    policy = FeedbackPolicy.load(SKILLS / skill / POLICY_FILE, setup.structure)
    return loop, policy, ClearingTask(name, loop)


@pytest.fixture(scope="module")
def vault():
    return _setup("vault")


def test_foresight_off_records_the_laws_own_episode(vault):
    """The task check over a recorded foresight run is the check of the law's own episode."""
    loop, policy, task = vault
    starts = perturb_states(loop.model, loop.ref.start_state, 6, np.random.default_rng(11))
    K = loop.ref.K
    ep = loop.simulate(
        starts, K, M=[m[None] for m in policy.M], a_hat=policy.a_hat[None], record_steps=True
    )
    off = ForesightController(loop, policy, ForesightConfig(enabled=False))
    st = off.run(starts, K, record_steps=True)
    ok_law, crit_law = task.check(ep)
    ok_fs, crit_fs = task.check(st.episode())
    np.testing.assert_array_equal(ok_fs, ok_law)
    for k in crit_law:
        np.testing.assert_array_equal(crit_fs[k], crit_law[k])
    np.testing.assert_array_equal(st.steps["qpos"], ep.steps["qpos"])
    np.testing.assert_array_equal(st.end_state, ep.end_state)
    with pytest.raises(ValueError, match="record_steps"):
        off.run(starts[:1], 1).episode()


def test_the_loop_flags_what_the_vault_task_forbids_on_the_box(vault):
    """Episode.obstacle_touch is the task's "nothing else on the box" failing, run by run."""
    loop, policy, task = vault
    starts = perturb_states(loop.model, loop.ref.start_state, 16, np.random.default_rng(5))
    K = loop.ref.K
    for M, a in ((None, None), ([m[None] for m in policy.M], policy.a_hat[None])):
        ep = loop.simulate(starts, K, M=M, a_hat=a, record_steps=True)
        _, crit = task.check(ep)
        np.testing.assert_array_equal(ep.obstacle_touch, ~crit["nothing_else_on_box"])
    # the open loop from these starts touches the box with other bodies somewhere
    ep = loop.simulate(starts, K, record_steps=True)
    assert ep.obstacle_touch.any() and not ep.obstacle_touch.all()


def test_foresight_lifts_the_drop_roll_where_its_law_fails():
    """Starts on which the law alone fails its task: foresight does it on most of them."""
    loop, policy, task = _setup("drop-roll")
    starts = perturb_states(loop.model, loop.ref.start_state, 12, np.random.default_rng(7))
    K = loop.ref.K
    ep = loop.simulate(
        starts, K, M=[m[None] for m in policy.M], a_hat=policy.a_hat[None], record_steps=True
    )
    failed = np.flatnonzero(~task.check(ep)[0])
    assert len(failed) >= 3
    ctl = ForesightController(loop, policy, ForesightConfig(samples=8, sigma=0.1, lookahead=3))
    st = ctl.run(starts[failed], K, record_steps=True)
    ok = task.check(st.episode())[0]
    assert ok.mean() >= 0.75


def test_family_member_under_foresight_is_its_law_when_foresight_is_off():
    """At h_0 with z = 0 the member's controller reproduces the family's own simulation."""
    from terrain_runner.parameterize.family import FamilyConfig, HeightFamily

    f = HeightFamily(SKILLS / "jump", FamilyConfig.for_skill("jump"), nthread=2)
    starts = f.noisy_starts(6, np.random.default_rng(2))
    for h, z in ((f.h0, f.zero()), (0.4, np.r_[np.full(f.dim - 4, 0.02), 1.05, 1.1, 0.1, 0.2])):
        r = f.simulate(h, z[None], starts)
        ok, st = f.run_foresight(h, z, starts, ForesightConfig(enabled=False))
        np.testing.assert_array_equal(ok, r["ok"][0])
        assert st.physics_per_step == 1.0


def test_evaluate_parameterize_reports_the_controller_beside_the_law(tmp_path):
    """With foresight in the recipe the grid is the controller's, the law alone beside it."""
    from terrain_runner.cli import main
    from terrain_runner.parameterize.train import load_family

    folder = tmp_path / "jump"
    shutil.copytree(SKILLS / "jump", folder, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    recipe = (folder / "recipe.yaml").read_text()
    assert "  foresight: {" in recipe
    lines = [
        "  foresight: {samples: 2, sigma: 0.1, lookahead: 1, seed: 0}"
        if ln.startswith("  foresight: {")
        else ln
        for ln in recipe.splitlines()
    ]
    (folder / "recipe.yaml").write_text("\n".join(lines) + "\n")
    f = load_family(folder, nthread=2)
    np.savez_compressed(
        folder / "family.npz", theta=np.array([f.h0]), z=f.zero()[None], validation=np.ones(1)
    )
    out = tmp_path / "p.json"
    args = ["evaluate", str(folder), "--stage", "parameterize", "--trials", "20"]
    assert main(args + ["--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["controller"]["foresight"]["samples"] == 2
    assert 2 < r["physics_per_step"] <= 5  # 2 candidates over 1 + 1 fragments, then the run itself
    for p in r["grid"]:
        assert 0 <= p["success"] <= 1 and 0 <= p["success_law_only"] <= 1
    law_ok = np.mean([p["success_law_only"] >= r["point_success"] for p in r["grid"]])
    assert r["grid_success_rate_law_only"] == pytest.approx(law_ok)


def test_clearing_harness_runs_the_controller(tmp_path):
    """`evaluate vault --stage feedback` with foresight: the law alone and the controller."""
    from terrain_runner.cli import main

    folder = tmp_path / "vault"
    shutil.copytree(
        SKILLS / "vault", folder, ignore=shutil.ignore_patterns("*checkpoint*", "*.png")
    )
    out = tmp_path / "f.json"
    args = ["evaluate", str(folder), "--stage", "feedback", "--trials", "3", "--push-trials", "2"]
    assert main(args + ["--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["controller"]["foresight"] == dataclasses.asdict(
        load_setup(folder)[4].foresight_config()
    )
    assert set(r["closed_loop"]["criteria"]) >= {"hand_on_box", "nothing_else_on_box"}
    assert "realtime_factor_1core" in r and r["realtime_factor_1core"] > 0
    assert r["push_trials"] == 2 and len(r["push_success"]) == 5
    assert 0 <= r["success_rate_noise_law_only"] <= 1
    assert r["closed_loop"]["physics_per_step"] > 2
