"""The left/right-symmetric run (paper §4.1.2): a mirrored reference and one law for both halves."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import symmetrized
from terrain_runner.feedback.guided_law import GuidedLaw, GuidedLawConfig
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.sensing import mirror_sign
from terrain_runner.feedback.setup import load_setup, make_loop
from terrain_runner.sim.simulation import split_state

RUN = Path(__file__).resolve().parents[1] / "skills" / "run"


@pytest.fixture(scope="module")
def symmetric():
    skill, _track, model, ref, setup = load_setup(RUN)
    sref = symmetrized(ref)
    setup = dataclasses.replace(setup, symmetric=True)
    return skill, model, ref, sref, setup


def test_the_reference_half_cycles_are_mirror_images(symmetric):
    skill, model, ref, sref, setup = symmetric
    h = ref.K // 2
    assert sref.symmetric and not ref.symmetric
    assert np.array_equal(sref.ctrl[h:], skeleton.mirror_action(sref.ctrl[:h]))
    # the average of the two halves: each half moves, by about the tracking's own noise
    assert 0 < np.abs(sref.ctrl - ref.ctrl).mean() < 0.1
    loop = make_loop(skill, model, sref, setup, nthread=1)
    parts = setup.structure.sensors[0]
    v = loop._s_ref[0]
    n = (len(v) - 1) // 2
    assert np.allclose(v[n : 2 * n], v[:n] * mirror_sign(parts))
    assert np.array_equal(v[-1], v[0])
    asym = make_loop(skill, model, ref, setup, nthread=1)._s_ref[0]
    assert not np.allclose(asym[n : 2 * n], asym[:n] * mirror_sign(parts), atol=1e-2)


def test_an_asymmetric_stance_schedule_is_refused(symmetric):
    _skill, _model, ref, _sref, _setup = symmetric
    with pytest.raises(ValueError, match="mirrored"):
        symmetrized(dataclasses.replace(ref, stance=np.zeros(ref.K, int)))


def test_the_guided_law_shares_one_fit_per_half_cycle_pair(symmetric):
    skill, model, ref, sref, setup = symmetric
    rng = np.random.default_rng(0)
    h, n, m = ref.K // 2, setup.structure.n(0), setup.structure.m
    x = rng.standard_normal((400, n)).astype(np.float32)
    k = rng.integers(0, ref.K, 400).astype(np.int16)
    W = rng.standard_normal((h, m, n))
    y = np.einsum("bmn,bn->bm", W[k % h], x).astype(np.float32)
    cfg = GuidedLawConfig(rounds=1, eval_starts=1)
    fits = {}
    for r, shared in ((sref, True), (ref, False)):
        law = GuidedLaw(make_loop(skill, model, r, setup, nthread=1), r.start_state, cfg)
        law.data_x, law.data_y, law.data_k = [x], [y], [k]
        p = fits[shared] = law.refit()
        same = all(np.array_equal(p.M[i], p.M[i + h]) for i in range(h))
        assert same == shared
    # pooled, each pair's gains are fitted on both halves' labels: nearer the generating W
    err = {sh: max(np.abs(p.M[i] - W[i % h]).max() for i in range(ref.K)) for sh, p in fits.items()}
    assert err[True] < err[False] and err[True] < 0.3


def test_a_mirrored_start_runs_as_the_mirror_image(symmetric):
    """Under one law for both halves, a start and its mirror image, started half a cycle
    apart, run as mirror images of each other: a right-stance fragment is a mirrored
    left-stance one."""
    skill, model, _ref, sref, setup = symmetric
    rng = np.random.default_rng(3)
    h, s = sref.K // 2, setup.structure
    M = rng.normal(0, 0.05, (h, s.m, s.n(0)))
    A = rng.normal(0, 0.02, (h, s.m))
    law = FeedbackPolicy(s, tuple(M) + tuple(M), np.concatenate([A, A]))
    loop = make_loop(skill, model, sref, setup, nthread=1)
    loop.frame_heading = 0.0  # the mirror plane is the world's y = 0
    start = np.array(sref.start_state)
    start[2] = 0.0  # root y on the mirror plane
    t, q, v = split_state(model, start[None])
    mirrored = np.concatenate([t[:, None], skeleton.mirror_qpos(q), skeleton.mirror_qvel(v)], 1)
    Ms, As = [mm[None] for mm in law.M], law.a_hat[None]
    a = loop.simulate(start[None], 2, M=Ms, a_hat=As, start_fragment=0)
    b = loop.simulate(mirrored, 2, M=Ms, a_hat=As, start_fragment=h)
    assert a.fall_step[0] < 0 and b.fall_step[0] < 0
    _, qa, _ = split_state(model, a.end_state)
    _, qb, _ = split_state(model, b.end_state)
    assert np.abs(skeleton.mirror_qpos(qa) - qb).max() < 1e-3
    # and the same start under the unshared law does not: its halves differ
    law2 = FeedbackPolicy(s, tuple(M) + tuple(-M), np.concatenate([A, -A]))
    c = loop.simulate(
        mirrored, 2, M=[mm[None] for mm in law2.M], a_hat=law2.a_hat[None], start_fragment=h
    )
    _, qc, _ = split_state(model, c.end_state)
    assert np.abs(skeleton.mirror_qpos(qa) - qc).max() > 1e-2
