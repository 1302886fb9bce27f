"""Reduced-order feedback: the control law, its storage, closed-loop simulation, CMA resume."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import ClosedLoop, Push, perturb_states, run_reference
from terrain_runner.feedback.evaluate import half_force
from terrain_runner.feedback.learn import FeedbackLearner, LearnConfig
from terrain_runner.feedback.objective import RunObjective, RunWeights, run_cost, run_targets
from terrain_runner.feedback.policy import FeedbackPolicy, factor, role_joint
from terrain_runner.feedback.sensing import mirror_sign
from terrain_runner.feedback.skills import DEFAULT_STRUCTURES
from terrain_runner.tracking import artifact

RUN = DEFAULT_STRUCTURES["run"]
RUN_DIR = REPO / "skills" / "run"


def test_roles_resolve_in_the_right_stance_frame():
    assert role_joint("stance_hip") == "right_hip"
    assert role_joint("swing_hip") == "left_hip"
    assert role_joint("chest") == "chest"
    with pytest.raises(ValueError, match="unknown action role"):
        role_joint("stance_tail")


def test_paper_run_structure_has_63_parameters():
    p = FeedbackPolicy.zero(RUN)
    assert (RUN.m, RUN.n(0), RUN.rank) == (9, 12, 3)
    assert p.n_params(factored=True) == 63  # r (m + n), §3
    assert p.n_params(factored=False) == 108


def test_factor_recovers_a_rank_r_matrix():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(9, 3)) @ rng.normal(size=(3, 12))
    A, B = factor(M, 3)
    np.testing.assert_allclose(A @ B, M, atol=1e-10)
    p = FeedbackPolicy(RUN, (M,), np.zeros((1, 9)))
    x = p.to_params(factored=True)
    np.testing.assert_allclose(p.with_params(x, factored=True).M[0], M, atol=1e-10)


def test_left_stance_action_is_the_mirror_of_the_right():
    """One matrix serves both sides: mirrored deviation in, mirrored action out."""
    rng = np.random.default_rng(1)
    p = FeedbackPolicy(RUN, (rng.normal(0, 0.05, (9, 12)),), np.zeros((1, 9)))
    ds = rng.normal(0, 0.05, (4, 12))
    right = p.delta_ctrl(ds, 0, np.zeros(4, bool), skeleton.NU)
    left = p.delta_ctrl(ds * mirror_sign(RUN.sensors[0]), 0, np.ones(4, bool), skeleton.NU)
    np.testing.assert_allclose(left, skeleton.mirror_action(right), atol=1e-12)
    # right stance: only the left hip (swing), right hip (stance) and chest move
    moved = {j.name for j in skeleton.JOINTS if np.any(right[:, j.ctrl_adr : j.ctrl_adr + j.nv])}
    assert moved == {"left_hip", "right_hip", "chest"}


def test_actions_are_clipped():
    p = FeedbackPolicy(RUN, (np.full((9, 12), 10.0),), np.zeros((1, 9)))
    out = p.delta_ctrl(np.ones((1, 12)), 0, np.zeros(1, bool), skeleton.NU)
    assert np.abs(out).max() == pytest.approx(RUN.action_limit)


def test_policy_round_trips_through_npz(tmp_path):
    rng = np.random.default_rng(2)
    p = FeedbackPolicy(RUN, (rng.normal(size=(9, 12)),), rng.normal(size=(1, 9)))
    p.save(tmp_path / "f.npz")
    q = FeedbackPolicy.load(tmp_path / "f.npz", RUN)
    np.testing.assert_array_equal(q.M[0], p.M[0])
    np.testing.assert_array_equal(q.a_hat, p.a_hat)
    with pytest.raises(ValueError, match="M_0"):
        FeedbackPolicy.load(tmp_path / "f.npz", DEFAULT_STRUCTURES["jump"])


@pytest.fixture(scope="module")
def run_setup(model):
    metrics = artifact.read_skill_json(RUN_DIR)["stages"]["track"]["metrics"]
    ref = run_reference(
        RUN_DIR,
        cycle_start=metrics["cycle_start_fragment"],
        cycle_fragments=metrics["cycle_fragments"],
        F=50,
        dt=model.opt.timestep,
    )
    return ref, ClosedLoop(model, ref, RUN, nthread=2)


def test_open_loop_closed_loop_sim_is_the_stored_reference(model, run_setup):
    """With no feedback, the closed-loop simulator replays ã exactly as tracking stored it
    (on the recorded engine version; within artifact.REPLAY_RTOL on another one)."""
    ref, loop = run_setup
    ep = loop.simulate(ref.start_state[None], ref.K)
    arrays = artifact.load_tracking(RUN_DIR)
    i0 = int(round((ref.start_state[0] - arrays["start_state"][0]) / ref.fragment_duration))
    stored = arrays["frame_states"][i0 : i0 + ref.K + 1, 1:4]
    track = artifact.read_skill_json(RUN_DIR)["stages"]["track"]
    artifact.replay_rule(track).assert_close(ep.boundary[0], stored)
    # a zero policy is open loop
    zero = FeedbackPolicy.zero(RUN)
    ep0 = loop.simulate(ref.start_state[None], ref.K, M=[zero.M[0][None]], a_hat=zero.a_hat[None])
    np.testing.assert_array_equal(ep0.boundary, ep.boundary)


def test_stance_schedule_alternates_by_half_cycle(run_setup):
    ref, _ = run_setup
    assert set(ref.stance) == {0, 1}
    assert (ref.stance[: ref.K // 2] != ref.stance[ref.K // 2 :]).all()


def test_reference_steps_at_the_clip_rate(run_setup):
    ref, loop = run_setup
    ep = loop.simulate(ref.start_state[None], ref.K)
    t = run_targets(ref, ep)
    assert t.step_frequency == pytest.approx(2 / ref.duration)  # two steps a cycle
    assert 3.0 < t.speed < 5.0


def test_a_hard_push_knocks_the_open_loop_run_over(model, run_setup):
    ref, loop = run_setup
    start = np.repeat(ref.start_state[None], 2, axis=0)
    push = Push(start=np.array([10, 10]), force=np.array([[0.0, 0.0], [0.0, 600.0]]))
    ep = loop.simulate(start, ref.K, push=push)
    assert ep.fall_step[0] == -1  # unpushed: the reference survives a cycle
    assert 0 <= ep.fall_step[1] < ref.K * ref.F


def test_start_noise_has_the_requested_size(model, run_setup):
    ref, _ = run_setup
    rng = np.random.default_rng(0)
    s = perturb_states(model, ref.start_state, 400, rng)
    dv = s[:, 1 + model.nq : 1 + model.nq + 3] - ref.start_state[1 + model.nq : 1 + model.nq + 3]
    assert dv.std() == pytest.approx(0.2, rel=0.1)
    a = skeleton.JOINT_BY_NAME["right_knee"].qpos_adr + 1
    assert (s[:, a] - ref.start_state[a]).std() == pytest.approx(0.05, rel=0.1)


def test_cost_rewards_survival(run_setup):
    ref, loop = run_setup
    ep = loop.simulate(ref.start_state[None], 2 * ref.K)
    t = run_targets(ref, ep)
    cost_long, terms = run_cost(ep, ref, t, n_cycles=20)
    cost_short, _ = run_cost(ep, ref, t, n_cycles=2)
    assert cost_long[0] > cost_short[0]
    assert terms["cycles"][0] <= 2.0


def _tiny(seed=0):
    return LearnConfig(
        stages=(1, 2), full_generations=2, refine_generations=1, popsize=4, trials=2, seed=seed
    )


def test_learner_is_deterministic_and_resumes(tmp_path, run_setup):
    ref, loop = run_setup
    tg = run_targets(ref, loop.simulate(ref.start_state[None], ref.K))

    def learner(out):
        return FeedbackLearner(
            loop,
            ref.start_state,
            RunObjective(ref, tg, RunWeights()),
            _tiny(),
            init=FeedbackPolicy.zero(RUN),
            out_dir=out,
        )

    a = learner(tmp_path / "a")
    (tmp_path / "a").mkdir()
    while not a.done:
        a.step()
    # killed after one generation, then resumed by a fresh learner
    (tmp_path / "b").mkdir()
    b = learner(tmp_path / "b")
    b.step()
    c = learner(tmp_path / "b")
    assert c.load_checkpoint() and c.generation == 1
    while not c.done:
        c.step()
    assert [h["generation"] for h in c.history] == [0, 1, 2]
    strip = [
        {k: v for k, v in h.items() if k != "core_seconds"} for h in (a.history[0], c.history[0])
    ]
    assert strip[0] == strip[1]
    # the same seed from scratch gives the same policy
    d = learner(tmp_path / "d")
    (tmp_path / "d").mkdir()
    while not d.done:
        d.step()
    np.testing.assert_array_equal(d.policy.M[0], a.policy.M[0])
    assert np.linalg.matrix_rank(a.policy.M[0]) <= RUN.rank  # factored at the end


def test_half_force_interpolates():
    assert half_force([50, 100, 150], [1.0, 0.8, 0.2]) == pytest.approx(125.0)
    assert half_force([50, 100], [1.0, 0.9]) is None
    assert half_force([50, 100], [0.3, 0.1]) == 0.0


def test_feedback_cli_trains_and_evaluates(tmp_path, capsys):
    from terrain_runner.cli import main

    folder = tmp_path / "run"
    shutil.copytree(RUN_DIR, folder, ignore=shutil.ignore_patterns("feedback*"))
    recipe = (folder / "recipe.yaml").read_text()
    recipe = recipe.split("\nfeedback:")[0]
    recipe += (
        "\nfeedback:\n  learn: {full_generations: 1, refine_generations: 1, trials: 2,"
        " popsize: 4, stages: [1]}\n"
    )
    (folder / "recipe.yaml").write_text(recipe)
    assert main(["feedback", str(folder), "--quiet", "--threads", "1"]) == 0
    assert (folder / "feedback.npz").is_file()
    out = tmp_path / "fb.json"
    assert (
        main(["evaluate", str(folder), "--stage", "feedback", "--trials", "2", "--json", str(out)])
        == 0
    )
    m = json.loads(out.read_text())
    for mode in ("open_loop", "closed_loop"):
        assert 0.0 <= m[mode]["start_noise_success"] <= 1.0
        assert set(m[mode]["push_success"]) == {"50", "100", "150", "200", "300"}
    _check_interface(m)
    doc = json.loads((folder / "skill.json").read_text())
    assert doc["stages"]["feedback"]["complete"] is True
    assert doc["stages"]["feedback"]["compute"]["core_seconds"] > 0


def test_feedback_cli_rejects_a_bad_feedback_section(tmp_path, capsys):
    from terrain_runner.cli import main

    folder = tmp_path / "run"
    shutil.copytree(RUN_DIR, folder, ignore=shutil.ignore_patterns("feedback*"))
    with open(folder / "recipe.yaml", "a") as f:
        f.write("\nfeedback:\n  actions: [stance_tail]\n")
    assert main(["feedback", str(folder), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "recipe.yaml" in err and "stance_tail" in err and "Traceback" not in err


@pytest.mark.parametrize("skill", ["jump", "vault", "drop-roll"])
def test_clearing_reference_passes_its_own_task_check(skill):
    """The tracked reference, replayed with no feedback, does its task; a hard push spoils it."""
    from pathlib import Path

    from terrain_runner.feedback.clearing import ClearingTask
    from terrain_runner.feedback.train import load_setup, make_loop

    _, _, model, ref, setup = load_setup(Path(REPO / "skills" / skill))
    loop = make_loop(skill, model, ref, setup, nthread=2)
    task = ClearingTask(skill, loop)
    start = np.repeat(ref.start_state[None], 2, axis=0)
    push = Push(start=np.array([0, 100]), force=np.array([[0.0, 0.0], [0.0, 900.0]]), steps=50)
    ep = loop.simulate(start, ref.K, push=push, record_steps=True)
    ok, details = task.check(ep)
    assert ok[0], {k: bool(v[0]) for k, v in details.items()}
    assert not ok[1]
    cost, progress = task(ep)
    assert cost[0] < cost[1] and progress[0] == 1.0


def test_guided_regression_recovers_a_linear_law(run_setup):
    from terrain_runner.feedback.guided import GuidedConfig, GuidedLearner

    ref, loop = run_setup
    one = ClosedLoop(loop.model, ref, RUN, nthread=1)
    g = GuidedLearner(
        one, ref.start_state, GuidedConfig(eval_starts=1, ridge=1e-6), FeedbackPolicy.zero(RUN)
    )
    rng = np.random.default_rng(0)
    M = rng.normal(0, 0.1, (9, 12))
    a = rng.normal(0, 0.05, 9)
    X = rng.normal(size=(400, 12))
    p = g.fit(X, X @ M.T + a)
    np.testing.assert_allclose(p.M[0], M, atol=1e-6)
    np.testing.assert_allclose(p.a_hat[0], a, atol=1e-6)
    assert g.r2 == pytest.approx(1.0)


@pytest.mark.parametrize("skill,n", [("vault", 3), ("drop-roll", 4)])
def test_phases_are_detected_in_order_on_the_reference(skill, n):
    """Phase switches come from the rollout's events and visit every phase once, in order."""
    import dataclasses
    from pathlib import Path

    from terrain_runner.feedback.train import load_setup, make_loop

    _, _, model, ref, setup = load_setup(Path(REPO / "skills" / skill))
    # the paper's multi-phase policy (method cma), whatever the recipe's method
    setup = dataclasses.replace(setup, method="cma", structure=DEFAULT_STRUCTURES[skill])
    loop = make_loop(skill, model, ref, setup, nthread=1)
    assert setup.structure.n_phases == loop.phases.n == n
    seen = []
    observe = loop.phases.observe

    def spy(ids, res):
        observe(ids, res)
        seen.append(int(loop.phases.ph[0]))

    loop.phases.observe = spy
    loop.simulate(ref.start_state[None], ref.K)
    assert seen == sorted(seen) and set(seen) == set(range(n))
    # a policy with a different matrix per phase runs (shapes follow the sets)
    rng = np.random.default_rng(0)
    M = [rng.normal(0, 0.01, (1, setup.structure.m, setup.structure.n(k))) for k in range(n)]
    start = perturb_states(model, ref.start_state, 1, rng, joint_sigma=0.01, root_vel_sigma=0.05)
    ep = loop.simulate(start, ref.K, M=M)
    assert ep.action_size[0] > 0  # off the reference, every phase's matrix acts


def test_play_feedback_reports_closed_and_open_loop(tmp_path):
    """`play SKILL --feedback` simulates the policy beside the open loop from one start."""
    from terrain_runner.cli import main

    folder = tmp_path / "run"
    shutil.copytree(RUN_DIR, folder, ignore=shutil.ignore_patterns("feedback*"))
    recipe = (folder / "recipe.yaml").read_text().split("\nfeedback:")[0]
    (folder / "recipe.yaml").write_text(recipe + "\nfeedback:\n  method: cma\n")
    FeedbackPolicy.zero(RUN).save(folder / "feedback.npz")
    out = tmp_path / "play.json"
    assert main(["play", str(folder), "--feedback", "--cycles", "1", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    # a zero policy is the open loop: both survive the one cycle from the exact start
    assert r["closed_loop_fell_at_s"] is None and r["open_loop_fell_at_s"] is None
    assert r["simulated_s"] == pytest.approx(0.8)
    assert r["ghost_offset_m"] > 0.5  # side by side by default, not on top of each other
    assert main(["play", str(REPO / "skills" / "run"), "--feedback", "--cycles", "0"]) == 2
    # the harness's push, on both: a hard one knocks the zero policy over after it starts
    args = ["play", str(folder), "--feedback", "--cycles", "2", "--json", str(out)]
    assert main(args + ["--push", "900", "--push-at", "0.2"]) == 0
    r = json.loads(out.read_text())
    assert r["push_n"] == 900 and r["push_at_s"] == 0.2
    assert r["closed_loop_fell_at_s"] is not None and r["closed_loop_fell_at_s"] > 0.2
    assert r["open_loop_fell_at_s"] == r["closed_loop_fell_at_s"]  # zero policy: the same run
    assert main(args + ["--push", "150", "--push-at", "9"]) == 2  # after the 1.6 s simulated
    assert main(args + ["--push", "-5"]) == 2


def test_vault_grip_holds_the_hand_from_first_contact_until_the_com_passes():
    from pathlib import Path

    from terrain_runner.feedback.phases import VaultPhases
    from terrain_runner.feedback.train import load_setup, make_loop

    _, _, model, ref, setup = load_setup(Path(REPO / "skills" / "vault"))
    loop = make_loop("vault", model, ref, setup, nthread=1)
    loop.phases = VaultPhases(model, grip=True)
    held = []
    constraints = loop.phases.constraints

    def spy(ids):
        active, data = constraints(ids)
        held.append(None if active is None else (active[0].copy(), data[0].copy()))
        return active, data

    loop.phases.constraints = spy
    ep = loop.simulate(ref.start_state[None], ref.K, record_steps=True)
    on = [h is not None and h[0].any() for h in held]
    assert any(on), "the hand touched the box, so the grip switched on"
    first, last = on.index(True), len(on) - 1 - on[::-1].index(True)
    assert all(on[first : last + 1]) and not any(on[last + 1 :])  # one hold, then released
    anchor = held[first][1][:, 3:6][held[first][0]][0]
    assert abs(anchor[2] - 0.7) < 0.1  # held on the 0.7 m box top
    hand = skeleton.BODY_NAMES.index("left_hand") if loop.phases.hand[0] == 1 else None
    assert hand is not None
    del ep


def test_distill_fits_one_law_per_fragment_and_runs_in_the_harness(tmp_path):
    """method: distill: sampling control, a regression per fragment, a clock-phased policy."""
    from terrain_runner.cli import main

    folder = tmp_path / "jump"
    shutil.copytree(REPO / "skills" / "jump", folder, ignore=shutil.ignore_patterns("feedback*"))
    recipe = (folder / "recipe.yaml").read_text().split("\nfeedback:")[0]
    recipe += (
        "\nfeedback:\n  method: distill\n"
        "  distill: {starts: 8, samples: 24, lookahead: 2, ridge: 3.0}\n"
    )
    (folder / "recipe.yaml").write_text(recipe)
    assert main(["feedback", str(folder), "--quiet", "--threads", "1"]) == 0
    doc = json.loads((folder / "skill.json").read_text())
    entry = doc["stages"]["feedback"]
    assert entry["method"] == "distill" and entry["compute"]["core_seconds"] > 0
    K = len(entry["config"]["structure"]["sensors"])
    with np.load(folder / "feedback.npz", allow_pickle=False) as z:
        assert {f"M_{k}" for k in range(K)} <= set(z.files) and z["a_hat"].shape == (K, 9)
    out = tmp_path / "fb.json"
    assert (
        main(["evaluate", str(folder), "--stage", "feedback", "--trials", "4", "--json", str(out)])
        == 0
    )
    m = json.loads(out.read_text())
    assert 0.0 <= m["closed_loop"]["start_noise_success"] <= 1.0
    _check_interface(m)  # a clearing skill is pushed too


def _check_interface(m: dict) -> None:
    """The flat keys the feedback issue's checks read, consistent with the per-mode results."""
    assert m["success_rate_noise"] == m["closed_loop"]["start_noise_success"]
    assert m["success_rate_noise_open_loop"] == m["open_loop"]["start_noise_success"]
    assert m["push_success"] == m["closed_loop"]["push_success"]
    assert set(m["push_success"]) == {"50", "100", "150", "200", "300"}
    assert all(0.0 <= v <= 1.0 for v in m["push_success"].values())
    assert m["push_force_50pct_n"] == m["closed_loop"]["push_50pct_force_n"]
    assert m["core_seconds"] > 0


def test_dagger_labels_the_fragment_starts_the_policy_visits():
    """DAgger rounds label one state per visited fragment, also when the policy acts more often."""
    from pathlib import Path

    from terrain_runner.feedback.distill import DistillConfig, distill
    from terrain_runner.feedback.train import load_setup, make_loop

    _, _, model, ref, setup = load_setup(Path(REPO / "skills" / "vault"))
    loop = make_loop("vault", model, ref, setup, nthread=1)
    assert loop.control_steps < ref.F  # the vault acts every 20 ms: 5 points a fragment
    cfg = DistillConfig(starts=6, samples=6, lookahead=1, dagger_rounds=1, seed=3)
    policy, stats = distill(loop, ref.start_state, cfg)  # imitates every trial that stays up
    (r,) = stats["dagger"]
    assert 0 < r["states_labelled"] <= cfg.starts * ref.K
    assert 0.0 <= r["success_before"] <= 1.0
    assert len(policy.M) == ref.K


def test_distill_resumes_its_labels_and_more_rounds_equal_a_fresh_run(tmp_path):
    """Asking for more DAgger rounds runs only the new ones; the result is the fresh run's."""
    from pathlib import Path

    from terrain_runner.feedback.distill import DistillConfig, distill
    from terrain_runner.feedback.train import load_setup, make_loop

    _, _, model, ref, setup = load_setup(Path(REPO / "skills" / "jump"))
    loop = make_loop("jump", model, ref, setup, nthread=1)
    ck = tmp_path / "distill_checkpoint.npz"
    one = DistillConfig(starts=5, samples=4, lookahead=1, dagger_rounds=1, seed=2)
    two = dataclasses.replace(one, dagger_rounds=2)
    _, s1 = distill(loop, ref.start_state, one, checkpoint=ck)
    assert s1["resumed_rounds"] is None and ck.is_file()
    p2, s2 = distill(loop, ref.start_state, two, checkpoint=ck)
    assert s2["resumed_rounds"] == 1 and len(s2["dagger"]) == 2
    assert s2["core_seconds"] > s1["core_seconds"]  # compute adds up over the resumes
    fresh, sf = distill(loop, ref.start_state, two)
    assert sf["labels"] == s2["labels"] > s1["labels"]
    for a, b in zip(fresh.M, p2.M, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(fresh.a_hat, p2.a_hat, atol=1e-12)
    # other label settings: the checkpoint is not theirs, so it is not resumed
    _, s3 = distill(loop, ref.start_state, dataclasses.replace(two, samples=5), checkpoint=ck)
    assert s3["resumed_rounds"] is None


def test_sensing_from_a_raised_level_equals_the_same_pose_at_ground(model, run_setup):
    """A state lifted by h senses as the unlifted one when its level is h (composition
    runs skills on raised ground), and the lifted state without the level does not."""
    ref, loop = run_setup
    s = ref.states[3][None].copy()
    lifted = s.copy()
    lifted[0, 1 + 2] += 0.7  # the state is [time, qpos...]: qpos z of the free root
    st = np.array([ref.stance[3]])
    a, b, c = loop.sense(s, st), loop.sense(lifted, st, None, 0.7), loop.sense(lifted, st)
    for name in ("root_height", "com", "feet", "hands", "head", "d_stance", "root_orient"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-9, err_msg=name)
    assert c.root_height[0] == pytest.approx(a.root_height[0] + 0.7)
