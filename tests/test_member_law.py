"""Member laws: the run law re-learned as a correction around each family centre."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import REPO

from terrain_runner.errors import InputError
from terrain_runner.parameterize.member_law import (
    MEMBER_LAWS_FILE,
    MemberLawConfig,
    MemberLaws,
    fit_correction,
)

RUN = REPO / "skills" / "run"


class _Law:
    """The two fields of a law that the fit reads."""

    def __init__(self, M, a):
        self.M, self.a_hat = tuple(M), np.asarray(a)


def test_the_fit_recovers_a_planted_correction_and_pools_a_straight_member():
    rng = np.random.default_rng(0)
    K, m, n = 4, 2, 3
    law = _Law(rng.normal(size=(K, m, n)) * 0.1, rng.normal(size=(K, m)) * 0.1)
    dM_true, da_true = rng.normal(size=(K, m, n)) * 0.2, rng.normal(size=(K, m)) * 0.2
    k = rng.integers(0, K, 4000)
    x = rng.normal(size=(4000, n))
    y = np.stack(
        [
            (law.M[j] + dM_true[j]) @ xi + law.a_hat[j] + da_true[j]
            for xi, j in zip(x, k, strict=True)
        ]
    )
    dM, da = fit_correction(law, x, y, k, ridge=1e-6, pooled=False, action_limit=10.0)
    assert np.allclose(dM, dM_true, atol=1e-6) and np.allclose(da, da_true, atol=1e-6)
    # pooled: the halves share one fit, the mean of theirs where they differ
    dMp, dap = fit_correction(law, x, y, k, ridge=1e-6, pooled=True, action_limit=10.0)
    assert np.allclose(dMp[:2], dMp[2:])
    assert np.allclose(dMp[0], (dM_true[0] + dM_true[2]) / 2, atol=0.05)
    # the ridge shrinks toward no correction, never toward a zero law
    dMr, _ = fit_correction(law, x, y, k, ridge=1e9, pooled=False, action_limit=10.0)
    assert np.abs(dMr).max() < 1e-3


def _laws(K=4, m=2, n=3):
    rng = np.random.default_rng(1)
    theta = np.array([[0.0, 3.0], [2.0, 3.0], [0.0, 4.0], [2.0, 4.0]])
    z = rng.normal(size=(4, 5))
    return MemberLaws(
        theta, z, rng.normal(size=(4, K, m, n)), rng.normal(size=(4, K, m)), (2.0, 0.5)
    )


def test_member_laws_are_exact_at_centres_mirrored_for_right_turns_and_saved(tmp_path):
    laws = _laws()
    for i, t in enumerate(laws.theta):
        dM, da = laws.at(t)
        assert np.allclose(dM, laws.dM[i], atol=1e-9) and np.allclose(da, laws.da[i], atol=1e-9)
    # a right turn is the left turn with its half cycles swapped
    dM, da = laws.at((-2.0, 3.0))
    assert np.allclose(dM, np.roll(laws.dM[1], 2, axis=0), atol=1e-9)
    assert np.allclose(da, np.roll(laws.da[1], 2, axis=0), atol=1e-9)
    path = tmp_path / MEMBER_LAWS_FILE
    laws.save(path)
    back = MemberLaws.load(path)
    assert np.allclose(back.dM, laws.dM, atol=1e-6) and back.scale == (2.0, 0.5)
    # learned on another family: refused, with what to do
    th = np.vstack([laws.theta, [[-2.0, 3.0]]])
    Z = np.vstack([laws.z, laws.z[1:2]])
    back.check(path, th, Z, 4, (2, 3))
    Z2 = Z.copy()
    Z2[0, 0] += 0.1
    with pytest.raises(InputError, match="--member-laws"):
        back.check(path, th, Z2, 4, (2, 3))
    (tmp_path / "bad.npz").write_bytes(b"not a file")
    with pytest.raises(InputError, match="bad.npz"):
        MemberLaws.load(tmp_path / "bad.npz")


def test_member_law_config_checks_its_settings():
    assert MemberLawConfig.from_dict({"rounds": 1}).rounds == 1
    with pytest.raises(ValueError, match="unknown"):
        MemberLawConfig.from_dict({"round": 1})
    with pytest.raises(ValueError):
        MemberLawConfig(sigma=0.0)


def test_a_learned_correction_reaches_every_member_the_family_builds(tmp_path, capsys):
    """`parameterize --member-laws` learns a correction at each centre (a tiny teacher
    here), records its compute, and the family's controllers carry it from then on; a
    family walked again refuses the stale file."""
    from terrain_runner.cli import main
    from terrain_runner.parameterize.model import family_model
    from terrain_runner.parameterize.train import load_family
    from terrain_runner.tracking import artifact

    folder = tmp_path / "run"
    shutil.copytree(RUN, folder, ignore=shutil.ignore_patterns("*checkpoint*", "*.png"))
    text = (folder / "recipe.yaml").read_text()
    assert "parameterize:\n" in text
    text = text.replace(
        "parameterize:\n",
        "parameterize:\n  member_laws: {rounds: 1, starts: 2, fragments: 3, samples: 3}\n",
        1,
    )
    (folder / "recipe.yaml").write_text(text)
    assert main(["parameterize", str(folder), "--member-laws", "--workers", "1", "--quiet"]) == 0
    assert "member laws at" in capsys.readouterr().out
    entry = artifact.read_skill_json(folder)["stages"]["parameterize"]
    assert entry["member_laws"]["core_seconds"] > 0
    assert entry["member_laws"]["config"]["samples"] == 3
    assert not (folder / "member_laws_checkpoint.npz").exists()

    fam = load_family(folder, nthread=1)
    thetas, Z, _ = family_model(folder, fam.dim)
    i = int(np.argmax(thetas[:, 0]))
    theta, z = tuple(thetas[i]), Z[i]
    dM, da = fam.member_laws.at(theta)
    assert np.abs(dM).max() > 0  # the teacher's labels moved the law
    plain = fam.controller(theta, z, correct=False).policy
    ctl = fam.controller(theta, z).policy
    assert all(np.allclose(c, p + d) for c, p, d in zip(ctl.M, plain.M, dM, strict=True))
    assert np.allclose(ctl.a_hat, plain.a_hat + da)
    # the right turn carries the left turn's correction with its halves swapped
    mirror = fam.controller((-theta[0], theta[1]), z, correct=False).policy
    right = fam.controller((-theta[0], theta[1]), z).policy
    K = len(dM)
    assert np.allclose(right.M[0] - mirror.M[0], dM[K // 2], atol=1e-6)

    with np.load(folder / "family.npz", allow_pickle=False) as f:
        arrays = {k: np.array(f[k]) for k in f.files}
    arrays["z"][i, 0] += 0.05  # the family walked again
    np.savez_compressed(folder / "family.npz", **arrays)
    with pytest.raises(InputError, match="--member-laws"):
        load_family(folder, nthread=1).controller(theta, z)
