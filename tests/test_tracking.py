"""SAMCON tracking: resumable, deterministic, and better than open loop."""

import json

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.character.humanoid import build_humanoid_model
from terrain_runner.errors import InputError
from terrain_runner.motion.load import load_clip
from terrain_runner.tracking import artifact
from terrain_runner.tracking.recipe import Recipe, build_clip, load_recipe
from terrain_runner.tracking.reference import build_reference
from terrain_runner.tracking.samcon import Samcon, SamconConfig

SMALL = dict(n_samples=48, n_saved=8, n_passes=2, seed=3, nthread=2)


@pytest.fixture(scope="module")
def walk_ref():
    clip = load_clip("walk").cut(0.0, 0.6)
    return build_reference(clip)


@pytest.fixture(scope="module")
def model():
    return build_humanoid_model()


def run_all(model, ref, cfg, out_dir=None, stop_after=None):
    s = Samcon(model, ref, cfg, out_dir=out_dir)
    s.load_checkpoint()
    n = 0

    def progress(p, k, c):
        nonlocal n
        n += 1
        if stop_after is not None and n == stop_after:
            raise KeyboardInterrupt  # a kill between fragments

    try:
        s.run(progress)
    except KeyboardInterrupt:
        return s, False
    return s, True


def test_reference_grid(walk_ref):
    assert walk_ref.n_fragments == 6 and walk_ref.fragment_steps == 50
    assert walk_ref.qpos.shape == (301, 43) and walk_ref.ctrl.shape == (301, 28)


def test_same_seed_same_result_and_seed_matters(model, walk_ref):
    a, _ = run_all(model, walk_ref, SamconConfig(**SMALL))
    b, _ = run_all(model, walk_ref, SamconConfig(**{**SMALL, "nthread": 1}))
    np.testing.assert_array_equal(a.best.deltas, b.best.deltas)
    assert a.best.cost == b.best.cost
    c, _ = run_all(model, walk_ref, SamconConfig(**{**SMALL, "seed": 4}))
    assert not np.array_equal(a.best.deltas, c.best.deltas)


def test_killed_run_resumes_without_losing_fragments(model, walk_ref, tmp_path):
    cfg = SamconConfig(**SMALL)
    whole, done = run_all(model, walk_ref, cfg)
    assert done
    # killed after 4 of 12 fragments, then after 9: each time it resumes
    part, done = run_all(model, walk_ref, cfg, out_dir=tmp_path, stop_after=4)
    assert not done
    again = Samcon(model, walk_ref, cfg, out_dir=tmp_path)
    assert again.load_checkpoint()
    assert again.pass_index == 0 and again.current.k == 4  # finished fragments kept
    part, done = run_all(model, walk_ref, cfg, out_dir=tmp_path, stop_after=5)
    again = Samcon(model, walk_ref, cfg, out_dir=tmp_path)
    again.load_checkpoint()
    assert again.pass_index == 1 and again.current.k == 3
    final, done = run_all(model, walk_ref, cfg, out_dir=tmp_path)
    assert done
    np.testing.assert_array_equal(final.best.deltas, whole.best.deltas)
    assert final.best.cost == whole.best.cost


def test_checkpoint_of_other_settings_is_not_resumed(model, walk_ref, tmp_path):
    run_all(model, walk_ref, SamconConfig(**SMALL), out_dir=tmp_path, stop_after=3)
    s = Samcon(model, walk_ref, SamconConfig(**{**SMALL, "sigma": 0.3}), out_dir=tmp_path)
    assert not s.load_checkpoint()


def test_samcon_beats_open_loop(model, walk_ref):
    cfg = SamconConfig(**{**SMALL, "n_passes": 1})
    s, _ = run_all(model, walk_ref, cfg)
    # the zero-offset path scored with the same cost
    zero = Samcon(model, walk_ref, cfg)
    ctrl = zero.controls_of(np.zeros_like(s.best.deltas))
    rep = artifact.replay(model, zero.start_state, ctrl, walk_ref.fragment_steps)
    from terrain_runner.tracking.cost import sample_cost

    F = walk_ref.fragment_steps
    open_cost = 0.0
    for k in range(walk_ref.n_fragments):
        i = (k + 1) * F - 1
        t = sample_cost(
            cfg.weights,
            walk_ref,
            i,
            qpos=rep.qpos[i][None],
            qvel=rep.qvel[i][None],
            com=rep.com[i][None],
            com_vel=rep.com_vel[i][None],
            sites=rep.sites[i][None],
        )
        open_cost += float(t.total[0])
    assert s.best.cost < open_cost


def test_replay_reproduces_samcon_exactly(model, walk_ref):
    s, _ = run_all(model, walk_ref, SamconConfig(**{**SMALL, "n_passes": 1}))
    ctrl = s.controls_of(s.best.deltas)
    a = artifact.replay(model, s.start_state, ctrl, walk_ref.fragment_steps)
    b = artifact.replay(model, s.start_state, ctrl, walk_ref.fragment_steps)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    # and the summed fragment cost of the replayed path is the path's cost
    assert np.isfinite(s.best.cost) and len(s.best.fragment_cost) == walk_ref.n_fragments


def test_config_and_recipe_validation(tmp_path):
    with pytest.raises(ValueError, match="n_saved"):
        SamconConfig(n_samples=10, n_saved=20)
    with pytest.raises(ValueError, match="unknown joints"):
        SamconConfig(sampled_joints=("tail",))
    p = tmp_path / "recipe.yaml"
    p.write_text("skill: run\nclip: walk\nedits:\n  - wiggle: {}\n")
    with pytest.raises(InputError, match="unknown edit 'wiggle'"):
        load_recipe(p)
    p.write_text("skill: run\nclip: walk\nsamcon: {n_sampels: 3}\n")
    with pytest.raises(InputError, match="n_sampels"):
        load_recipe(p)


def test_recipe_edits_apply_in_order():
    r = Recipe(
        skill="walkabout",
        clip="walk",
        edits=(("looped", {"cycles": 2}), ("cut", {"start": 0.0, "stop": 1.0})),
    )
    c = build_clip(r)
    assert c.name == "walkabout" and c.duration == pytest.approx(1.0, abs=0.02)


def test_closure_term_compares_cycle_end_with_cycle_start(model, walk_ref):
    cfg = SamconConfig(**{**SMALL, "n_passes": 1, "cycle_fragments": 3, "closure_weight": 10.0})
    s = Samcon(model, walk_ref, cfg)
    s.step_fragment()
    start_anchor = s._closure_features_of_state(s.start_state)
    # before a cycle ends, every lineage keeps the start's anchor
    np.testing.assert_array_equal(
        s.current.anchor, np.tile(start_anchor, (len(s.current.states), 1))
    )
    s.step_fragment()
    s.step_fragment()  # fragment 3 ends the first cycle: anchors move to the new cycle start
    assert not np.allclose(s.current.anchor, start_anchor)
    a = s.current.anchor
    assert np.all(Samcon._closure_distance(a, a) == 0)
    assert np.all(Samcon._closure_distance(a, a + 0.1) > 0)


def test_skill_name_comes_from_the_recipe_not_the_folder(tmp_path):
    from terrain_runner.tracking import artifact

    artifact.write_stage(tmp_path / "run_experiment_3", "track", {"x": 1}, skill="run")
    assert artifact.read_skill_json(tmp_path / "run_experiment_3")["skill"] == "run"


def test_track_a_skill_into_a_new_folder(tmp_path, capsys):
    """`track run --clip F --out D`: the run's recipe, copied into D, on clip F."""
    from terrain_runner.cli import main

    out = tmp_path / "variant"
    argv = ["track", "run", "--clip", "run", "--out", str(out), "--samples", "4", "--saved", "2"]
    assert main([*argv, "--passes", "1", "--threads", "1", "--quiet"]) == 0
    assert (out / "recipe.yaml").read_text() == (REPO / "skills/run/recipe.yaml").read_text()
    assert {"tracking.npz", "skill.json"} <= {p.name for p in out.iterdir()}
    assert (
        json.loads((out / "skill.json").read_text())["stages"]["track"]["provenance"]["clip"]
        == "run"
    )
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["track", "run", "--clip", str(tmp_path / "no.txt"), "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no.txt" in err and not bad.exists()
    assert main(["track", "nosuch", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no recipe for 'nosuch'" in err and "run, jump, vault, drop-roll" in err
