"""Guided learning of the feedback matrices: sample, label, regress (ALGORITHMS.md §2).

The documented faster route to the same matrices (Liu, van de Panne, Yin 2016,
"guided learning of control graphs"), built on our batched rollouts:

1. run the current policy from noisy start states and collect the states it
   visits at fragment boundaries (DAgger: the data follow the policy);
2. for each collected state, sample action offsets around the policy's own
   output, simulate the fragment with each (and ``lookahead`` more with the
   policy), and score where it leads: the scaled deviation ‖δs/σ_s‖ from the
   reference, and a large cost for a fall. The label is the soft-min weighted
   mean of the samples, as in SAMCON's elite averaging;
3. fit δa = M δs/σ_s + â to all labels so far by ridge regression, pooled over
   both stance sides (mirrored);
4. repeat, keeping the policy that survives best on a fixed set of noisy starts.

The result initializes (or replaces) CMA-ES: the regression gives a directed
signal where CMA, from zero, only sees survival times.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.sensing import mirror_sign, scale_vector, sensor_vector


@dataclass(frozen=True)
class GuidedConfig:
    """Settings of guided learning.

    Attributes:
      iterations: collect-label-regress rounds.
      starts: noisy starts whose rollouts provide the states, per round.
      collect_fragments: fragments each collecting rollout runs (at most).
      states: labelled states per round (a random subset of those visited).
      samples: action samples per labelled state.
      spread: half-width (rad) of the uniform action samples around the policy.
      lookahead: fragments simulated with the policy after the sampled one.
      temperature: soft-min temperature of the labels (in cost units).
      ridge: ridge penalty of the regression.
      fall_cost: cost of a sample that falls.
      eval_starts, eval_fragments: the fixed noisy test that picks the best round.
      label: "softmin" (weighted mean of the samples by their cost) or
        "linear" (fit the deviations the samples lead to as linear in the
        action, z ≈ z_0 + B a, and take the regularized least-squares action:
        it uses every sample, so it is far less noisy than picking one).
      action_cost: λ of the linear label's ‖a‖² (per unit of ‖z‖²).
      seed: noise and sampling seed.
      sample_seed: a separate seed of the action samples alone (to measure
        how repeatable the labels are).
    """

    iterations: int = 6
    starts: int = 24
    collect_fragments: int = 40
    states: int = 300
    samples: int = 48
    spread: float = 0.3
    lookahead: int = 1
    temperature: float = 0.3
    ridge: float = 3.0
    fall_cost: float = 50.0
    eval_starts: int = 32
    eval_fragments: int = 80
    label: str = "linear"
    action_cost: float = 1.0
    seed: int = 0
    sample_seed: int = 0


class GuidedLearner:
    """Collect, label, regress; ``step()`` does one round."""

    def __init__(
        self, loop: ClosedLoop, start_state: np.ndarray, cfg: GuidedConfig, init: FeedbackPolicy
    ):
        if loop.control_steps != loop.ref.F:
            raise ValueError("guided learning labels whole fragments: use control_steps = F")
        if loop.structure.n_phases != 1:
            raise ValueError("guided learning handles one-phase policies")
        self.loop = loop
        self.start_state = np.asarray(start_state, float)
        self.cfg = cfg
        self.policy = init
        self.best = init
        self.best_score = -np.inf
        self.X: list[np.ndarray] = []
        self.Y: list[np.ndarray] = []
        self.K_labels: list[np.ndarray] = []
        self.S_labels: list[np.ndarray] = []
        self.round = 0
        self.history: list[dict] = []
        self.core_seconds = 0.0
        rng = np.random.default_rng([cfg.seed, 999])
        self.eval_states = perturb_states(loop.model, self.start_state, cfg.eval_starts, rng)

    def _M(self, p: FeedbackPolicy, b: int = 1):
        return [p.M[0][None]], p.a_hat[None]

    def evaluate(self, p: FeedbackPolicy) -> dict:
        M, a = self._M(p)
        ep = self.loop.simulate(self.eval_states, self.cfg.eval_fragments, M=M, a_hat=a)
        frags = ep.survival_steps() / self.loop.ref.F
        return {
            "median_fragments": float(np.median(frags)),
            "mean_fragments": float(frags.mean()),
            "survived": float(ep.survived.mean()),
        }

    def step(self) -> dict:
        t0 = time.process_time()
        cfg, loop, ref = self.cfg, self.loop, self.loop.ref
        s = loop.structure
        rng = np.random.default_rng([cfg.seed, self.round])
        rng_a = np.random.default_rng([cfg.seed, self.round, cfg.sample_seed + 1])
        # 1. states visited by the current policy
        starts = perturb_states(loop.model, self.start_state, cfg.starts, rng)
        M, a = self._M(self.policy)
        ep = loop.simulate(starts, cfg.collect_fragments, M=M, a_hat=a, record_states=True)
        st = ep.states[:, :-1]  # (b, G, nstate) at fragment starts (control_steps = F)
        ok = ~np.isnan(st[..., 0])
        bi, gi = np.nonzero(ok)
        pick = rng.choice(len(bi), size=min(cfg.states, len(bi)), replace=False)
        bi, gi = bi[pick], gi[pick]
        # 2. label: sample actions around the policy's, simulate, score
        X, Y = [], []
        for k in range(ref.K):
            sel = (gi % ref.K) == k if ref.cyclic else gi == k
            if not sel.any():
                continue
            S0 = st[bi[sel], gi[sel]]
            x, base = self._features(S0, k)
            n = len(S0)
            N = cfg.samples
            acts = base[:, None, :] + rng_a.uniform(-cfg.spread, cfg.spread, (n, N, s.m))
            acts[:, 0] = base  # the policy's own action is always a candidate
            acts = np.clip(acts, -s.action_limit, s.action_limit)
            cost = np.empty((n, N))
            chunk = max(1, 2048 // N)
            for i in range(0, n, chunk):
                rows = slice(i, min(n, i + chunk))
                m_ = len(S0[rows])
                e = loop.simulate(
                    np.repeat(S0[rows], N, axis=0),
                    1 + cfg.lookahead,
                    M=[np.repeat(M[0], m_ * N, axis=0)] if True else None,
                    a_hat=np.repeat(a, m_ * N, axis=0),
                    start_fragment=k,
                    first_action=acts[rows].reshape(m_ * N, s.m),
                )
                c = e.deviation + cfg.fall_cost * (~e.survived)
                cost[rows] = c.reshape(m_, N)
                z = e.boundary_deviation[:, 1:].reshape(m_ * N, -1)
                if i == 0:
                    Z = np.empty((n, N, z.shape[1]))
                Z[rows] = z.reshape(m_, N, -1)
            if cfg.label == "softmin":
                w = np.exp(-(cost - cost.min(1, keepdims=True)) / cfg.temperature)
                w /= w.sum(1, keepdims=True)
                Y.append((w[..., None] * acts).sum(1))
            else:
                Y.append(self._linear_labels(acts, Z, base))
            X.append(x)
            self.K_labels.append(np.full(len(x), k))
            self.S_labels.append(S0)
        self.X.append(np.concatenate(X))
        self.Y.append(np.concatenate(Y))
        # 3. regress on everything so far
        self.policy = self.fit(np.concatenate(self.X), np.concatenate(self.Y))
        score = self.evaluate(self.policy)
        if score["mean_fragments"] > self.best_score:
            self.best_score = score["mean_fragments"]
            self.best = self.policy
        self.core_seconds += time.process_time() - t0
        rec = {
            "round": self.round,
            "labels": int(sum(len(y) for y in self.Y)),
            "r2": self.r2,
            "label_rms": float(np.sqrt((np.concatenate(self.Y) ** 2).mean())),
            **score,
            "core_seconds": self.core_seconds,
        }
        self.history.append(rec)
        self.round += 1
        return rec

    def _linear_labels(self, acts: np.ndarray, Z: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Per state: z ≈ z_0 + B a from the samples that did not fall; a* = argmin ‖z‖² + λ‖a‖²."""
        s = self.loop.structure
        out = base.copy()
        lam = self.cfg.action_cost
        for i in range(len(acts)):
            ok = ~np.isnan(Z[i]).any(axis=1)
            if ok.sum() < s.m + 2:
                continue  # too few survivors to fit: keep the policy's action
            A = np.hstack([np.ones((ok.sum(), 1)), acts[i, ok]])
            coef, *_ = np.linalg.lstsq(A, Z[i, ok], rcond=None)  # (1 + m, nz)
            z0, B = coef[0], coef[1:].T  # (nz,), (nz, m)
            a = -np.linalg.solve(B.T @ B + lam * np.eye(s.m), B.T @ z0)
            out[i] = np.clip(a, -s.action_limit, s.action_limit)
        return out

    def _features(self, states: np.ndarray, k: int):
        """Scaled, mirrored deviations ``x`` and the current policy's actions at fragment ``k``."""
        loop, s = self.loop, self.loop.structure
        stance = np.full(len(states), loop.ref.stance[k])
        sens = loop.sense(states, stance, loop.frame_heading)
        parts = s.sensors[0]
        jr = k * (loop.ref.F // loop.control_steps)
        ds = sensor_vector(sens, parts, stance) - loop._s_ref[0][jr]
        x = ds / scale_vector(parts)
        if s.mirror:
            x = np.where((stance == 1)[:, None], x * mirror_sign(parts), x)
        base = x @ self.policy.M[0].T + self.policy.a_hat[0]
        return x, np.clip(base, -s.action_limit, s.action_limit)

    def fit(self, X: np.ndarray, Y: np.ndarray) -> FeedbackPolicy:
        """Ridge regression Y ≈ X Mᵀ + â (the intercept is not penalized)."""
        n, d = X.shape
        Xa = np.hstack([X, np.ones((n, 1))])
        R = self.cfg.ridge * np.eye(d + 1)
        R[-1, -1] = 0.0
        W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ Y)  # (d + 1, m)
        M = W[:-1].T
        a_hat = W[-1][None]
        resid = Y - Xa @ W
        self.r2 = float(1 - resid.var(0).sum() / max(Y.var(0).sum(), 1e-12))
        return dataclasses.replace(self.policy, M=(M,), a_hat=a_hat)
