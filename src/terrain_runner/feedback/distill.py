"""Time-varying linear feedback distilled from sampling-based control.

The guided route of ALGORITHMS.md §2 (Liu, van de Panne, Yin 2016: one linear
feedback law per control fragment), in the form that measured best here:

1. from ``starts`` noisy start states, sampling-based control picks, at every
   fragment start, the best of ``samples`` random offsets of the policy's
   actions (each simulated for the fragment and ``lookahead`` more, scored by
   the scaled deviation ‖δs/σ_s‖ from the reference, a fall costing 50);
2. the trials it carries through are kept (for a clearing skill: those that
   pass the task check), and at every reference fragment k one ridge
   regression fits δa = M_k δs/σ_s + â_k to their states and chosen actions;
3. the result is a policy with one phase per fragment, switched by the
   reference clock, run like any other (``feedback.npz``).

Measured on the jump (``scripts/feedback/mpc_distill.py``): sampling control
succeeded from 155 of 160 full-noise starts, and the distilled policy from 79 %
of 200 fresh ones, against 3.5 % open loop; one linear law for the whole jump,
learned by CMA-ES, reached 5 %.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states
from terrain_runner.feedback.policy import FeedbackPolicy, FeedbackStructure
from terrain_runner.feedback.sensing import mirror_sign, scale_vector, sensor_vector


@dataclass(frozen=True)
class DistillConfig:
    """Settings of distillation (see the module docstring).

    Attributes:
      starts: noisy start states that sampling control runs from.
      samples: action samples per fragment and trial.
      lookahead: open-loop fragments after the sampled one, before scoring.
      cycles: for a cyclic skill, run cycles of data (fragments = cycles × K).
      ridge: ridge penalty of each fragment's regression.
      dagger_rounds: rounds that run the distilled policy from fresh noisy
        starts (for ``dagger_cycles`` cycles, or the clip), label the states
        it visits with sampling control, and refit on all labels so far: the
        data follow the policy, so errors it makes are in them.
      dagger_cycles: cycles each DAgger rollout runs (a cyclic skill).
      fall_cost: the score of a sample that falls.
      seed: seeds the noise and the samples.
    """

    starts: int = 160
    samples: int = 48
    lookahead: int = 2
    cycles: int = 3
    ridge: float = 3.0
    dagger_rounds: int = 0
    dagger_cycles: int = 10
    fall_cost: float = 50.0
    seed: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> DistillConfig:
        return cls(**dict(d))


def time_varying(structure: FeedbackStructure, K: int) -> FeedbackStructure:
    """The structure with one phase per reference fragment (the first phase's sets)."""
    return dataclasses.replace(structure, sensors=(structure.sensors[0],) * K)


def deviations(loop: ClosedLoop, states: np.ndarray, k: int) -> np.ndarray:
    """Scaled, mirrored δs/σ_s of ``states`` at fragment ``k`` of a run (first phase's set).

    ``k`` counts from the run's start (it wraps around a cyclic reference), so
    a turning frame (:meth:`ClosedLoop.frame_at`) has turned by ``k`` fragments.
    """
    ref, s = loop.ref, loop.structure
    kk = k % ref.K
    stance = np.full(len(states), ref.stance[kk])
    sens = loop.sense(states, stance, loop.frame_at(k), loop.level)
    parts = s.sensors[0]
    jr = kk * (ref.F // loop.control_steps)
    x = (sensor_vector(sens, parts, stance) - loop._s_ref[0][jr]) / scale_vector(parts)
    if s.mirror:
        x = np.where((stance == 1)[:, None], x * mirror_sign(parts), x)
    return x


#: The labels checkpoint of distillation, beside the skill's other artifacts.
CHECKPOINT = "distill_checkpoint.npz"
CHECKPOINT_VERSION = 1
#: Settings that change the labels: a checkpoint made with other values is not resumed.
_LABEL_KEYS = ("starts", "samples", "lookahead", "cycles", "dagger_cycles", "fall_cost", "seed")


def _label_settings(cfg: DistillConfig) -> dict:
    return {k: getattr(cfg, k) for k in _LABEL_KEYS}


def save_checkpoint(path, data_x, data_y, data_k, meta: dict) -> None:
    """The labels so far (one block per pass: the first, then each DAgger round) and their stats."""
    tmp = str(path) + ".tmp.npz"
    np.savez_compressed(
        tmp,
        x=np.concatenate(data_x).astype(np.float32),
        y=np.concatenate(data_y).astype(np.float32),
        k=np.concatenate(data_k).astype(np.int16),
        block=np.concatenate([np.full(len(b), i, np.int16) for i, b in enumerate(data_k)]),
        meta=np.array(json.dumps({"version": CHECKPOINT_VERSION, **meta})),
    )
    os.replace(tmp, path)  # a kill mid-write leaves the last checkpoint whole


def load_checkpoint(path, cfg: DistillConfig):
    """``(data_x, data_y, data_k, meta)`` from a checkpoint made with the same label settings, or None."""
    if path is None or not Path(path).is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if meta.get("version") != CHECKPOINT_VERSION or meta.get("settings") != _label_settings(
            cfg
        ):
            return None
        block = z["block"]
        nb = int(block.max()) + 1 if len(block) else 0
        parts = [(z["x"][block == i], z["y"][block == i], z["k"][block == i]) for i in range(nb)]
    return [p[0] for p in parts], [p[1] for p in parts], [p[2] for p in parts], meta


def distill(
    loop: ClosedLoop,
    start_state: np.ndarray,
    cfg: DistillConfig,
    *,
    task=None,
    progress=None,
    checkpoint=None,
) -> tuple[FeedbackPolicy, dict]:
    """Sampling control from noisy starts, then one regression per fragment.

    ``loop`` must run its reference with one phase per fragment (see
    :func:`time_varying`); ``task`` (a clearing skill's check) picks the
    trials to imitate, else every trial that did not fall.

    With ``checkpoint`` (a path), the labels are saved after the first pass
    and after every DAgger round, and a checkpoint made with the same label
    settings is resumed: asking for more ``dagger_rounds`` runs only the new
    ones. ``progress(done, total)`` is called once a fragment.
    """
    t0 = time.process_time()
    steps0 = loop.steps_simulated
    ref, s = loop.ref, loop.structure
    G = ref.K * (cfg.cycles if ref.cyclic else 1)
    Gd = ref.K * (cfg.dagger_cycles if ref.cyclic else 1)
    resumed = load_checkpoint(checkpoint, cfg)
    if resumed is None:
        done_rounds = 0
    else:
        data_x, data_y, data_k, meta = resumed
        done_rounds = min(len(meta["dagger"]), cfg.dagger_rounds)
        # a checkpoint with more rounds than asked for: keep only the rounds asked for
        data_x, data_y, data_k = (
            data_x[: 1 + done_rounds],
            data_y[: 1 + done_rounds],
            data_k[: 1 + done_rounds],
        )
    total = (G if resumed is None else 0) + (cfg.dagger_rounds - done_rounds) * Gd
    tick = _ticker(progress, total)
    if resumed is None:
        first = _first_pass(loop, start_state, cfg, task, tick)
        data_x, data_y, data_k = [_f32(first.pop("x"))], [_f32(first.pop("y"))], [first.pop("k")]
        meta = {
            "settings": _label_settings(cfg),
            **first,
            "dagger": [],
            "core_seconds": 0.0,
            "sim_steps": 0,
        }
    rounds = meta["dagger"][:done_rounds]
    prior_core, prior_steps = meta["core_seconds"], meta["sim_steps"]

    def save():
        if checkpoint is not None:
            meta.update(
                dagger=rounds,
                core_seconds=prior_core + time.process_time() - t0,
                sim_steps=prior_steps + loop.steps_simulated - steps0,
            )
            save_checkpoint(checkpoint, data_x, data_y, data_k, meta)

    if resumed is None:
        save()
    Ms, As = _fit(data_x, data_y, data_k, ref.K, cfg.ridge)
    for r in range(done_rounds, cfg.dagger_rounds):
        policy = FeedbackPolicy(s, tuple(Ms), np.array(As))
        x, y, k, info = _dagger_round(loop, start_state, cfg, policy, r, task, tick)
        data_x.append(_f32(x))
        data_y.append(_f32(y))
        data_k.append(k)
        rounds.append(info)
        Ms, As = _fit(data_x, data_y, data_k, ref.K, cfg.ridge)
        save()
    policy = FeedbackPolicy(s, tuple(Ms), np.array(As))
    stats = {
        "sampled_control_success": meta["sampled_control_success"],
        "trials_imitated": meta["trials_imitated"],
        "labels": int(sum(len(k) for k in data_k)),
        "core_seconds": prior_core + time.process_time() - t0,
        "sim_steps": int(prior_steps + loop.steps_simulated - steps0),
        "resumed_rounds": done_rounds if resumed is not None else None,
        "dagger": rounds,
    }
    return policy, stats


def _f32(a: np.ndarray) -> np.ndarray:
    """Labels are kept (and checkpointed) in float32, so that a resumed run fits the same numbers."""
    return np.asarray(a, np.float32)


def _ticker(progress, total: int):
    count = [0]

    def tick():
        count[0] += 1
        if progress:
            progress(count[0], total)

    return tick


def _sample_best(loop, states, g: int, A: np.ndarray, cfg: DistillConfig, horizon: int):
    """Per state, the action of ``A`` ``(n, N, m)`` with the lowest score over ``horizon`` fragments."""
    n, N, m = A.shape
    e = loop.simulate(
        np.repeat(states, N, 0), 1 + horizon, start_fragment=g, first_action=A.reshape(-1, m)
    )
    c = (e.deviation + cfg.fall_cost * (e.fall_step >= 0)).reshape(n, N)
    return A[np.arange(n), c.argmin(1)]


def _first_pass(loop, start_state, cfg: DistillConfig, task, tick) -> dict:
    """Sampling control from ``starts`` noisy starts; the labels of the trials it carries through."""
    ref, s = loop.ref, loop.structure
    rng = np.random.default_rng([cfg.seed, 1])
    B, N = cfg.starts, cfg.samples
    G = ref.K * (cfg.cycles if ref.cyclic else 1)
    start = perturb_states(loop.model, start_state, B, np.random.default_rng([cfg.seed, 2]))
    X = np.zeros((B, G, s.n(0)))
    Y = np.zeros((B, G, s.m))
    state = start.copy()
    for g in range(G):
        k = g % ref.K
        X[:, g] = deviations(loop, state, k)
        L = min(cfg.lookahead, G - 1 - g) if ref.cyclic else min(cfg.lookahead, ref.K - 1 - k)
        A = rng.uniform(-s.action_limit, s.action_limit, (B, N, s.m))
        A[:, 0] = 0.0
        Y[:, g] = _sample_best(loop, state, g, A, cfg, L)
        e1 = loop.simulate(state, 1, start_fragment=g, first_action=Y[:, g], record_states=True)
        nxt = e1.states[:, -1]
        state = np.where(np.isnan(nxt), state, nxt)
        tick()
    ep = loop.simulate(start, G, first_action=Y, record_steps=task is not None)
    good = task.check(ep)[0] if task is not None else ep.survived
    # the data: (state deviation, chosen action, reference fragment)
    gi = np.tile(np.arange(G), int(good.sum()))
    return {
        "x": X[good].reshape(-1, s.n(0)),
        "y": Y[good].reshape(-1, s.m),
        "k": gi % ref.K,
        "sampled_control_success": float(good.mean()),
        "trials_imitated": int(good.sum()),
    }


def _dagger_round(
    loop, start_state, cfg: DistillConfig, policy: FeedbackPolicy, r: int, task, tick
):
    """Run ``policy`` from fresh noisy starts; label the fragment starts it visits by sampling."""
    ref, s = loop.ref, loop.structure
    B, N = cfg.starts, cfg.samples
    rng = np.random.default_rng([cfg.seed, 4, r])
    st0 = perturb_states(loop.model, start_state, B, np.random.default_rng([cfg.seed, 3, r]))
    Gd = ref.K * (cfg.dagger_cycles if ref.cyclic else 1)
    ep = loop.simulate(
        st0,
        Gd,
        M=[m[None] for m in policy.M],
        a_hat=policy.a_hat[None],
        record_states=True,
        record_steps=task is not None,
    )
    ok = task.check(ep)[0] if task is not None else ep.survived
    per_frag = ref.F // loop.control_steps
    S = ep.states[:, : Gd * per_frag : per_frag]  # (B, Gd, nstate) at fragment starts
    bi, gg = np.nonzero(~np.isnan(S[..., 0]))
    xs, ys, ks = [], [], []
    for g in range(Gd):
        rows = bi[gg == g]
        if len(rows):
            states = S[rows, g]
            x = deviations(loop, states, g)
            L = min(cfg.lookahead, Gd - 1 - g) if ref.cyclic else min(cfg.lookahead, ref.K - 1 - g)
            A = rng.uniform(-s.action_limit, s.action_limit, (len(rows), N, s.m))
            A[:, 0] = np.clip(
                x @ policy.M[g % ref.K].T + policy.a_hat[g % ref.K], -s.action_limit, s.action_limit
            )
            xs.append(x)
            ys.append(_sample_best(loop, states, g, A, cfg, L))
            ks.append(np.full(len(rows), g % ref.K))
        tick()
    info = {
        "round": r,
        "states_labelled": int(len(bi)),
        "median_fragments_before": float(np.median(ep.survival_steps() / ref.F)),
        "success_before": float(np.mean(ok)),
    }
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ks), info


def _fit(xs, ys, ks, K: int, ridge: float):
    """One ridge regression per reference fragment over all labels so far."""
    X, Y, Kk = (
        np.concatenate(xs).astype(float),
        np.concatenate(ys).astype(float),
        np.concatenate(ks),
    )
    if len(X) == 0:
        raise ValueError("sampling control carried no trial through: nothing to distil")
    Ms, As = [], []
    for k in range(K):
        sel = Kk == k
        if not sel.any():  # no trial to imitate here: no feedback in this fragment
            Ms.append(np.zeros((Y.shape[1], X.shape[1])))
            As.append(np.zeros(Y.shape[1]))
            continue
        Xa = np.hstack([X[sel], np.ones((sel.sum(), 1))])
        R = ridge * np.eye(Xa.shape[1])
        R[-1, -1] = 1e-9  # the affine term is (almost) not penalized
        W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ Y[sel])
        Ms.append(W[:-1].T)
        As.append(W[-1])
    return Ms, As
