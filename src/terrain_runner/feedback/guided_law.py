"""The guided law: per-fragment linear feedback refitted on policy-centred, look-ahead labels.

The learning half of the run controller (ALGORITHMS.md §1, "a weak law plus one
step of sampled foresight"; after Liu, van de Panne and Yin 2016). Each round:

1. from ``starts`` fresh noisy starts, a teacher runs ``fragments`` control
   fragments. At each fragment it samples ``samples`` actions around the
   current law's output (Gaussian, σ = ``sigma`` rad), simulates each over the
   fragment plus ``lookahead`` fragments *with the current law acting in the
   look-ahead*, and scores it by the scaled deviation ‖δs/σ_s‖ plus
   ``fall_cost`` for a fall;
2. the label is the soft-min weighted mean of the samples, with temperature
   ``temperature`` × the spread of the costs of the samples that did not fall
   (``spread``: their standard deviation, or their range, which gives softer
   labels: a law of 1.4 run cycles alone against 2.4, and foresight around it
   that holds 1 of 24 starts against 24 of 24; docs/feedback.md); the teacher
   executes that label, so the states it visits stay near the law's;
3. one ridge regression per reference fragment k fits δa = M_k δs/σ_s + â_k
   (Eqs. 1-3, full rank) to all labels so far. On a symmetric reference
   (:func:`~terrain_runner.feedback.closedloop.symmetrized`) fragments k and
   k + K/2 share one fit on both half cycles' labels, each already mirrored
   into the right-stance frame: M_{k+K/2} = P_s M_k P_a in the world's terms,
   twice the labels per gain, and a right turn that is a mirrored left one.

Labels that follow the current law converge with it, where best-of-N labels
around zero are mostly noise (ALGORITHMS.md §1's imitation table). The law is
weak alone (about two run cycles) and is meant to be run under
:class:`~terrain_runner.feedback.foresight.ForesightController`.

Rounds are resumable: the labels of every finished round are checkpointed,
and a run with the same label settings continues from them. Everything is
deterministic from ``seed``.

Measured and not kept: CMA-ES on the law's own survival, over one correction
(ΔM, Δâ) shared by every fragment's law and seeded at the guided fit, doubles
what the law survives alone (median 1.3 → 2.6 cycles in 10-60 generations) but
makes it a worse model inside the look-ahead: foresight around it ran a
median 6.6 cycles against 8.5 around the guided fit (docs/feedback.md).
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
from terrain_runner.feedback.distill import _fit, deviations
from terrain_runner.feedback.policy import FeedbackPolicy

#: The labels checkpoint of guided learning, beside the skill's other artifacts.
CHECKPOINT = "guided_checkpoint.npz"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class GuidedLawConfig:
    """Settings of guided learning (a recipe's ``feedback.guided``); see the module docstring."""

    rounds: int = 6
    starts: int = 24
    fragments: int = 40
    samples: int = 32
    sigma: float = 0.15
    lookahead: int = 3
    temperature: float = 0.2
    spread: str = "std"
    ridge: float = 3.0
    fall_cost: float = 50.0
    eval_starts: int = 24
    eval_cycles: int = 5
    seed: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> GuidedLawConfig:
        d = dict(d or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"guided: unknown keys {sorted(unknown)}")
        return cls(**d)

    def label_settings(self) -> dict:
        """What changes the labels: a checkpoint made with other values is not resumed."""
        d = self.to_dict()
        for k in ("rounds", "ridge", "eval_starts", "eval_cycles"):
            d.pop(k)
        return d


def soft_min_labels(
    actions: np.ndarray,
    cost: np.ndarray,
    fell: np.ndarray,
    temperature: float,
    spread: str = "range",
):
    """Per row, the soft-min weighted mean of ``actions`` ``(n, N, m)`` by ``cost`` ``(n, N)``.

    The temperature is ``temperature`` × the spread of the costs of the
    samples that did not fall: their range (max − min) or, with
    ``spread="std"``, their standard deviation (sharper weights). A row where
    every sample falls gets the plain argmin, one where none differs the mean.
    """
    n = len(cost)
    out = np.empty((n, actions.shape[2]))
    for i in range(n):
        ok = ~fell[i]
        if not ok.any():
            out[i] = actions[i, cost[i].argmin()]
            continue
        c = cost[i, ok]
        width = c.max() - c.min() if spread == "range" else c.std()
        if width <= 0:
            out[i] = actions[i, ok].mean(axis=0)
            continue
        w = np.exp(-(c - c.min()) / (temperature * width))
        out[i] = (w[:, None] * actions[i, ok]).sum(axis=0) / w.sum()
    return out


def law_alone(loop: ClosedLoop, policy: FeedbackPolicy, states: np.ndarray, n_fragments: int):
    """The law alone from ``states``: fragments survived per run."""
    ep = loop.simulate(states, n_fragments, M=[m[None] for m in policy.M], a_hat=policy.a_hat[None])
    return ep.survival_steps() / loop.ref.F


class GuidedLaw:
    """Guided learning in ask/tell form: :meth:`step` runs one round; state is checkpointable."""

    def __init__(self, loop: ClosedLoop, start_state: np.ndarray, cfg: GuidedLawConfig):
        if loop.structure.n_phases != loop.ref.K:
            raise ValueError("the guided law has one phase per reference fragment")
        self.loop = loop
        self.start_state = np.asarray(start_state, float)
        self.cfg = cfg
        self.data_x: list[np.ndarray] = []
        self.data_y: list[np.ndarray] = []
        self.data_k: list[np.ndarray] = []
        self.history: list[dict] = []
        self.core_seconds = 0.0
        self.sim_steps = 0
        rng = np.random.default_rng([cfg.seed, 7])
        self.eval_states = perturb_states(loop.model, self.start_state, cfg.eval_starts, rng)
        self.policy = FeedbackPolicy.zero(loop.structure)

    @property
    def round(self) -> int:
        return len(self.data_k)

    @property
    def done(self) -> bool:
        return self.round >= self.cfg.rounds

    def refit(self) -> FeedbackPolicy:
        if not self.data_k:
            return FeedbackPolicy.zero(self.loop.structure)
        K = self.loop.ref.K
        if self.symmetric:  # one fit per pair (k, k + K/2), labels pooled
            h = K // 2
            ks = [np.asarray(k) % h for k in self.data_k]
            Ms, As = _fit(self.data_x, self.data_y, ks, h, self.cfg.ridge)
            Ms, As = Ms + Ms, As + As
        else:
            Ms, As = _fit(self.data_x, self.data_y, self.data_k, K, self.cfg.ridge)
        return FeedbackPolicy(self.loop.structure, tuple(Ms), np.array(As))

    @property
    def symmetric(self) -> bool:
        """The two half cycles share their laws (a symmetric reference)."""
        return self.loop.ref.symmetric

    def _settings(self) -> dict:
        """What the labels depend on: the label settings and the reference's symmetry."""
        return {**self.cfg.label_settings(), "symmetric": self.symmetric}

    def step(self, tick=None) -> dict:
        """One round: label the teacher's fragments around the current law, then refit."""
        t0 = time.process_time()
        steps0 = self.loop.steps_simulated
        cfg, loop = self.cfg, self.loop
        ref, s = loop.ref, loop.structure
        r = self.round
        law = self.policy
        M, A = [m[None] for m in law.M], law.a_hat[None]
        state = perturb_states(
            loop.model, self.start_state, cfg.starts, np.random.default_rng([cfg.seed, 1, r])
        )
        rng = np.random.default_rng([cfg.seed, 2, r])
        alive = np.ones(cfg.starts, bool)
        xs, ys, ks = [], [], []
        N = cfg.samples
        for g in range(cfg.fragments):
            ids = np.flatnonzero(alive)
            noise = rng.standard_normal((cfg.starts, N, s.m))
            if len(ids) == 0:
                break
            k = g % ref.K if ref.cyclic else min(g, ref.K - 1)
            x = deviations(loop, state[ids], k)
            base = np.clip(x @ law.M[k].T + law.a_hat[k], -s.action_limit, s.action_limit)
            cand = np.clip(
                base[:, None, :] + cfg.sigma * noise[ids], -s.action_limit, s.action_limit
            )
            cand[:, 0] = base
            L = cfg.lookahead if ref.cyclic else max(0, min(cfg.lookahead, ref.K - 1 - k))
            e = loop.simulate(
                np.repeat(state[ids], N, axis=0),
                1 + L,
                M=M,
                a_hat=A,
                start_fragment=g,
                first_action=cand.reshape(-1, s.m),
            )
            fell = (e.fall_step >= 0).reshape(len(ids), N)
            cost = (e.deviation + cfg.fall_cost * (e.fall_step >= 0)).reshape(len(ids), N)
            y = soft_min_labels(cand, cost, fell, cfg.temperature, cfg.spread)
            xs.append(x)
            ys.append(y)
            ks.append(np.full(len(ids), k))
            e1 = loop.simulate(state[ids], 1, M=M, a_hat=A, start_fragment=g, first_action=y)
            dead = e1.fall_step >= 0
            alive[ids[dead]] = False
            state[ids] = e1.end_state
            if tick is not None:
                tick()
        self.data_x.append(np.concatenate(xs).astype(np.float32))
        self.data_y.append(np.concatenate(ys).astype(np.float32))
        self.data_k.append(np.concatenate(ks).astype(np.int16))
        self.policy = self.refit()
        frags = law_alone(loop, self.policy, self.eval_states, cfg.eval_cycles * ref.K)
        self.core_seconds += time.process_time() - t0
        self.sim_steps += int(loop.steps_simulated - steps0)
        rec = {
            "round": r,
            "labels": int(sum(len(k) for k in self.data_k)),
            "teacher_survived": float(alive.mean()),
            "law_alone_median_cycles": float(np.median(frags) / ref.K),
            "core_seconds": self.core_seconds,
        }
        self.history.append(rec)
        return rec

    # ---- checkpoint ---------------------------------------------------------
    def save(self, path) -> None:
        meta = {
            "version": CHECKPOINT_VERSION,
            "settings": self._settings(),
            "history": self.history,
            "core_seconds": self.core_seconds,
            "sim_steps": self.sim_steps,
        }
        tmp = str(path) + ".tmp.npz"
        np.savez_compressed(
            tmp,
            x=np.concatenate(self.data_x),
            y=np.concatenate(self.data_y),
            k=np.concatenate(self.data_k),
            block=np.concatenate([np.full(len(b), i, np.int16) for i, b in enumerate(self.data_k)]),
            meta=np.array(json.dumps(meta)),
        )
        os.replace(tmp, path)  # a kill mid-write leaves the last checkpoint whole

    def load(self, path) -> bool:
        """Resume the rounds of a checkpoint made with the same label settings."""
        if path is None or not Path(path).is_file():
            return False
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("version") != CHECKPOINT_VERSION:
                return False
            settings = dict(meta.get("settings") or {})
            settings.setdefault("symmetric", False)  # checkpoints from before the symmetric law
            if settings != self._settings():
                return False
            block = z["block"]
            nb = int(block.max()) + 1 if len(block) else 0
            nb = min(nb, self.cfg.rounds)
            self.data_x = [np.array(z["x"][block == i]) for i in range(nb)]
            self.data_y = [np.array(z["y"][block == i]) for i in range(nb)]
            self.data_k = [np.array(z["k"][block == i]) for i in range(nb)]
        self.history = meta["history"][:nb]
        self.core_seconds = float(meta["core_seconds"])
        self.sim_steps = int(meta["sim_steps"])
        self.policy = self.refit()
        return True
