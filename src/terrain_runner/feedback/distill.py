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
import time
from dataclasses import dataclass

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
      fall_cost: the score of a sample that falls.
      seed: seeds the noise and the samples.
    """

    starts: int = 160
    samples: int = 48
    lookahead: int = 2
    cycles: int = 3
    ridge: float = 3.0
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
    """Scaled, mirrored δs/σ_s of ``states`` at reference fragment ``k`` (first phase's set)."""
    ref, s = loop.ref, loop.structure
    kk = k % ref.K
    stance = np.full(len(states), ref.stance[kk])
    sens = loop.sense(states, stance, loop.frame_heading)
    parts = s.sensors[0]
    jr = kk * (ref.F // loop.control_steps)
    x = (sensor_vector(sens, parts, stance) - loop._s_ref[0][jr]) / scale_vector(parts)
    if s.mirror:
        x = np.where((stance == 1)[:, None], x * mirror_sign(parts), x)
    return x


def distill(
    loop: ClosedLoop, start_state: np.ndarray, cfg: DistillConfig, *, task=None, progress=None
) -> tuple[FeedbackPolicy, dict]:
    """Sampling control from noisy starts, then one regression per fragment.

    ``loop`` must run its reference with one phase per fragment (see
    :func:`time_varying`); ``task`` (a clearing skill's check) picks the
    trials to imitate, else every trial that did not fall.
    """
    t0 = time.process_time()
    ref, s = loop.ref, loop.structure
    rng = np.random.default_rng([cfg.seed, 1])
    B, N = cfg.starts, cfg.samples
    G = ref.K * (cfg.cycles if ref.cyclic else 1)
    start = perturb_states(loop.model, start_state, B, np.random.default_rng([cfg.seed, 2]))
    X = np.zeros((B, G, s.n(0)))
    Y = np.zeros((B, G, s.m))
    state = start.copy()
    alive = np.ones(B, bool)
    for g in range(G):
        k = g % ref.K
        X[:, g] = deviations(loop, state, k)
        L = min(cfg.lookahead, G - 1 - g) if ref.cyclic else min(cfg.lookahead, ref.K - 1 - k)
        A = rng.uniform(-s.action_limit, s.action_limit, (B, N, s.m))
        A[:, 0] = 0.0
        e = loop.simulate(
            np.repeat(state, N, 0), 1 + L, start_fragment=g, first_action=A.reshape(-1, s.m)
        )
        c = (e.deviation + cfg.fall_cost * (e.fall_step >= 0)).reshape(B, N)
        Y[:, g] = A[np.arange(B), c.argmin(1)]
        e1 = loop.simulate(state, 1, start_fragment=g, first_action=Y[:, g], record_states=True)
        nxt = e1.states[:, -1]
        alive &= ~np.isnan(nxt).any(axis=1)
        state = np.where(np.isnan(nxt), state, nxt)
        if progress:
            progress(g, G)
    ep = loop.simulate(start, G, first_action=Y, record_steps=task is not None)
    if task is not None:
        good, _ = task.check(ep)
    else:
        good = ep.survived
    Ms, As = [], []
    for k in range(ref.K):
        cols = np.arange(k, G, ref.K)
        xk = X[good][:, cols].reshape(-1, s.n(0))
        yk = Y[good][:, cols].reshape(-1, s.m)
        Xa = np.hstack([xk, np.ones((len(xk), 1))])
        R = cfg.ridge * np.eye(Xa.shape[1])
        R[-1, -1] = 0.0
        W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ yk)
        Ms.append(W[:-1].T)
        As.append(W[-1])
    policy = FeedbackPolicy(s, tuple(Ms), np.array(As))
    stats = {
        "sampled_control_success": float(good.mean()),
        "trials_imitated": int(good.sum()),
        "labels": int(good.sum() * G),
        "core_seconds": time.process_time() - t0,
        "sim_steps": int(loop.steps_simulated),
    }
    return policy, stats
