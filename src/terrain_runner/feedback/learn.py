"""CMA-ES for the feedback matrices, staged, resumable (§3; ALGORITHMS.md §2).

What the prototype taught is built in:

- every candidate is scored on several rollouts from noisy start states (the
  same noise for the whole generation, so candidates are ranked on equal
  terms), never on the clean start alone;
- the goal grows in stages (N_d = 2, 5, 10, 20 cycles); a stage is passed when
  the generation's best candidate survives it on average;
- the full m × n matrix is learned first (it gains faster from zero), then it
  is factored to rank r by truncated SVD and the factors are refined, so the
  stored policy is the paper's reduced-order M_ap · M_sp.

:class:`FeedbackLearner` is ask/tell and checkpoints to ``feedback_checkpoint.npz``
after every generation: the CMA mean, step size and covariance, the stage,
the best solution and the history. A resumed run restarts CMA's evolution
paths from zero, which costs a generation or two of adaptation, nothing more.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import cma
import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, perturb_states
from terrain_runner.feedback.objective import RunWeights
from terrain_runner.feedback.policy import FeedbackPolicy

CHECKPOINT = "feedback_checkpoint.npz"
CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class LearnConfig:
    """CMA-ES settings of ``terrain-runner feedback``.

    Attributes:
      stages: N_d, cycles to survive, per stage of increasing difficulty.
      stage_noise: start-noise multiplier per stage (a curriculum: find a
        stable cycle from small errors first); empty is 1 for every stage.
      full_generations: generations on the full matrix before factoring.
      refine_generations: generations on the rank-r factors after.
      popsize: CMA population.
      trials: noisy rollouts per candidate per generation.
      sigma0: initial CMA step (gain per unit of scaled deviation, rad).
      joint_sigma, root_vel_sigma: start-state noise (rad, m/s).
      push_force: training pushes (N, 0.1 s, random direction and phase) in
        ``push_fraction`` of the trials, once the last stage is reached.
      affine: also learn the affine term â of every phase (Eq. 3), which lets
        the policy re-centre a reference cycle that does not quite close.
      resample_every: generations that share one set of noisy starts (a
        fixed set ranks candidates with less noise; fresh sets keep the
        policy from fitting them).
      seed: seeds CMA and the noise generator.
      weights: Eq. 8 weights.
    """

    stages: tuple[int, ...] = (2, 5, 10, 20)
    stage_noise: tuple[float, ...] = ()
    full_generations: int = 60
    refine_generations: int = 30
    popsize: int = 16
    trials: int = 6
    sigma0: float = 0.1
    joint_sigma: float = 0.05
    root_vel_sigma: float = 0.2
    push_force: float = 0.0
    push_fraction: float = 0.5
    affine: bool = True
    resample_every: int = 1
    seed: int = 0
    weights: RunWeights = field(default_factory=RunWeights)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["stages"] = list(self.stages)
        d["stage_noise"] = list(self.stage_noise)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> LearnConfig:
        d = dict(d)
        if "stages" in d:
            d["stages"] = tuple(int(x) for x in d["stages"])
        if "stage_noise" in d:
            d["stage_noise"] = tuple(float(x) for x in d["stage_noise"])
        if "weights" in d and isinstance(d["weights"], dict):
            d["weights"] = RunWeights(**d["weights"])
        return cls(**d)

    def __post_init__(self) -> None:
        if self.stage_noise and len(self.stage_noise) != len(self.stages):
            raise ValueError(
                f"stage_noise has {len(self.stage_noise)} entries for {len(self.stages)} stages"
            )
        if self.popsize < 2 or self.trials < 1 or self.resample_every < 1:
            raise ValueError("popsize must be >= 2, trials and resample_every >= 1")

    @property
    def total_generations(self) -> int:
        return self.full_generations + self.refine_generations


class FeedbackLearner:
    """Staged CMA-ES over a policy's parameters, with ask/tell and checkpoints."""

    def __init__(
        self,
        loop: ClosedLoop,
        start_state: np.ndarray,
        objective,
        config: LearnConfig,
        *,
        init: FeedbackPolicy,
        out_dir: str | Path | None = None,
    ):
        self.loop = loop
        self.start_state = np.asarray(start_state, float)
        self.objective = objective  # (episode, goal) -> (cost, progress)
        self.cfg = config
        self.policy = init
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.generation = 0
        self.stage = 0
        self.history: list[dict] = []
        self.best_x: np.ndarray | None = None
        self.best_f = np.inf
        self.core_seconds = 0.0
        self.wall_seconds = 0.0
        self._es: cma.CMAEvolutionStrategy | None = None

    # ---- state ------------------------------------------------------------
    @property
    def factored(self) -> bool:
        return self.generation >= self.cfg.full_generations

    @property
    def done(self) -> bool:
        return self.generation >= self.cfg.total_generations

    def params_of(self, policy: FeedbackPolicy, factored: bool) -> np.ndarray:
        x = policy.to_params(factored)
        return np.concatenate([x, policy.a_hat.ravel()]) if self.cfg.affine else x

    def policy_of(self, x: np.ndarray, factored: bool) -> FeedbackPolicy:
        n = self.policy.n_params(factored)
        p = self.policy.with_params(x[:n], factored)
        if self.cfg.affine:
            p = dataclasses.replace(p, a_hat=np.asarray(x[n:]).reshape(p.a_hat.shape))
        return p

    def _new_es(self, x0: np.ndarray, sigma: float) -> cma.CMAEvolutionStrategy:
        opts = {
            "seed": self.cfg.seed + 1 + self.generation,
            "verb_log": 0,
            "verbose": -9,
            "popsize": self.cfg.popsize,
        }
        return cma.CMAEvolutionStrategy(x0, sigma, opts)

    def _ensure_es(self) -> cma.CMAEvolutionStrategy:
        if self._es is None:
            x0 = self.params_of(self.policy, self.factored)
            if self.factored and not np.any(x0):
                x0 = x0 + 1e-3  # the factors of zero are a saddle: start off it
            self._es = self._new_es(x0, self.cfg.sigma0)
        return self._es

    # ---- one generation -----------------------------------------------------
    def step(self) -> dict:
        """Ask, evaluate on noisy rollouts, tell; returns the generation's record."""
        t_core, t_wall = time.process_time(), time.perf_counter()
        es = self._ensure_es()
        X = np.array(es.ask())
        f, info = self.evaluate(X)
        es.tell(list(X), list(f))
        i = int(np.argmin(f))
        n_d = self.cfg.stages[self.stage]
        rec = {
            "generation": self.generation,
            "stage_cycles": n_d,
            "factored": self.factored,
            "best_f": float(f[i]),
            "median_f": float(np.median(f)),
            "best_cycles_mean": float(info["progress"][i].mean()),
            "best_cycles_min": float(info["progress"][i].min()),
            "sigma": float(es.sigma),
        }
        # the best of this generation becomes the policy (on this stage's measure)
        if f[i] < self.best_f or self.best_x is None:
            self.best_f = float(f[i])
            self.best_x = X[i].copy()
        self.policy = self.policy_of(X[i], self.factored)
        if info["progress"][i].mean() >= n_d * 0.999 and self.stage < len(self.cfg.stages) - 1:
            self.stage += 1
            self.best_f = np.inf  # costs of different stages do not compare
        self.generation += 1
        if self.generation == self.cfg.full_generations:
            # factor the full matrix: a new, smaller search around its SVD
            self._es = None
            self.best_f = np.inf
        self.core_seconds += time.process_time() - t_core
        self.wall_seconds += time.perf_counter() - t_wall
        rec["core_seconds"] = self.core_seconds
        self.history.append(rec)
        if self.out_dir is not None:
            self.save_checkpoint()
        return rec

    def noise(self, generation: int) -> tuple[np.ndarray, object]:
        """The generation's shared start states and pushes."""
        rng = np.random.default_rng([self.cfg.seed, generation // self.cfg.resample_every])
        scale = self.cfg.stage_noise[self.stage] if self.cfg.stage_noise else 1.0
        starts = perturb_states(
            self.loop.model,
            self.start_state,
            self.cfg.trials,
            rng,
            joint_sigma=self.cfg.joint_sigma * scale,
            root_vel_sigma=self.cfg.root_vel_sigma * scale,
        )
        push = None
        if self.cfg.push_force > 0 and self.stage == len(self.cfg.stages) - 1:
            from terrain_runner.feedback.closedloop import Push

            n = self.cfg.trials
            on = rng.random(n) < self.cfg.push_fraction
            ang = rng.uniform(0, 2 * np.pi, n)
            force = self.cfg.push_force * on[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
            steps = self.loop.ref.K * self.loop.ref.F
            push = Push(start=rng.integers(steps // 2, 2 * steps, n), force=force)
        return starts, push

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, dict]:
        """Eq. 8 of each candidate row of ``X``, averaged over the shared noisy trials."""
        n_d = self.cfg.stages[self.stage]
        starts, push = self.noise(self.generation)
        T = len(starts)
        P = len(X)
        pols = [self.policy_of(x, self.factored) for x in X]
        s = self.loop.structure
        M = [np.repeat(np.stack([p.M[k] for p in pols]), T, axis=0) for k in range(s.n_phases)]
        a_hat = np.repeat(np.stack([p.a_hat for p in pols]), T, axis=0)
        st = np.tile(starts, (P, 1))
        if push is not None:
            from terrain_runner.feedback.closedloop import Push

            push = Push(np.tile(push.start, P), np.tile(push.force, (P, 1)), push.steps)
        G = self.objective.n_fragments(n_d)
        ep = self.loop.simulate(
            st,
            G,
            M=M,
            a_hat=a_hat,
            push=push,
            record_steps=getattr(self.objective, "needs_steps", False),
        )
        cost, progress = self.objective(ep, n_d)
        cost = cost.reshape(P, T).mean(axis=1)
        return cost, {"progress": np.asarray(progress).reshape(P, T)}

    def mean_policy(self) -> FeedbackPolicy | None:
        """The policy at CMA's current mean (None before the first generation)."""
        if self._es is None:
            return None
        return self.policy_of(np.asarray(self._es.mean), self.factored)

    def validate(self, candidates: dict[str, FeedbackPolicy], n: int = 32) -> tuple[str, dict]:
        """Score policies on one fresh set of ``n`` noisy starts at the last stage (and its noise).

        Returns the name of the best (most successes, then lowest cost) and every
        candidate's mean progress and cost. The set is drawn from a seed of its
        own, never used in training, so the choice does not favour the
        candidate that fitted the training draws.
        """
        rng = np.random.default_rng([self.cfg.seed, 10**6])
        scale = self.cfg.stage_noise[-1] if self.cfg.stage_noise else 1.0
        starts = perturb_states(
            self.loop.model,
            self.start_state,
            n,
            rng,
            joint_sigma=self.cfg.joint_sigma * scale,
            root_vel_sigma=self.cfg.root_vel_sigma * scale,
        )
        goal = self.cfg.stages[-1]
        G = self.objective.n_fragments(goal)
        scores = {}
        for name, p in candidates.items():
            ep = self.loop.simulate(
                starts,
                G,
                M=[Mk[None] for Mk in p.M],
                a_hat=p.a_hat[None],
                record_steps=getattr(self.objective, "needs_steps", False),
            )
            cost, progress = self.objective(ep, goal)
            scores[name] = {"progress": float(np.mean(progress)), "cost": float(np.mean(cost))}
        best = max(scores, key=lambda k: (scores[k]["progress"], -scores[k]["cost"]))
        return best, scores

    # ---- checkpoint ----------------------------------------------------------
    def save_checkpoint(self) -> None:
        es = self._es
        arrays = {
            "version": np.array(CHECKPOINT_VERSION),
            "generation": np.array(self.generation),
            "stage": np.array(self.stage),
            "best_f": np.array(self.best_f),
            "core_seconds": np.array(self.core_seconds),
            "wall_seconds": np.array(self.wall_seconds),
            "policy_params": self.policy.to_params(False),
            "policy_a_hat": self.policy.a_hat,
            "history": np.array(json.dumps(self.history)),
            "config": np.array(json.dumps(self.cfg.to_dict())),
        }
        if es is not None:
            arrays.update(
                es_mean=np.asarray(es.mean), es_sigma=np.array(es.sigma), es_C=np.asarray(es.sm.C)
            )
        if self.best_x is not None:
            arrays["best_x"] = self.best_x
        tmp = self.out_dir / (CHECKPOINT + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(self.out_dir / CHECKPOINT)

    def load_checkpoint(self) -> bool:
        """Resume from the output folder's checkpoint; False if there is none or it differs."""
        path = self.out_dir / CHECKPOINT
        if not path.is_file():
            return False
        with np.load(path, allow_pickle=False) as z:
            if int(z["version"]) != CHECKPOINT_VERSION:
                return False
            stored = LearnConfig.from_dict(json.loads(str(z["config"])))
            if stored.to_dict() != self.cfg.to_dict():
                return False
            self.generation = int(z["generation"])
            self.stage = int(z["stage"])
            self.best_f = float(z["best_f"])
            self.core_seconds = float(z["core_seconds"])
            self.wall_seconds = float(z["wall_seconds"])
            self.policy = dataclasses.replace(
                self.policy.with_params(z["policy_params"], False),
                a_hat=np.array(z["policy_a_hat"]),
            )
            self.history = json.loads(str(z["history"]))
            self.best_x = np.array(z["best_x"]) if "best_x" in z else None
            if "es_mean" in z:
                es = self._new_es(np.array(z["es_mean"]), float(z["es_sigma"]))
                es.sm.C = np.array(z["es_C"])
                es.sm._decompose_C()
                self._es = es
        return True
