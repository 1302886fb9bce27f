"""The handover start: a clearing reference tracked from the run's own state at the switch."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.compose.handover import (
    HandoverStart,
    medoid,
    run_switch_states,
    stance_ankle,
    switch_fragment,
)
from terrain_runner.errors import InputError
from terrain_runner.tracking.recipe import load_recipe


def test_config_rejects_what_it_cannot_use():
    assert HandoverStart.from_dict({"speed": 3.5}).speed == 3.5
    with pytest.raises(ValueError, match="unknown keys \\['sped'\\]"):
        HandoverStart.from_dict({"sped": 3.5})
    with pytest.raises(ValueError, match="pick"):
        HandoverStart(pick="mean")
    with pytest.raises(ValueError, match="stance"):
        HandoverStart(stance="both")
    with pytest.raises(ValueError, match="speed"):
        HandoverStart(speed=0.0)


def test_recipe_start_must_be_a_mapping(tmp_path):
    p = tmp_path / "recipe.yaml"
    p.write_text("skill: jump\nclip: run\nstart: 3.0\n")
    with pytest.raises(InputError, match="'start' must be a mapping"):
        load_recipe(p)
    p.write_text("skill: jump\nclip: run\nstart: {speed: 3.0}\n")
    assert load_recipe(p).start == {"speed": 3.0}
    assert load_recipe(p).to_dict()["start"] == {"speed": 3.0}


def test_medoid_and_switch_fragment():
    X = np.array([[0.0, 0.0], [1.0, 0.0], [0.9, 0.1], [5.0, 5.0]])
    assert medoid(X) in (1, 2)  # not the outlier, not the far corner
    assert medoid(X[:1]) == 0
    stance = np.array([0, 0, 0, 1, 1, 1])  # K = 6, right then left
    assert switch_fragment(6, stance, 0, 3) == 18  # the last right step start in 3 cycles
    assert switch_fragment(6, stance, 1, 3) == 15
    with pytest.raises(ValueError, match="stance 1"):
        switch_fragment(4, np.zeros(4, int), 1, 2)


def test_run_switch_states_are_the_runs_own_at_a_step_start():
    """The run family's states at the switch: on the asked stance, at a step boundary,
    every one of them a running state near the run reference there (a few σ)."""
    from terrain_runner.feedback.distill import deviations
    from terrain_runner.parameterize.train import load_family

    run = load_family(REPO / "skills" / "run", nthread=1)
    cfg = HandoverStart(speed=3.5, stance="left", cycles=1, starts=3)
    states, g, loop = run_switch_states(run, cfg)
    assert g % (run.K // 2) == 0 and int(run.ref.stance[g % run.K]) == 1
    assert 1 <= len(states) <= 3 and np.isfinite(states).all()
    d = np.linalg.norm(deviations(loop, states, g), axis=1)
    assert (d < 6.0).all(), d
    # and the pelvis has run forward about a cycle at about 3.5 m/s
    assert np.all(states[:, 1] > 1.5)


def test_track_from_the_run_starts_at_the_runs_state_on_the_clips_foot(tmp_path):
    """`track` with a recipe `start`: SAMCON starts from the run's switch state, carried
    so that its stance ankle sits on the clip's, and skill.json says where it came from."""
    from terrain_runner.cli import main
    from terrain_runner.parameterize.train import load_family
    from terrain_runner.sim.simulation import split_state
    from terrain_runner.tracking import artifact

    (tmp_path / "run").symlink_to(REPO / "skills" / "run")
    folder = tmp_path / "jump"
    folder.mkdir()
    (folder / "recipe.yaml").write_text(
        "skill: jump\nclip: run\nedits:\n  - cut: {start: 0.0, stop: 0.4}\ncourse: flat\n"
        "samcon: {n_samples: 4, n_saved: 2, n_passes: 1, seed: 0}\n"
        "start: {speed: 3.5, stance: right, cycles: 1, starts: 2}\n"
    )
    assert main(["track", str(folder), "--threads", "1", "--quiet"]) == 0
    prov = json.loads((folder / "skill.json").read_text())["stages"]["track"]["provenance"]
    start = prov["start"]
    assert start["start"]["speed"] == 3.5 and start["runs_up"] >= 1
    arrays = artifact.load_tracking(folder)
    s = arrays["start_state"]
    run = load_family(REPO / "skills" / "run", nthread=1)
    _, q, v = split_state(run.model, s[None])
    ref_q = arrays["ref_qpos"][0]
    ref_v = arrays["ref_qvel"][0]
    from terrain_runner.sim.simulation import make_state

    loop = run.member(1.0, run.ref.F).loop
    clip_state = make_state(run.model, ref_q, ref_v)
    np.testing.assert_allclose(
        stance_ankle(loop, s, 0), stance_ankle(loop, clip_state, 0), atol=1e-6
    )
    assert v[0, 0] == pytest.approx(start["speed_mps"])
    assert not np.allclose(q[0, 7:], ref_q[7:], atol=1e-3)  # the run's pose, not the clip's
    # a run skill cannot start from the run
    bad = tmp_path / "run2"
    bad.mkdir()
    (bad / "recipe.yaml").write_text("skill: run\nclip: run\nstart: {speed: 3.0}\n")
    assert main(["track", str(bad), "--threads", "1", "--quiet"]) == 2


def test_a_skill_without_a_family_clears_only_its_own_height(tmp_path):
    """Before `parameterize`, the runner's clearing skill is its own controller (the
    family's zero z: no offsets, α = β = 1) and holds only its clip's height."""
    import shutil

    from terrain_runner.compose.runner import ClearingSkill

    folder = tmp_path / "jump"
    shutil.copytree(REPO / "skills" / "jump", folder, ignore=shutil.ignore_patterns("family.npz"))
    sk = ClearingSkill(folder, None)
    assert not sk.parameterized
    h0 = sk.family.h0
    assert sk.held == (h0, h0) and sk.holds(h0) and not sk.holds(h0 + 0.05)
    np.testing.assert_array_equal(sk.z(h0 + 0.1), sk.family.zero())
    assert ClearingSkill(REPO / "skills" / "jump", None).parameterized


def test_the_runners_task_check_measures_the_reference_in_its_own_world():
    """On a course, the clearing reference keeps its own world's x: its end height above
    the ground is measured over its own obstacle, as the skill's own harness does, not
    over the course's ground at that x (which put the jump's reference end 0.31 m
    higher and failed upright landings as "not upright at end")."""
    from terrain_runner.compose.runner import ClearingSkill
    from terrain_runner.feedback.clearing import ClearingTask
    from terrain_runner.world.build import compile_scene
    from terrain_runner.world.course import single_obstacle_course

    folder = REPO / "skills" / "jump"
    own = ClearingSkill(folder, None)
    h = own.family.h0
    ctl_own, _ = own.family.controller(h, own.z(h), None)
    expect = ClearingTask("jump", ctl_own.loop).ref_end_height
    scene = compile_scene(single_obstacle_course("jump", h, x=40.0))
    sk = ClearingSkill(folder, scene)
    ctl, _ = sk.family.controller(h, sk.z(h), None)
    naive = ClearingTask("jump", ctl.loop).ref_end_height
    fixed = ClearingTask("jump", ctl.loop, ref_obstacle=sk.own_obstacle(h)).ref_end_height
    assert fixed == pytest.approx(expect, abs=1e-9)
    assert naive == pytest.approx(expect + h, abs=1e-6)  # the course's floor under x ≈ 3.6 m


def test_a_ledge_start_keeps_the_runs_height_above_its_ground(tmp_path):
    """On a ledge the run's state is raised by the ledge's height, not set to the clip's
    root height: it keeps its own height above the ground it runs on."""
    from terrain_runner.compose.handover import handover_start
    from terrain_runner.parameterize.train import load_family
    from terrain_runner.sim.simulation import split_state

    (tmp_path / "run").symlink_to(REPO / "skills" / "run")
    folder = tmp_path / "drop-roll"
    folder.mkdir()
    run = load_family(REPO / "skills" / "run", nthread=1)
    _, q0, v0 = split_state(run.model, np.asarray(run.ref.start_state, float)[None])
    cfg = HandoverStart(speed=3.5, stance="right", cycles=1, starts=2)
    flat, info = handover_start(folder, run.model, q0[0], v0[0], cfg)
    lifted = q0[0].copy()
    lifted[2] += 0.9  # the clip starts on a 0.9 m ledge
    ledge, info_l = handover_start(folder, run.model, lifted, v0[0], cfg, ground=0.9)
    assert info["ground_m"] == 0.0 and info_l["ground_m"] == 0.9
    assert ledge[3] - flat[3] == pytest.approx(0.9)
    np.testing.assert_allclose(ledge[4:], flat[4:])  # the same state otherwise
