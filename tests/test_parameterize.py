"""Parameterization (§4): reference scaling, the RBF predictor, continuation, the height family."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.parameterize.continuation import continue_family
from terrain_runner.parameterize.family import FamilyConfig, HeightFamily, time_scaled
from terrain_runner.parameterize.model import rbf_model

JUMP = REPO / "skills" / "jump"


def test_rbf_model_is_the_linear_biharmonic_interpolant():
    """Eq. 7 with φ(r) = r and a linear p: exact on a line, so extrapolation continues it."""
    th = np.array([0.3, 0.35, 0.4])
    Z = np.stack([2 * th + 1, -th], 1)
    f = rbf_model(th, Z, 0.05)
    np.testing.assert_allclose(f(0.5)[0], [2.0, -0.5], atol=1e-9)
    np.testing.assert_allclose(f(0.35)[0], Z[1], atol=1e-12)
    # one sample: the prediction is that sample
    np.testing.assert_allclose(rbf_model(th[:1], Z[:1], 0.05)(0.9)[0], Z[0])


class _Toy:
    """A family whose controller works at θ when z is within 0.1 of (θ, -2θ) per axis.

    Its cost is the distance to that, so CMA finds it; the linear truth lets
    the RBF predictor extrapolate exactly, which naive continuation cannot.
    """

    def __init__(self, cfg: FamilyConfig):
        self.cfg = cfg
        self.h0 = 0.3
        self.dim = 2
        self.calls = 0

    def truth(self, theta):
        return np.array([theta, -2 * theta]) * 3

    def zero(self):
        return self.truth(self.h0)

    def bounds(self):
        return np.full(2, -10.0), np.full(2, 10.0)

    def free(self, theta=None):
        return np.ones(2, bool)

    def steps(self):
        return np.full(2, 0.1)

    def clip(self, z):
        return np.clip(z, -10, 10)

    def noisy_starts(self, n, rng):
        return rng.normal(0, 0.01, (n, 2))

    def simulate(self, theta, Z, starts):
        self.calls += 1
        err = np.abs(np.atleast_2d(Z)[:, None, :] + starts[None] - self.truth(theta)).max(-1)
        return {"ok": err < 0.1, "cost": err, "sim_steps": err.size}


def _toy_cfg(**kw):
    base = dict(
        step=0.05,
        range=(0.2, 0.5),
        explore=(0.2, 0.5),
        popsize=6,
        trials=2,
        validation_trials=4,
        max_generations=60,
        check_every=2,
    )
    base.update(kw)
    return FamilyConfig(**base)


def test_predictor_corrector_needs_fewer_optimizations_than_naive(tmp_path):
    cfg = _toy_cfg()
    pc = continue_family(_Toy(cfg), "predictor-corrector", tmp_path / "pc.json")
    nv = continue_family(_Toy(cfg), "naive", tmp_path / "naive.json")
    want = np.round(np.arange(0.2, 0.5001, 0.05), 6)
    for walk in (pc, nv):
        np.testing.assert_allclose([s.theta for s in walk.solved], want)
    # naive searches at every new sample; the predictor's extrapolation of a
    # linear truth is mostly right, so most samples need no search
    assert pc.totals()["optimizations"] <= (len(want) - 1) // 2
    assert nv.totals()["optimizations"] == len(want) - 1
    assert pc.totals()["sim_steps"] < nv.totals()["sim_steps"]


def _cut_checkpoint(path, n: int) -> None:
    """Keep a walk checkpoint's first ``n`` samples, as if it had been stopped there."""
    d = json.loads(path.read_text())
    d["walk"]["samples"] = d["walk"]["samples"][:n]
    d["walk"]["finished_dirs"] = []
    path.write_text(json.dumps(d))


def test_continuation_resumes_from_its_checkpoint(tmp_path):
    cfg = _toy_cfg()
    ck = tmp_path / "walk.json"
    full = continue_family(_Toy(cfg), "predictor-corrector", ck)
    _cut_checkpoint(ck, 3)  # back to its first three samples; go on from there
    toy = _Toy(cfg)
    resumed = continue_family(toy, "predictor-corrector", ck)
    assert [s.theta for s in resumed.samples] == [s.theta for s in full.samples]
    np.testing.assert_allclose([s.z for s in resumed.samples], [s.z for s in full.samples])
    # other settings: the checkpoint is not theirs, and the walk starts over
    other = continue_family(_Toy(cfg), "predictor-corrector", ck.parent / "walk.json")
    assert len(other.samples) == len(full.samples)
    changed = dataclasses.replace(cfg, step=0.1)
    fresh = continue_family(_Toy(changed), "predictor-corrector", ck)
    assert [s.theta for s in fresh.samples][:2] == [0.3, 0.4]


def test_failures_halve_the_step_then_stop_the_direction(tmp_path):
    class Capped(_Toy):
        def simulate(self, theta, Z, starts):
            r = super().simulate(theta, Z, starts)
            if theta > 0.4:  # nothing works above 0.4
                r["ok"] = np.zeros_like(r["ok"])
                r["cost"] = r["cost"] + 5
            return r

    walk = continue_family(Capped(_toy_cfg()), "naive", tmp_path / "w.json")
    solved = [s.theta for s in walk.solved]
    failed = [s.theta for s in walk.samples if not s.solved]
    assert max(solved) == pytest.approx(0.4)
    # 0.45 fails, then half steps nearer: 0.425, 0.4125, and the direction ends
    assert failed == pytest.approx([0.45, 0.425, 0.4125])


def test_validation_under_the_controller_judges_samples_as_the_skill_runs(tmp_path):
    """With validate_under_controller a sample counts when the law under foresight does
    the task, though the CMA search still scores by the law alone."""
    from terrain_runner.feedback.foresight import ForesightConfig

    class Setup:
        def __init__(self, fcfg):
            self.fcfg = fcfg

        def foresight_config(self):
            return self.fcfg

    class Stats:
        sim_steps = 7

    class Helped(_Toy):
        """The law alone fails above 0.4; the controller holds there too."""

        def __init__(self, cfg, fcfg):
            super().__init__(cfg)
            self.setup, self.under = Setup(fcfg), []

        def simulate(self, theta, Z, starts):
            r = super().simulate(theta, Z, starts)
            if theta > 0.4:
                r["ok"] = np.zeros_like(r["ok"])
            return r

        def run_foresight(self, h, z, starts, foresight):
            self.under.append((h, foresight))
            err = np.abs(np.asarray(z)[None] + starts - self.truth(h)).max(-1)
            return err < 0.1, Stats()

    fcfg = ForesightConfig(samples=4)
    law = continue_family(Helped(_toy_cfg(), fcfg), "predictor-corrector", tmp_path / "a.json")
    assert max(s.theta for s in law.solved) == pytest.approx(0.4)
    fam = Helped(_toy_cfg(validate_under_controller=True), fcfg)
    ctl = continue_family(fam, "predictor-corrector", tmp_path / "b.json")
    assert max(s.theta for s in ctl.solved) == pytest.approx(0.5)
    assert fam.under and all(f is fcfg for _, f in fam.under)
    # a walk judged by the law alone goes on under the controller: its samples stay
    more = continue_family(
        Helped(_toy_cfg(validate_under_controller=True), fcfg),
        "predictor-corrector",
        tmp_path / "a.json",
        extend=True,
    )
    n = len(law.samples)
    assert [x.theta for x in more.samples[:n]] == [x.theta for x in law.samples]
    assert max(x.theta for x in more.solved) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="feedback.foresight"):
        continue_family(
            Helped(_toy_cfg(validate_under_controller=True), None), "naive", tmp_path / "c.json"
        )


def test_family_config_checks_its_settings():
    with pytest.raises(ValueError, match="explore"):
        FamilyConfig(range=(0.1, 0.7), explore=(0.2, 0.7))
    with pytest.raises(ValueError, match="no height family"):
        FamilyConfig.for_skill("run")
    with pytest.raises(ValueError, match="unknown parameterize keys"):
        FamilyConfig.for_skill("jump", {"stepp": 0.1})
    assert FamilyConfig.for_skill("drop-roll").alpha is False  # §4.2: no α for the drop-roll


@pytest.fixture(scope="module")
def jump_family():
    return HeightFamily(JUMP, FamilyConfig.for_skill("jump"), nthread=1)


def test_time_scaled_reference_keeps_its_ends_and_scales_velocities(jump_family):
    f = jump_family
    ref = f.ref
    assert time_scaled(f.base_model, ref, ref.F) is ref
    slow = time_scaled(f.base_model, ref, 2 * ref.F)
    assert slow.ctrl.shape == (ref.K, 2 * ref.F, ref.ctrl.shape[2])
    assert len(slow.states) == 2 * ref.K * ref.F + 1
    nq = f.base_model.nq
    np.testing.assert_allclose(slow.states[0, 1 : 1 + nq], ref.states[0, 1 : 1 + nq])
    np.testing.assert_allclose(slow.states[-1, 1 : 1 + nq], ref.states[-1, 1 : 1 + nq], atol=1e-12)
    np.testing.assert_allclose(slow.states[0, 1 + nq :], ref.states[0, 1 + nq :] / 2)
    # every step of the original is a step of the slowed one: ã at step i is ã at 2i
    np.testing.assert_allclose(slow.ctrl.reshape(-1, 28)[::2], ref.ctrl.reshape(-1, 28), atol=1e-12)


def test_family_at_its_own_height_with_zero_z_is_the_learned_controller(jump_family):
    """z = (0, α = 1, β = 1, 0, 0) must reproduce the skill's closed loop exactly."""
    f = jump_family
    starts = f.noisy_starts(6, np.random.default_rng(3))
    r = f.simulate(f.h0, f.zero()[None], starts)
    var = f.variant(f.h0, f.ref.F)
    loop = var.loop
    ep = loop.simulate(
        starts,
        loop.ref.K,
        M=[Mk[None] for Mk in f.policy.M],
        a_hat=f.policy.a_hat[None],
        record_steps=True,
    )
    np.testing.assert_array_equal(r["ok"][0], var.task.check(ep)[0])
    assert r["ok"].mean() > 0.5  # the learned jump mostly works from noisy starts


def test_family_height_changes_the_world_and_the_task(jump_family):
    f = jump_family
    starts = f.noisy_starts(4, np.random.default_rng(4))
    z = f.zero()
    high = f.simulate(0.7, z[None], starts)
    assert not high["ok"].any()  # the 0.31 m jump does not get up 0.7 m
    assert (high["e_c"] > 0.05).all()  # and its soles end up below the top: E_c sees it
    z2 = z.copy()
    z2[-2], z2[-1] = 0.3, 0.5
    u, v = f.uv(z2)
    assert u == pytest.approx(f.start_u0 + 0.3) and v == pytest.approx(f.start_v0 + 0.5)


def test_drop_roll_family_raises_its_start_platform_with_the_ledge():
    """The drop-roll starts on its ledge: a higher drop moves both, or the course is invalid."""
    f = HeightFamily(REPO / "skills" / "drop-roll", FamilyConfig.for_skill("drop-roll"), nthread=1)
    for h in (0.9, 1.4, 2.0):
        c = f.course_at(h)
        assert c.start_height == pytest.approx(h) and c.obstacles[0].height == pytest.approx(h)
    m = f.model_at(2.0)
    assert m.nq == f.base_model.nq


def test_play_obstacle_height_runs_the_family_beside_the_base(tmp_path):
    """A family of one centre (the skill's own z) at h_0: both characters do the same."""
    import shutil

    from terrain_runner.cli import main

    folder = tmp_path / "jump"
    shutil.copytree(JUMP, folder, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    from terrain_runner.parameterize.train import load_family

    f = load_family(folder, nthread=1)  # the recipe's settings
    np.savez_compressed(
        folder / "family.npz", theta=np.array([f.h0]), z=f.zero()[None], validation=np.ones(1)
    )
    out = tmp_path / "r.json"
    args = ["play", str(folder), "--feedback", "--obstacle-height", str(f.h0), "--json", str(out)]
    assert main(args) == 0
    r = json.loads(out.read_text())
    assert r["family_success"] == r["base_success"] is True
    assert r["controller"]["foresight"] == f.setup.foresight_config().to_dict()  # as it runs
    assert r["z"]["alpha"] == 1.0 and r["u_h_m"] == pytest.approx(f.start_u0)
    assert main(args[:-2] + ["--obstacle-height", "5"]) == 2  # outside the explore range


def test_extend_reopens_a_direction_that_ended(tmp_path):
    class Capped(_Toy):
        cap = 0.4

        def simulate(self, theta, Z, starts):
            r = super().simulate(theta, Z, starts)
            if theta > self.cap + 1e-9:
                r["ok"] = np.zeros_like(r["ok"])
                r["cost"] = r["cost"] + 5
            return r

    ck = tmp_path / "w.json"
    toy = Capped(_toy_cfg())
    first = continue_family(toy, "predictor-corrector", ck)
    assert max(s.theta for s in first.solved) == pytest.approx(0.4)
    toy.cap = 1.0  # what stopped it is gone (wider bounds, say)
    again = continue_family(toy, "predictor-corrector", ck)  # a plain resume: nothing to do
    assert len(again.samples) == len(first.samples)
    more = continue_family(toy, "predictor-corrector", ck, extend=True)
    assert max(s.theta for s in more.solved) == pytest.approx(0.5)
    assert [s.theta for s in more.samples[: len(first.samples)]] == [s.theta for s in first.samples]


def test_evaluate_parameterize_writes_the_interface_keys(tmp_path):
    """A family of only the skill's own controller covers a narrow band around h_0."""
    import shutil

    from terrain_runner.cli import main
    from terrain_runner.parameterize.train import load_family

    folder = tmp_path / "jump"
    shutil.copytree(JUMP, folder, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    f = load_family(folder, nthread=1)
    np.savez_compressed(
        folder / "family.npz", theta=np.array([f.h0]), z=f.zero()[None], validation=np.ones(1)
    )
    out = tmp_path / "p.json"
    args = [
        "evaluate",
        str(folder),
        "--stage",
        "parameterize",
        "--trials",
        "20",
        "--json",
        str(out),
    ]
    record = (folder / "skill.json").read_text()
    assert main(args) == 0
    assert (folder / "skill.json").read_text() == record  # measuring records nothing
    assert not (folder / "coverage.png").exists()  # the plot goes beside the JSON
    assert (tmp_path / "p.png").is_file()
    r = json.loads(out.read_text())
    assert r["range"] == [0.1, 0.7] and r["trials"] == 20
    assert {"grid_success_rate", "core_seconds"} <= set(r)
    assert len(r["grid"]) == 13 and not any(p["centre"] for p in r["grid"])
    assert 0 < r["grid_success_rate"] < 0.5  # the 0.31 m jump alone fails at 0.6-0.7 m
    assert r["reach"]["first_fail_above"] <= 0.5
    assert main(args[:-4] + ["--trials", "5"]) == 2  # fewer than 20 a point is refused


def test_finish_ends_the_walk_where_it_stands(tmp_path):
    cfg = _toy_cfg()
    ck = tmp_path / "w.json"
    full = continue_family(_Toy(cfg), "predictor-corrector", ck)
    _cut_checkpoint(ck, 3)
    cut = continue_family(_Toy(cfg), "predictor-corrector", ck, finish=True)
    assert len(cut.samples) == 3 and sorted(cut.finished_dirs) == [-1, 1]
    more = continue_family(_Toy(cfg), "predictor-corrector", ck, extend=True)
    assert [s.theta for s in more.samples] == [s.theta for s in full.samples]


def test_refine_confirms_every_centre_on_fresh_starts(tmp_path):
    from terrain_runner.parameterize.continuation import refine_family

    cfg = _toy_cfg()
    ck = tmp_path / "w.json"
    toy = _Toy(cfg)
    walk = continue_family(toy, "predictor-corrector", ck)
    refined = refine_family(toy, ck)
    assert all(s.confirmed is not None for s in refined.solved)
    for a, b in zip(walk.solved, refined.solved, strict=True):
        assert b.core_seconds >= a.core_seconds  # the refine's compute is added
    again = json.loads(ck.read_text())["walk"]["samples"]
    assert all(s["confirmed"] is not None for s in again if s["solved"])
    with pytest.raises(ValueError, match="no predictor-corrector walk"):
        refine_family(toy, tmp_path / "none.json")
