"""The run controller: the guided law (learning) and one step of sampled foresight around it."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.feedback.closedloop import perturb_states
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.guided_law import GuidedLaw, GuidedLawConfig, soft_min_labels
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.train import POLICY_FILE, load_setup, make_loop

REPO = Path(__file__).resolve().parents[1]
RUN_DIR = REPO / "skills" / "run"

TINY = GuidedLawConfig(
    rounds=2, starts=2, fragments=3, samples=4, lookahead=1, eval_starts=2, eval_cycles=1
)


@pytest.fixture(scope="module")
def run_loop():
    skill, _track, model, ref, setup = load_setup(RUN_DIR)
    loop = make_loop(skill, model, ref, setup, nthread=2)
    policy = FeedbackPolicy.load(RUN_DIR / POLICY_FILE, setup.structure)
    return loop, policy


def test_soft_min_labels_weight_the_cheap_samples():
    acts = np.array([[[0.0], [1.0], [2.0]]])
    cost = np.array([[0.0, 1.0, 100.0]])
    fell = np.array([[False, False, True]])
    y = soft_min_labels(acts, cost, fell, 0.2)
    # the fallen sample is ignored; temperature 0.2 × spread 1: weights 1 and e^-5
    w = np.exp(-5.0)
    assert y[0, 0] == pytest.approx(w / (1 + w))
    # the standard deviation as the spread: std of (0, 1) is 0.5, so weights 1 and e^-10
    y = soft_min_labels(acts, cost, fell, 0.2, "std")
    assert y[0, 0] == pytest.approx(np.exp(-10.0) / (1 + np.exp(-10.0)))
    # every sample falls: the argmin
    y = soft_min_labels(acts, cost, np.ones((1, 3), bool), 0.2)
    assert y[0, 0] == 0.0


def test_guided_learning_is_deterministic_and_resumes(run_loop, tmp_path):
    loop, _ = run_loop
    start = loop.ref.start_state
    a = GuidedLaw(loop, start, TINY)
    while not a.done:
        a.step()
    b = GuidedLaw(loop, start, TINY)
    while not b.done:
        b.step()
    for Ma, Mb in zip(a.policy.M, b.policy.M, strict=True):
        np.testing.assert_array_equal(Ma, Mb)
    assert np.abs(np.concatenate(a.policy.M)).max() > 0  # it learned something
    # one round, "killed", then resumed from the checkpoint: the same law
    one = GuidedLaw(loop, start, dataclasses.replace(TINY, rounds=1))
    one.step()
    one.save(tmp_path / "ck.npz")
    resumed = GuidedLaw(loop, start, TINY)
    assert resumed.load(tmp_path / "ck.npz") and resumed.round == 1
    resumed.step()
    for Ma, Mr in zip(a.policy.M, resumed.policy.M, strict=True):
        np.testing.assert_array_equal(Ma, Mr)
    np.testing.assert_array_equal(a.policy.a_hat, resumed.policy.a_hat)
    # other label settings: the checkpoint is not resumed
    other = GuidedLaw(loop, start, dataclasses.replace(TINY, sigma=0.3))
    assert not other.load(tmp_path / "ck.npz")


def test_foresight_is_deterministic_and_independent_of_the_batch(run_loop):
    loop, policy = run_loop
    cfg = ForesightConfig(samples=4, lookahead=1, seed=3)
    starts = perturb_states(loop.model, loop.ref.start_state, 3, np.random.default_rng(5))
    ctl = ForesightController(loop, policy, cfg)
    a = ctl.run(starts, 3)
    b = ctl.run(starts, 3)
    np.testing.assert_array_equal(a.actions, b.actions)
    alone = ctl.run(starts[2:3], 3)  # the same draws, whatever else is in the batch
    np.testing.assert_allclose(alone.actions[0], a.actions[2], atol=1e-9)
    law = np.stack([ctl.law_action(a.boundary_states[:, g], g) for g in range(3)], axis=1)
    assert not np.allclose(a.actions, law)  # it chose samples somewhere, not only the law
    # the cost of foresight is counted: N samples over 1 + lookahead fragments (the run is
    # the chosen sample's first fragment; a sample that falls stops early)
    assert 4 * 2 - 1 < a.physics_per_step <= 4 * 2


def test_the_run_is_the_chosen_candidates_own_simulation(run_loop):
    """Undisturbed, the run reuses the chosen candidate's first fragment: the same states as
    simulating it again (which a video, record_qpos, does)."""
    loop, policy = run_loop
    starts = perturb_states(loop.model, loop.ref.start_state, 2, np.random.default_rng(4))
    ctl = ForesightController(loop, policy, ForesightConfig(samples=3, lookahead=1))
    reused = ctl.run(starts, 3)
    again = ctl.run(starts, 3, record_qpos=True)
    np.testing.assert_array_equal(reused.boundary_states, again.boundary_states)
    np.testing.assert_array_equal(reused.fall_step, again.fall_step)
    # and the recorded steps end where the next fragment starts
    np.testing.assert_array_equal(
        again.qpos[:, loop.ref.F - 1], again.boundary_states[:, 1, 1 : 1 + loop.model.nq]
    )


def test_foresight_off_is_the_law_alone(run_loop):
    loop, policy = run_loop
    starts = perturb_states(loop.model, loop.ref.start_state, 2, np.random.default_rng(1))
    st = ForesightController(loop, policy, ForesightConfig(enabled=False)).run(starts, 4)
    ep = loop.simulate(starts, 4, M=[m[None] for m in policy.M], a_hat=policy.a_hat[None])
    np.testing.assert_array_equal(st.fall_step, ep.fall_step)
    np.testing.assert_array_equal(st.boundary_states[:, -1], ep.end_state)
    assert st.physics_per_step == 1.0


def test_foresight_beats_the_open_loop_on_noisy_starts(run_loop):
    """Four full-noise starts, three cycles: the open loop falls, the controller runs on."""
    loop, policy = run_loop
    ref = loop.ref
    starts = perturb_states(loop.model, ref.start_state, 4, np.random.default_rng(21))
    G = 3 * ref.K
    open_loop = loop.simulate(starts, G).survival_steps()
    ctl = ForesightController(loop, policy, ForesightConfig(samples=8, sigma=0.1, lookahead=3))
    closed = ctl.run(starts, G).survival_steps()
    assert closed.mean() > open_loop.mean() + ref.K * ref.F  # a cycle more, on average
    assert (closed >= open_loop).all()


def test_accept_threshold_spends_samples_only_where_the_law_is_poor(run_loop):
    loop, policy = run_loop
    starts = perturb_states(loop.model, loop.ref.start_state, 2, np.random.default_rng(2))
    never = ForesightController(loop, policy, ForesightConfig(samples=4, lookahead=1, accept=1e9))
    st = never.run(starts, 2)
    assert st.sampled.sum() == 0
    # the check alone: one look-ahead rollout per fragment, whose first fragment is the run
    assert st.physics_per_step == pytest.approx(2)
    always = ForesightController(loop, policy, ForesightConfig(samples=4, lookahead=1, accept=0))
    assert always.run(starts, 2).sampled.sum() == 4


def test_bad_foresight_settings_are_one_line_errors(tmp_path, capsys):
    from terrain_runner.cli import main

    folder = tmp_path / "run"
    shutil.copytree(RUN_DIR, folder)
    recipe = (folder / "recipe.yaml").read_text().split("\nfeedback:")[0]
    (folder / "recipe.yaml").write_text(recipe + "\nfeedback:\n  foresight: {samplez: 8}\n")
    assert main(["evaluate", str(folder), "--stage", "feedback", "--trials", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "recipe.yaml" in err and "samplez" in err and len(err.splitlines()) == 1


def test_foresight_setting_specs_parse_or_say_what_was_expected():
    from terrain_runner.feedback.foresight import ForesightConfig

    cfg = ForesightConfig.from_spec("8,0.1,3,2.0")
    assert (cfg.samples, cfg.sigma, cfg.lookahead, cfg.accept) == (8, 0.1, 3, 2.0)
    assert ForesightConfig.from_spec("4,0.2,2,none").accept is None
    for bad in ("8,0.1,3", "8,x,3,none", "0,0.1,3,none"):
        with pytest.raises(ValueError, match="N,SIGMA,LOOKAHEAD,ACCEPT"):
            ForesightConfig.from_spec(bad)


def test_guided_cli_learns_resumes_and_the_harness_reports_the_controller(tmp_path):
    from terrain_runner.cli import main

    folder = tmp_path / "run"
    shutil.copytree(RUN_DIR, folder, ignore=shutil.ignore_patterns("feedback*", "*checkpoint*"))
    recipe = (folder / "recipe.yaml").read_text().split("\nfeedback:")[0]
    recipe += (
        "\nfeedback:\n  method: guided\n"
        "  guided: {rounds: 2, starts: 2, fragments: 2, samples: 3, lookahead: 1,"
        " eval_starts: 2, eval_cycles: 1}\n"
        "  foresight: {samples: 2, lookahead: 1}\n"
    )
    (folder / "recipe.yaml").write_text(recipe)
    assert main(["feedback", str(folder), "--quiet", "--generations", "1"]) == 0
    doc = json.loads((folder / "skill.json").read_text())
    assert doc["stages"]["feedback"]["complete"] is False
    assert main(["feedback", str(folder), "--quiet"]) == 0  # resumes: one more round
    entry = json.loads((folder / "skill.json").read_text())["stages"]["feedback"]
    assert entry["complete"] is True and len(entry["provenance"]["history"]) == 2
    out = tmp_path / "fb.json"
    args = ["evaluate", str(folder), "--stage", "feedback", "--trials", "2", "--json", str(out)]
    assert main(args) == 0
    m = json.loads(out.read_text())
    for key in (
        "success_rate_noise",
        "success_rate_noise_open_loop",
        "success_rate_noise_law_only",
        "median_cycles",
        "median_cycles_law_only",
        "push_force_50pct_n",
        "realtime_factor_1core",
        "reference_speed_mps",
    ):
        assert key in m, key
    assert set(m["push_success"]) == {"50", "100", "150", "200", "300"}
    assert m["realtime_factor_1core"] > 0
    # two samples over two fragments (plus the run itself when pushed: it is simulated
    # again under the push); samples that fall stop early
    assert 2 < m["closed_loop"]["physics_per_step"] <= 2 * 2 + 1
