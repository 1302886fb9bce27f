"""The run family over (ϕ, v) (§4.1): scaling, mirroring, the turning frame, the 2-D walk."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.parameterize.continuation import continue_plane, mirrored_centres
from terrain_runner.parameterize.model import plane_rbf
from terrain_runner.parameterize.run_family import (
    RunFamily,
    RunFamilyConfig,
    mirror_z,
    scale_states,
)

RUN = REPO / "skills" / "run"


# ---- the RBF in two dimensions ------------------------------------------------------


def test_plane_rbf_is_exact_on_linear_data_and_handles_lines():
    rng = np.random.default_rng(0)
    th = rng.uniform([-6, 2], [6, 5], (7, 2))
    A = np.array([[0.5, -1.0], [2.0, 0.3]])
    Z = th @ A + [1.0, -2.0]
    f = plane_rbf(th, Z, (2.0, 0.5))
    # degree-1 polynomial plus φ(r) = r: a linear truth is reproduced, even outside
    np.testing.assert_allclose(f(np.array([8.0, 6.0]))[0], np.array([8.0, 6.0]) @ A + [1, -2])
    np.testing.assert_allclose(f(th[3])[0], Z[3], atol=1e-9)
    # samples on the line ϕ = 0 only: a fit along v, the same whatever ϕ is asked
    line = np.array([[0.0, 3.0], [0.0, 3.5], [0.0, 4.0]])
    g = plane_rbf(line, line[:, 1:] * 2, (2.0, 0.5))
    np.testing.assert_allclose(g(np.array([4.0, 4.5]))[0], [9.0])
    # one sample: constant
    np.testing.assert_allclose(plane_rbf(line[:1], [[7.0]], (2.0, 0.5))([5.0, 1.0])[0], [7.0])


def test_mirror_swaps_the_stance_offsets():
    m = 3
    z = np.r_[np.arange(3), 10 + np.arange(3), 0.9, 1.1]
    w = mirror_z(z, m)
    np.testing.assert_array_equal(w[:3], z[3:6])
    np.testing.assert_array_equal(w[3:6], z[:3])
    np.testing.assert_array_equal(w[-2:], z[-2:])
    np.testing.assert_array_equal(mirror_z(w, m), z)


class _Plane:
    """A family held at θ when z is within 0.05 of a linear truth, left turns mirrored."""

    been_near = False

    m = 1

    def __init__(self, cfg):
        self.cfg = cfg
        self.theta0 = (0.0, 3.8)
        self.dim = 4
        self.validations = 0

    def truth(self, theta):
        p, v = theta
        # a_r - a_l grows with the turn; α, β follow the speed
        return np.array([0.02 * p, -0.02 * p, 0.2 * v + 0.24, 1.0 - 0.01 * (v - 3.8)])

    def zero(self):
        return self.truth(self.theta0)

    def bounds(self):
        return np.full(4, -10.0), np.full(4, 10.0)

    def free(self, theta=None):
        f = np.ones(4, bool)
        if theta is not None and theta[0] == 0:
            f[1] = False
        return f

    def steps(self):
        return np.full(4, 0.05)

    def clip(self, z, theta=None):
        z = np.clip(np.asarray(z, float), -10, 10)
        if theta is not None and theta[0] == 0:
            z = z.copy()
            z[1] = z[0]
        return z

    def noisy_starts(self, n, rng):
        return rng.normal(0, 0.005, (n, 4))

    def simulate(self, theta, Z, starts):
        err = np.abs(np.atleast_2d(Z)[:, None] + starts[None] - self.truth(theta)).max(-1)
        return {"ok": err < 0.05, "cost": err, "sim_steps": err.size}

    def validate(self, theta, z, starts):
        self.validations += 1
        r = self.simulate(theta, self.clip(z, theta)[None], starts)
        return float(r["ok"].mean()), r["sim_steps"]


def _plane_cfg(**kw):
    base = dict(speed=(3.0, 4.5), turn=(-4.0, 4.0), grid=(0.5, 2.0), trials=2,
                validation_trials=4, popsize=6, max_generations=80, check_every=4)  # fmt: skip
    base.update(kw)
    return RunFamilyConfig(**base)


def test_plane_walk_covers_the_left_half_outward_and_resumes(tmp_path):
    cfg = _plane_cfg()
    ck = tmp_path / "walk.json"
    fam = _Plane(cfg)
    walk = continue_plane(fam, "predictor-corrector", ck)
    want = {(p, v) for p, v in cfg.lattice() if p >= 0}
    got = {tuple(s.theta) for s in walk.solved} - {(0.0, 3.8)}
    assert got == want
    # outward from θ_0 (the paper's Fig. 3d): nearest first, in lattice units
    scale = np.array([cfg.grid[1], cfg.grid[0]])
    d = [np.linalg.norm((np.array(s.theta) - fam.theta0) / scale) for s in walk.samples]
    assert np.all(np.diff(d) >= -1e-9)
    # ϕ = 0 controllers are symmetric, and the mirror images are right turns
    n_straight = 0
    for s in walk.solved:
        if s.theta[0] == 0:
            n_straight += 1
            assert s.z[0] == s.z[1]
    th, Z = mirrored_centres(fam, walk.solved)
    assert len(th) == 2 * len(walk.solved) - n_straight
    for t, z in zip(th, Z, strict=True):
        np.testing.assert_allclose(z[:2], fam.truth(t)[:2], atol=0.06)
    # resumable: cut it back, walk again, same result
    d = json.loads(ck.read_text())
    d["walk"]["samples"] = d["walk"]["samples"][:4]
    ck.write_text(json.dumps(d))
    ended = continue_plane(_Plane(cfg), "predictor-corrector", ck, finish=True)
    assert len(ended.samples) == 4  # --finish: the walk ends where it stands
    again = continue_plane(_Plane(cfg), "predictor-corrector", ck)
    assert [s.theta for s in again.samples] == [s.theta for s in walk.samples]
    np.testing.assert_allclose([s.z for s in again.samples], [s.z for s in walk.samples])


class _Hole(_Plane):
    """As :class:`_Plane`, but (0°, 3.0 m/s) holds only once the walk has stood at 3.25."""

    def validate(self, theta, z, starts):
        if tuple(theta) == (0.0, 3.25):
            self.been_near = True
        if tuple(theta) == (0.0, 3.0) and not getattr(self, "been_near", False):
            return 0.0, 1
        return super().validate(theta, z, starts)


def test_a_failed_point_halves_the_step_then_is_tried_again(tmp_path):
    cfg = _plane_cfg()
    line = [p for p in cfg.lattice() if p[0] == 0]
    walk = continue_plane(_Hole(cfg), "predictor-corrector", tmp_path / "w.json", lattice=line)
    thetas = [tuple(s.theta) for s in walk.samples]
    i = thetas.index((0.0, 3.0))
    assert not walk.samples[i].solved
    # the midpoint towards its nearest solved sample (3.5) comes next, then 3.0 once more
    assert thetas[i + 1] == (0.0, 3.25) and thetas[i + 2] == (0.0, 3.0)
    assert walk.samples[i + 2].solved
    assert thetas.count((0.0, 3.0)) == 2


def test_predictor_corrector_searches_less_than_naive_in_the_plane(tmp_path):
    cfg = _plane_cfg()
    pc = continue_plane(_Plane(cfg), "predictor-corrector", tmp_path / "pc.json")
    nv = continue_plane(_Plane(cfg), "naive", tmp_path / "nv.json")
    assert len(pc.solved) == len(nv.solved)
    assert pc.totals()["optimizations"] < nv.totals()["optimizations"]
    assert nv.totals()["optimizations"] == len(nv.samples) - 1  # all but θ_0
    assert pc.totals()["sim_steps"] < nv.totals()["sim_steps"]


def test_run_family_config_checks_its_settings():
    with pytest.raises(ValueError, match="cycles"):
        RunFamilyConfig(cycles=2)
    with pytest.raises(ValueError, match="speed"):
        RunFamilyConfig(speed=(5.0, 2.0))
    with pytest.raises(ValueError, match="unknown"):
        RunFamilyConfig.from_dict({"speeds": [2, 5]})
    with pytest.raises(ValueError, match="weights"):
        RunFamilyConfig.from_dict({"weights": {"tim": 1}})
    cfg = RunFamilyConfig.from_dict({"speed": [2, 5], "weights": {"time": 3}})
    assert cfg.weights.time == 3 and cfg.speed == (2.0, 5.0)
    assert len(cfg.lattice()) == 49 and len(cfg.lattice(fine=True)) == 13 * 13


# ---- the physics ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_family():
    return RunFamily(RUN, RunFamilyConfig(validation_trials=2), nthread=2)


def test_scale_states_is_eqs_5_and_6(run_family):
    from terrain_runner.character import skeleton
    from terrain_runner.motion import quat
    from terrain_runner.sim.simulation import split_state

    fam = run_family
    states = fam.ref.states
    same = scale_states(fam.model, states, 1.0)
    np.testing.assert_array_equal(same, states)
    s2 = scale_states(fam.model, states, 0.5)
    _, q, v = split_state(fam.model, states)
    _, q2, v2 = split_state(fam.model, s2)
    np.testing.assert_allclose(v2, 0.5 * v)  # every velocity (Eq. 6)
    np.testing.assert_array_equal(q2[:, :2], q[:, :2])  # horizontal root position untouched
    np.testing.assert_allclose(q2[:, 2] - q2[:, 2].mean(), 0.5 * (q[:, 2] - q[:, 2].mean()))
    # the root's rotation less its heading scales about upright: the heading of
    # travel stays, only the pelvis's own small twist about it changes a little
    dyaw = quat.yaw(q2[:, 3:7]) - quat.yaw(q[:, 3:7])
    assert abs(dyaw.mean()) < 0.01 and np.abs(dyaw).max() < 0.05
    knee = skeleton.JOINT_BY_NAME["right_knee"].qpos_adr
    x, x2 = q[:, knee], q2[:, knee]
    np.testing.assert_allclose(x2 - x2.mean(), 0.5 * (x - x.mean()), atol=1e-12)
    # ball joints: the angle from the mean rotation halves
    hip = skeleton.JOINT_BY_NAME["right_hip"].qpos_adr
    np.testing.assert_allclose(np.linalg.norm(q2[:, hip : hip + 4], axis=1), 1.0)
    ang = np.linalg.norm(
        quat.to_rotvec(q[:, hip : hip + 4]) - quat.to_rotvec(q[:, hip : hip + 4]).mean(0), axis=1
    )
    ang2 = np.linalg.norm(
        quat.to_rotvec(q2[:, hip : hip + 4]) - quat.to_rotvec(q2[:, hip : hip + 4]).mean(0), axis=1
    )
    assert ang2.max() < 0.6 * ang.max()


def test_f_star_rule_and_the_guess(run_family):
    fam = run_family
    assert fam.f_star(fam.c_v) == pytest.approx(fam.c_f)  # at the clip's speed, its rate
    assert fam.f_star(2 * fam.c_v) == pytest.approx(1.2 * fam.c_f)
    z = fam.guess((0.0, 3.0))
    assert z[-2] / z[-1] == pytest.approx(3.0 / fam.c_v)
    assert fam.c_f / z[-1] == pytest.approx(fam.f_star(3.0))
    np.testing.assert_array_equal(fam.guess((0.0, 3.0))[: 2 * fam.m], 0)


def test_zero_z_at_theta0_is_the_run_controller(run_family):
    """z = 0 (α = β = 1) at θ_0 runs exactly as the run controller of the feedback stage."""
    from terrain_runner.feedback.foresight import ForesightController
    from terrain_runner.feedback.setup import make_loop

    fam = run_family
    starts = fam.noisy_starts(2, np.random.default_rng(3))
    st, _ = fam.run(fam.theta0, fam.zero(), starts, 1)
    loop = make_loop(fam.skill, fam.model, fam.ref, fam.setup, nthread=2)
    base = ForesightController(loop, fam.policy, fam.foresight).run(starts, fam.K)
    np.testing.assert_array_equal(st.boundary_states, base.boundary_states)


def test_turning_frame_turns_the_run(run_family):
    """A frame turning 6° a step (left): the run turns left; symmetric z turns it less."""
    fam = run_family
    starts = fam.noisy_starts(2, np.random.default_rng(4))
    _, left = fam.run((6.0, fam.c_v), fam.zero(), starts, 3)
    _, straight = fam.run((0.0, fam.c_v), fam.zero(), starts, 3)
    assert np.nanmean(left["turn"]) > np.nanmean(straight["turn"]) + 1.0
    # the loop's frame: heading_rate per fragment, frame_at counts fragments
    ctl = fam.controller((6.0, fam.c_v), fam.zero())
    assert ctl.loop.frame_at(fam.K / 2) - ctl.loop.frame_at(0) == pytest.approx(np.deg2rad(6.0))


def test_parameterize_and_evaluate_run_on_a_tiny_box(tmp_path, capsys):
    """The CLI learns a 2-speed box (ϕ 0° and 2°), writes its family, coverage map and step model, and
    evaluate measures it, both without touching anything else."""
    from terrain_runner.cli import main
    from terrain_runner.plan import StepLengthModel
    from terrain_runner.tracking import artifact

    folder = tmp_path / "run"
    shutil.copytree(RUN, folder, ignore=shutil.ignore_patterns("parameterize_*", "family.npz"))
    recipe = (folder / "recipe.yaml").read_text().split("parameterize:\n")[0]
    recipe += (
        "parameterize:\n  trials: 1\n  cycles: 3\n  validation_trials: 2\n"
        "  validation_cycles: 3\n  popsize: 2\n  max_generations: 1\n  check_every: 1\n"
        "  speed: [3.5, 4.0]\n  turn: [-2.0, 2.0]\n"
    )
    (folder / "recipe.yaml").write_text(recipe)
    assert main(["parameterize", str(folder), "--quiet"]) in (0, 1)
    out = capsys.readouterr().out
    assert "step length l(v)" in out
    with np.load(folder / "family.npz", allow_pickle=False) as z:
        th = z["theta"]
    assert th.shape[1] == 2 and (th[:, 0] < 0).any()  # mirrored right turns
    assert (folder / "coverage.png").is_file()
    entry = artifact.read_skill_json(folder)["stages"]["parameterize"]
    assert entry["compute"]["core_seconds"] > 0
    model = StepLengthModel.from_skill(folder)
    assert model.a == pytest.approx(entry["step_length"]["a"])
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    js = tmp_path / "grid.json"
    assert main(["evaluate", str(folder), "--stage", "parameterize", "--trials", "2", "--json",
                 str(js), "--quiet"]) == 0  # fmt: skip
    m = json.loads(js.read_text())
    assert m["points"] == 6 and len(m["grid"]) == 6  # 2 speeds x 3 turns
    for key in ("grid_success_rate", "speed_error_mps", "turn_error_deg", "range",
                "law_alone_grid_success_rate", "core_seconds_eval"):  # fmt: skip
        assert key in m
    assert (tmp_path / "grid.png").is_file()
    # play runs a family member at a speed and turn, and refuses one outside the box
    from terrain_runner.errors import RenderError
    from terrain_runner.render.video import select_gl_backend

    try:
        select_gl_backend()
        gl = True
    except RenderError:
        gl = False
    video, rep = tmp_path / "turn.mp4", tmp_path / "turn.json"
    args = ["play", str(folder), "--feedback", "--speed", "3.6", "--turn", "-1", "--cycles", "3",
            "--json", str(rep), "--quiet"]  # fmt: skip
    if gl:
        args += ["--video", str(video), "--width", "96", "--height", "64", "--fps", "10"]
    assert main(args) == 0
    r = json.loads(rep.read_text())
    assert r["speed_mps"] == 3.6 and r["turn_deg_per_step"] == -1.0
    assert np.isfinite(r["measured_speed_mps"]) or r["fell_at_s"] is not None
    if gl:
        assert video.stat().st_size > 0 and (tmp_path / "turn.png").is_file()
    assert main(["play", str(folder), "--feedback", "--speed", "6", "--quiet"]) == 2
    assert "--speed" in capsys.readouterr().err
    after = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert after == before


def test_augmented_action_set_adds_zero_law_rows_that_z_moves():
    """``parameterize.actions``: the stance ankle joins a_r, a_l and the foresight; the law
    itself is unchanged, and an ankle offset in z reaches the stance ankle's PD target."""
    from terrain_runner.character import skeleton

    with pytest.raises(ValueError, match="unknown action role"):
        RunFamilyConfig.from_dict({"actions": ["stance_toe"]})
    cfg = RunFamilyConfig.from_dict({"actions": ["stance_ankle"], "validation_trials": 2})
    assert cfg.to_dict()["actions"] == ["stance_ankle"]
    fam = RunFamily(RUN, cfg, nthread=2)
    base = RunFamily(RUN, RunFamilyConfig(validation_trials=2), nthread=2)
    assert fam.m == base.m + 3 and fam.dim == base.dim + 6
    assert fam.setup.structure.actions[-1] == "stance_ankle"
    for Mk, Mk0 in zip(fam.policy.M, base.policy.M, strict=True):
        np.testing.assert_array_equal(Mk[: base.m], Mk0)
        np.testing.assert_array_equal(Mk[base.m :], 0)
    np.testing.assert_array_equal(fam.policy.a_hat[:, : base.m], base.policy.a_hat)
    # the last three entries of the action vector are the right (stance) ankle's ctrl
    ank = skeleton.JOINT_BY_NAME["right_ankle"]
    np.testing.assert_array_equal(
        fam.setup.structure.action_index[-3:], np.arange(ank.ctrl_adr, ank.ctrl_adr + 3)
    )
    z = fam.zero()
    z[base.m + 1] = 0.2  # a_r's ankle pitch
    ctl = fam.controller((2.0, fam.c_v), z)
    np.testing.assert_allclose(ctl.policy.a_hat[fam.ref.stance == 0, -2], 0.2)
    np.testing.assert_allclose(ctl.policy.a_hat[fam.ref.stance == 1, -2], 0.0)
    from terrain_runner.parameterize.run_family import augmented

    with pytest.raises(ValueError, match="repeat"):
        augmented(fam.setup, fam.policy, ("stance_ankle",))


def test_blended_references_interpolate_controls_and_states(run_family):
    """Stride bases blend linearly: ã and velocities by weight, quaternions stay unit."""

    from terrain_runner.parameterize.run_family import blended, scale_states
    from terrain_runner.sim.simulation import split_state

    fam = run_family
    a = fam.ref
    b = dataclasses.replace(a, ctrl=a.ctrl + 0.1, states=scale_states(fam.model, a.states, 1.2))
    assert blended(fam.model, a, b, 0.0) is a
    mid = blended(fam.model, a, b, 0.5)
    np.testing.assert_allclose(mid.ctrl, a.ctrl + 0.05)
    _, qa, va = split_state(fam.model, a.states)
    _, qm, vm = split_state(fam.model, mid.states)
    np.testing.assert_allclose(vm, 1.1 * va)
    np.testing.assert_allclose(
        qm[:, :3], qa[:, :3] * 0.5 + split_state(fam.model, b.states)[1][:, :3] * 0.5
    )
    np.testing.assert_allclose(np.linalg.norm(qm[:, 3:7], axis=1), 1.0)
    np.testing.assert_array_equal(mid.states[:, 0], a.states[:, 0])
    other = dataclasses.replace(a, stance=1 - a.stance)
    with pytest.raises(ValueError, match="stance"):
        blended(fam.model, a, other, 0.5)


def test_stride_bases_must_be_tracked_at_other_strides(tmp_path):
    """A stride base is the run tracked again with ``stride_scaled``: a copy of the
    family's own reference under another γ label runs no faster, and is refused."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(RUN, run, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    base = run / "strides" / "long"
    shutil.copytree(RUN, base, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    text = (base / "recipe.yaml").read_text()
    edit = "  - smooth_vertical_com: {harmonics: 4}\n"
    assert edit in text
    (base / "recipe.yaml").write_text(
        text.replace(edit, edit + "  - stride_scaled: {gamma: 1.2}\n")
    )
    from terrain_runner.parameterize.run_family import recipe_gamma

    assert recipe_gamma(base) == 1.2 and recipe_gamma(run) == 1.0
    with pytest.raises(ValueError, match="do not grow"):
        RunFamily(run, RunFamilyConfig(strides=("strides/long",)), nthread=1)


@pytest.fixture(scope="module")
def stride_family(tmp_path_factory):
    """The symmetric run law's folder with the short stride base (γ 0.67) of
    ``docs/results/run_strides`` as its ``strides:``."""
    root = tmp_path_factory.mktemp("strides") / "run"
    shutil.copytree(RUN, root, ignore=shutil.ignore_patterns("*checkpoint*", "*.png", "family.npz"))
    for f in ("recipe.yaml", "feedback.npz"):
        shutil.copy(REPO / "docs" / "results" / "run_symmetric" / f, root / f)
    shutil.copytree(REPO / "docs" / "results" / "run_strides" / "short", root / "strides" / "short")
    cfg = RunFamilyConfig(strides=("strides/short",), validation_trials=2)
    return RunFamily(root, cfg, nthread=2)


def test_stride_bases_give_z_a_gamma_between_them(stride_family):
    fam = stride_family
    assert fam.names[2 * fam.m :] == ["gamma", "alpha", "beta"] and fam.dim == 2 * fam.m + 3
    lo, hi = fam.bounds()
    assert (lo[2 * fam.m], hi[2 * fam.m]) == (0.67, 1.0)
    assert fam.gamma(fam.zero()) == 1.0
    # the bases' own references run at their tracked speeds: the shorter stride is slower
    assert fam._base_speeds[0] < 0.8 * fam._base_speeds[1]
    # at a base, its own reference and law; between them, the blend
    ref, law = fam.at_stride(0.67)
    assert ref is fam.bases[0][1] and law is fam.bases[0][2]
    assert fam.at_stride(1.0)[0] is fam.ref
    mid_ref, mid_law = fam.at_stride(0.835)
    np.testing.assert_allclose(mid_ref.ctrl, 0.5 * (fam.bases[0][1].ctrl + fam.ref.ctrl))
    np.testing.assert_allclose(mid_law.M[3], 0.5 * (fam.bases[0][2].M[3] + fam.policy.M[3]))
    # α stays 1: the stride is γ's (Eq. 8 cannot tell the two apart)
    z = fam.zero()
    z[-2] = 1.3
    assert fam.clip(z)[-2] == 1.0 and not fam.free((0.0, 3.0))[-2]
    # the f* rule's guess, and the walk's search start, take γ from the bases' speeds
    g = fam.guess((0.0, 3.0))
    assert 0.67 < fam.gamma(g) < 1.0
    speed = np.interp(fam.gamma(g), [b[0] for b in fam.bases], fam._base_speeds)
    assert speed / g[-1] == pytest.approx(3.0)  # α · speed(γ) / β = v*, α = 1
    pred = fam.zero()
    pred[0] = 0.05  # the prediction's offsets suit its own γ: the prior has none
    np.testing.assert_array_equal(fam.search_start((0.0, 3.0), pred), g)


def test_a_shorter_stride_runs_slower_at_the_same_cadence(stride_family):
    """In physics: γ 0.67 at β = 1 runs well below the folder's own γ 1 (2 noisy starts, 3 cycles)."""
    fam = stride_family
    starts = fam.noisy_starts(2, np.random.default_rng(5))
    speeds = {}
    for g in (0.67, 1.0):
        z = fam.zero()
        z[2 * fam.m] = g
        _, m = fam.run((0.0, 3.0), z, starts, 3)
        assert m["survived"].all()
        speeds[g] = float(np.mean(m["speed"]))
    assert speeds[0.67] < speeds[1.0] - 0.8


def test_the_walk_searches_from_the_familys_own_start_when_it_has_one(tmp_path):
    """``search_start``: a family's prior at θ (the stride bases' guess). A walk whose
    prediction fails tries the prior next, and searches from it where it fails too."""

    class _Started(_Plane):
        def __init__(self, cfg):
            super().__init__(cfg)
            self.asked = []

        def search_start(self, theta, z):
            self.asked.append(tuple(theta))
            return self.truth(theta)  # a perfect prior

    cfg = _plane_cfg(speed=(3.8, 4.8), turn=(-2.0, 2.0), grid=(0.5, 2.0), max_generations=2)
    plain = continue_plane(_Plane(cfg), "predictor-corrector", tmp_path / "a.json")
    fam = _Started(cfg)
    walk = continue_plane(fam, "predictor-corrector", tmp_path / "b.json")
    assert fam.asked  # the first point past θ_0 is not predicted exactly: the prior is asked
    # from the prior, each search is confirmed at once: fewer samples, fewer generations
    gens = lambda w: sum(s.generations for s in w.samples)  # noqa: E731
    assert len(walk.solved) >= len(plain.solved)
    assert gens(walk) < gens(plain)


class _Strided(_Plane):
    """A plane family that holds only up to ``reach`` m/s. z carries γ = v / 4 as a fifth,
    fixed entry (never searched; the walk's linear RBF predicts it exactly), and the
    bases it was walked with span γ in [0.67, 1] (a long base reaches further)."""

    def __init__(self, cfg, reach, kept=((0.67, 1.0),)):
        super().__init__(cfg)
        self.dim = 5
        self.reach, self.kept = reach, kept

    def truth(self, theta):
        return np.r_[super().truth(theta), theta[1] / 4.0]

    def bounds(self):
        return np.full(5, -10.0), np.full(5, 10.0)

    def free(self, theta=None):
        return np.r_[super().free(theta), False]

    def steps(self):
        return np.full(5, 0.05)

    def clip(self, z, theta=None):
        z = np.asarray(z, float)
        return np.r_[super().clip(z[:4], theta), z[4]]

    def simulate(self, theta, Z, starts):
        Z = np.atleast_2d(Z)
        err = np.abs(Z[:, None, :4] + starts[None] - self.truth(theta)[:4]).max(-1)
        ok = (err < 0.05) & (theta[1] <= self.reach)
        return {"ok": ok, "cost": err, "sim_steps": err.size}

    def guess(self, theta):
        return self.truth(theta)

    def gamma(self, z):
        return float(z[4])

    def kept_stride_ranges(self, old_strides):
        return None if self.kept is None else list(self.kept)


def test_a_walk_keeps_its_solved_samples_when_a_long_stride_base_is_added(tmp_path):
    """``migrated_walk``: with a base added outside the old bases' γ range, the walk's
    solved samples stand; its failures where the prior's γ is past that range are
    retired (still paid for) and their points walked again; a base inside it starts over."""
    from terrain_runner.parameterize.continuation import Walk

    ck = tmp_path / "walk.json"
    cfg = _plane_cfg(speed=(3.5, 4.5), turn=(-2.0, 2.0), max_generations=4, strides=("short",))
    first = continue_plane(_Strided(cfg, reach=4.0), "predictor-corrector", ck)
    failed = [tuple(s.theta) for s in first.samples if not s.solved]
    assert failed and all(v > 4.0 for _p, v in failed)
    paid = first.totals()["core_seconds"]
    cfg2 = dataclasses.replace(cfg, strides=("short", "long"))
    fam = _Strided(cfg2, reach=4.5)
    walk = continue_plane(fam, "predictor-corrector", ck)
    assert [tuple(s.theta) for s in walk.retired] == failed
    assert {tuple(s.theta) for s in first.solved} <= {tuple(s.theta) for s in walk.solved}
    assert {(0.0, 4.5), (2.0, 4.5)} <= {tuple(s.theta) for s in walk.solved}
    assert walk.totals()["core_seconds"] >= paid and walk.totals()["retired"] == len(failed)
    assert Walk.from_dict(walk.to_dict()).retired == walk.retired  # the checkpoint keeps them
    # a base inside the walked γ range changes every member: all retired, walked afresh
    ck2 = tmp_path / "walk2.json"
    ck2.write_text(ck.read_text().replace('"long"', '"mid"'))
    cfg3 = dataclasses.replace(cfg, strides=("short", "long", "mid"))
    again = continue_plane(_Strided(cfg3, reach=4.5, kept=()), "predictor-corrector", ck2)
    assert len(again.retired) == len(walk.samples) + len(walk.retired)
    assert again.samples[0].theta == [0.0, 3.8] and not again.samples[0].optimized
    # not comparable (an old base gone): no migration, a fresh walk
    ck3 = tmp_path / "walk3.json"
    ck3.write_text(ck.read_text())
    fresh = continue_plane(_Strided(cfg3, reach=4.5, kept=None), "predictor-corrector", ck3)
    assert not fresh.retired


def test_kept_stride_ranges_are_the_old_intervals_no_new_base_splits(tmp_path):
    from types import SimpleNamespace

    for name, edit in (("", ""), ("short", "{gamma: 0.67}"), ("long", "{gamma: 1.2}"),
                       ("mid", "{gamma: 0.8}"), ("high", "{gamma: 1.1}")):  # fmt: skip
        f = tmp_path / name
        f.mkdir(exist_ok=True)
        edits = f"  - stride_scaled: {edit}\n" if edit else "  - symmetric_cycle: {}\n"
        (f / "recipe.yaml").write_text(
            f"skill: run\nclip: deepmimic/humanoid3d_run.txt\nedits:\n{edits}cyclic: true\n"
        )
    fam = lambda *s: SimpleNamespace(  # noqa: E731
        cfg=RunFamilyConfig(strides=s), gamma0=1.0, folder=tmp_path
    )
    kept = RunFamily.kept_stride_ranges
    assert kept(fam("short", "long"), ["short"]) == [(0.67, 1.0)]
    assert kept(fam("short", "mid"), ["short"]) == []  # γ 0.8 splits [0.67, 1]
    assert kept(fam("short", "long", "high"), ["short", "long"]) == [(0.67, 1.0)]
    assert kept(fam("short", "long", "mid"), ["short", "long"]) == [(1.0, 1.2)]
    assert kept(fam("long"), ["short"]) is None  # an old base dropped
    assert kept(fam("short"), []) is None
