"""Improved SAMCON: open-loop PD targets that reproduce a clip in physics (§3).

Liu et al. 2010, with the 2015 improvements (``../shared/design/ALGORITHMS.md``
§1). The clip is cut into fragments of 0.1 s. The PD target of fragment ``k``
is the clip's (velocity-led) pose plus an offset ``Δa_k``, interpolated
linearly across the fragment from ``Δa_{k-1}``. For each fragment:

1. every saved state (the ``n_s`` best at the end of fragment ``k-1``) gets
   ``N / n_s`` samples of ``Δa_k`` drawn around the current mean;
2. all samples are simulated at once in the batched simulator;
3. each is scored against the clip (:mod:`terrain_runner.tracking.cost`);
4. the ``n_s`` best survive, no parent keeping more than its share of children
   (so that many lineages live on), each with a pointer to its parent.

A pass ends with the best final sample, traced back to one control sequence.
Later passes re-centre every fragment's distribution on the best sequence so
far, with a shrinking spread, and keep that sequence alive as a protected
sample, so a pass is never worse than the one before it.

:class:`Samcon` works fragment by fragment and checkpoints after each one to
its output folder; a killed run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.errors import TerrainRunnerError
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout, RolloutResult
from terrain_runner.sim.simulation import make_state
from terrain_runner.tracking.cost import CostWeights, sample_cost
from terrain_runner.tracking.reference import TrackingReference

CHECKPOINT_VERSION = 1

#: Joints whose targets SAMCON perturbs by default (the balance-critical ones).
DEFAULT_SAMPLED_JOINTS = (
    "chest",
    "right_hip",
    "left_hip",
    "right_knee",
    "left_knee",
    "right_ankle",
    "left_ankle",
    "right_shoulder",
    "left_shoulder",
)


@dataclass(frozen=True)
class SamconConfig:
    """SAMCON settings (``ALGORITHMS.md`` §1 gives the usual ranges).

    Attributes:
      n_samples: N, samples per fragment.
      n_saved: n_s, saved states kept per fragment.
      n_passes: whole reconstructions; pass p > 0 re-centres on the best so far.
      sigma: half-width (uniform) or std (gaussian) of ``Δa`` in the first pass (rad).
      sigma_scale: per-joint multipliers of ``sigma`` (e.g. hips wider).
      sigma_decay: spread multiplier per later pass.
      sigma_min: floor of the spread (rad).
      sampling: "uniform" or "gaussian".
      diversity: a parent keeps at most ``diversity * n_s / n_parents`` children.
      select_by: in passes after the first, rank samples by their lineage's
        summed cost ("cumulative": a beam search around the best path, which
        can then beat the protected best path on its own measure) or by this
        fragment's cost alone ("fragment", the original greedy SAMCON). The
        first pass is always greedy: ranking whole paths from zero keeps
        lineages that start well and then fall.
      recenter: what later passes sample around: "elite" (per fragment, the
        rank-weighted mean and spread of the offsets of the final saved
        lineages, as in the 2015 improvements: averaging cancels the random
        part of the offsets and keeps their systematic part) or "best" (the
        best path, with the first pass's spread times sigma_decay**p), or
        "restart" (every pass starts afresh with its own random draws, and the
        best pass is kept: restarts beat local refinement when the greedy
        search, not the spread, limits the result).
      lookahead: extra fragments each sample is simulated for (continuing with
        the mean offsets) before it is ranked, so that selection sees where a
        sample leads and not only where it is: the cure ALGORITHMS.md suggests
        for greedy 0.1 s selection. Costs ``1 + lookahead`` times the simulation.
      cycle_fragments: fragments per cycle of a cyclic clip (0: not cyclic).
      closure_weight: weight of the closure term: at the end of every cycle,
        a sample pays for how far its state (CoM velocity and root tilt in
        the facing frame, joint angles) is from its lineage's state at the
        start of that cycle, so that a cycle that returns to its own start
        wins (a repeatable reference, §3).
      touch_penalty: cost per fragment for touching a vault box with a body
        not in ``touch_allowed`` (scaled by the fraction of the fragment's
        steps it touches): the clearance term of Eq. 11, read from the scene's
        ``touch_*`` contact sensors.
      touch_allowed: bodies that may touch a vault box (the supporting hand).
      robust_copies: for robustness, each sample is also simulated from this
        many perturbed copies of its start state (joint angles
        ``robust_joint_sigma`` rad per axis, root velocity ``robust_vel_sigma``
        m/s), with the same controls, and ranked by its own cost plus
        ``robust_weight`` times theirs (a fallen copy costs ``robust_fall_cost``).
        It favours controls whose outcome does not hinge on the exact state:
        a reference that feedback can hold. Costs ``1 + robust_copies`` times
        the simulation; 0 is plain SAMCON.
      sampled_joints: joints whose targets are perturbed.
      eval_fractions: points in a fragment (fractions of it) where the cost is taken.
      fall_height: root height (m) below which a sample has fallen.
      fragment_duration: seconds per fragment.
      seed: seed of the sampler's ``numpy.random.Generator``.
      nthread: simulation threads (None: all cores).
      weights: cost weights.
    """

    n_samples: int = 1000
    n_saved: int = 100
    n_passes: int = 4
    sigma: float = 0.4
    sigma_scale: dict[str, float] = field(default_factory=dict)
    sigma_decay: float = 0.6
    sigma_min: float = 0.02
    sampling: str = "uniform"
    diversity: float = 5.0
    select_by: str = "cumulative"
    recenter: str = "elite"
    lookahead: int = 1
    cycle_fragments: int = 0
    closure_weight: float = 0.0
    touch_penalty: float = 0.0
    touch_allowed: tuple[str, ...] = ("right_hand", "left_hand")
    robust_copies: int = 0
    robust_weight: float = 1.0
    robust_joint_sigma: float = 0.02
    robust_vel_sigma: float = 0.1
    robust_fall_cost: float = 100.0
    sampled_joints: tuple[str, ...] = DEFAULT_SAMPLED_JOINTS
    eval_fractions: tuple[float, ...] = (1.0,)
    fall_height: float = 0.35
    fragment_duration: float = 0.1
    seed: int = 0
    nthread: int | None = None
    weights: CostWeights = field(default_factory=CostWeights)

    def __post_init__(self) -> None:
        if self.n_samples < 1 or self.n_saved < 1 or self.n_saved > self.n_samples:
            raise ValueError("need 1 <= n_saved <= n_samples")
        if self.n_passes < 1:
            raise ValueError("n_passes must be >= 1")
        if self.cycle_fragments < 0 or self.closure_weight < 0:
            raise ValueError("cycle_fragments and closure_weight must be >= 0")
        if self.lookahead < 0:
            raise ValueError("lookahead must be >= 0")
        if self.recenter not in ("elite", "best", "restart"):
            raise ValueError(
                f"recenter must be 'elite', 'best' or 'restart', got {self.recenter!r}"
            )
        if self.select_by not in ("cumulative", "fragment"):
            raise ValueError(
                f"select_by must be 'cumulative' or 'fragment', got {self.select_by!r}"
            )
        if self.sampling not in ("uniform", "gaussian"):
            raise ValueError(f"sampling must be 'uniform' or 'gaussian', got {self.sampling!r}")
        bad = set(self.sampled_joints) - set(skeleton.JOINT_NAMES)
        bad |= set(self.sigma_scale) - set(skeleton.JOINT_NAMES)
        if bad:
            raise ValueError(f"unknown joints {sorted(bad)}")
        if not all(0 < f <= 1 for f in self.eval_fractions):
            raise ValueError("eval_fractions must lie in (0, 1]")
        if self.sigma <= 0 or not 0 < self.sigma_decay <= 1:
            raise ValueError("sigma must be > 0 and sigma_decay in (0, 1]")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["sampled_joints"] = list(self.sampled_joints)
        d["eval_fractions"] = list(self.eval_fractions)
        d["touch_allowed"] = list(self.touch_allowed)
        return d

    @staticmethod
    def from_dict(d: dict) -> SamconConfig:
        d = dict(d)
        if "weights" in d and isinstance(d["weights"], dict):
            d["weights"] = CostWeights(**d["weights"])
        for k in ("sampled_joints", "eval_fractions", "touch_allowed"):
            if k in d:
                d[k] = tuple(d[k])
        names = {f.name for f in dataclasses.fields(SamconConfig)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown SAMCON settings {sorted(unknown)}")
        return SamconConfig(**d)

    def fingerprint(self) -> str:
        """Hash of everything that changes results (not nthread)."""
        d = self.to_dict()
        d.pop("nthread")
        if not self.robust_copies:  # plain SAMCON: the same hash as before the option
            for k in [k for k in d if k.startswith("robust_")]:
                d.pop(k)
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _sigma_vector(cfg: SamconConfig) -> np.ndarray:
    """Per-ctrl spread of the first pass: 0 for joints that are not sampled."""
    s = np.zeros(skeleton.NU)
    for j in skeleton.JOINTS:
        if j.name in cfg.sampled_joints:
            s[j.ctrl_adr : j.ctrl_adr + j.nv] = cfg.sigma * cfg.sigma_scale.get(j.name, 1.0)
    return s


@dataclass
class PassResult:
    """The best control sequence of one pass."""

    deltas: np.ndarray  # (K, nu) offsets Δa_k
    cost: float  # summed fragment cost of the best lineage
    fragment_cost: np.ndarray  # (K,)


@dataclass
class PassState:
    """Everything a pass under way needs to continue (checkpointed per fragment)."""

    k: int  # fragments done in this pass
    states: np.ndarray  # (m, nstate) saved states at the end of fragment k-1
    last: np.ndarray  # (m, nu) their Δa_{k-1}
    cum: np.ndarray  # (m,) summed cost of their lineages
    parents: list[np.ndarray]  # per fragment, (n_s,) parent index into the previous saved set
    deltas: list[np.ndarray]  # per fragment, (n_s, nu) offsets of the saved samples
    frag_best: list[float]  # per fragment, the best saved cost
    prot_state: np.ndarray  # (nstate,) state of the protected path
    prot_cum: float
    prot_costs: list[float]
    anchor: np.ndarray | None = None  # (m, D) closure features at each lineage's cycle start

    def header(self) -> dict:
        return {
            "k": self.k,
            "frag_best": self.frag_best,
            "prot_cum": self.prot_cum,
            "prot_costs": self.prot_costs,
        }

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            "cur_states": self.states,
            "cur_last": self.last,
            "cur_cum": self.cum,
            "cur_prot_state": self.prot_state,
        }
        if self.anchor is not None:
            out["cur_anchor"] = self.anchor
        for k, (pa, de) in enumerate(zip(self.parents, self.deltas, strict=True)):
            out[f"cur_parents_{k}"] = pa
            out[f"cur_deltas_{k}"] = de
        return out

    @staticmethod
    def load(header: dict, z) -> PassState:
        k = header["k"]
        return PassState(
            k=k,
            states=np.array(z["cur_states"]),
            last=np.array(z["cur_last"]),
            cum=np.array(z["cur_cum"]),
            parents=[np.array(z[f"cur_parents_{i}"]) for i in range(k)],
            deltas=[np.array(z[f"cur_deltas_{i}"]) for i in range(k)],
            frag_best=list(header["frag_best"]),
            prot_state=np.array(z["cur_prot_state"]),
            prot_cum=float(header["prot_cum"]),
            prot_costs=list(header["prot_costs"]),
            anchor=np.array(z["cur_anchor"]) if "cur_anchor" in z.files else None,
        )


class TrackingFailed(TerrainRunnerError):
    """Every sample of a fragment fell: the clip cannot be tracked with these settings."""


class Samcon:
    """SAMCON on one reference, resumable.

    Args:
      model: the scene (character and course).
      ref: the reference to track.
      cfg: settings.
      start_state: full-physics start state (default: the clip's first frame).
      out_dir: checkpoint folder (None: no checkpoints).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        ref: TrackingReference,
        cfg: SamconConfig,
        *,
        start_state: np.ndarray | None = None,
        out_dir: str | os.PathLike | None = None,
    ):
        self.model = model
        self.ref = ref
        self.cfg = cfg
        self.K = ref.n_fragments
        self.F = ref.fragment_steps
        self.start_state = (
            make_state(model, ref.qpos[0], ref.qvel[0])
            if start_state is None
            else np.asarray(start_state)
        )
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.rollout = BatchRollout(model, nthread=cfg.nthread)
        self.rng = np.random.default_rng(cfg.seed)
        self._contact = contact_sensor_slice(model)
        # sensordata columns of forbidden obstacle touches (see touch_penalty)
        self._forbidden = np.array(
            [
                model.sensor_adr[i]
                for i in range(model.nsensor)
                if model.sensor(i).name.startswith("touch_")
                and model.sensor(i).name.split("_", 2)[2] not in cfg.touch_allowed
            ],
            dtype=int,
        )
        # progress of the search
        self.pass_index = 0
        self.best: PassResult | None = None
        self.history: list[dict] = []  # one row per finished pass
        self.current: PassState | None = None  # the pass under way
        self.elite: tuple[np.ndarray, np.ndarray] | None = (
            None  # (K, nu) mean, std of the last pass
        )
        # accounting
        self.core_seconds = 0.0
        self.wall_seconds = 0.0
        self.sim_steps = 0
        self.sim_wall_seconds = 0.0

    # -- sampling -------------------------------------------------------------
    def _closure_features(
        self, qpos: np.ndarray, qvel: np.ndarray, com_vel: np.ndarray
    ) -> np.ndarray:
        """``(n, 3 + 3 + nu)``: CoM velocity and root tilt (facing frame), joint angles."""
        from terrain_runner.motion import quat
        from terrain_runner.sim.features import to_facing
        from terrain_runner.sim.simulation import pd_targets

        h = quat.yaw(qpos[:, 3:7])
        tilt = quat.to_rotvec(quat.mul(quat.inv(quat.yaw_quat(h)), qpos[:, 3:7]))
        return np.concatenate([to_facing(h, com_vel), tilt, pd_targets(qpos)], axis=1)

    def _closure_features_of_state(self, state: np.ndarray) -> np.ndarray:
        d = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, d)
        return self._closure_features(
            d.qpos[None], d.qvel[None], np.array(d.sensor("com_vel").data)[None]
        )[0]

    @staticmethod
    def _closure_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """CoM-velocity gap (m/s) + root-tilt gap (rad) + mean joint gap (rad)."""
        return (
            np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
            + np.linalg.norm(a[:, 3:6] - b[:, 3:6], axis=1)
            + np.abs(a[:, 6:] - b[:, 6:]).mean(axis=1)
        )

    def _distribution(self, k: int, p: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean and spread of fragment k's offsets in pass p."""
        if self.best is None or self.cfg.recenter == "restart":
            return np.zeros(skeleton.NU), self._spread(0)
        if self.cfg.recenter == "elite" and self.elite is not None:
            mean, std = self.elite[0][k], self.elite[1][k]
            floor = np.where(_sigma_vector(self.cfg) > 0, self.cfg.sigma_min, 0.0)
            return mean, np.maximum(
                std * (3.0**0.5 if self.cfg.sampling == "uniform" else 1.0), floor
            )
        return self.best.deltas[k], self._spread(p)

    def _spread(self, p: int) -> np.ndarray:
        s = _sigma_vector(self.cfg) * self.cfg.sigma_decay**p
        return np.where(s > 0, np.maximum(s, self.cfg.sigma_min), 0.0)

    def _draw(self, n: int, mean: np.ndarray, spread: np.ndarray) -> np.ndarray:
        if self.cfg.sampling == "uniform":
            noise = self.rng.uniform(-1.0, 1.0, (n, skeleton.NU))
        else:
            noise = self.rng.standard_normal((n, skeleton.NU))
        return mean + noise * spread

    def _controls(self, k: int, prev: np.ndarray, new: np.ndarray) -> np.ndarray:
        """``(n, F, nu)`` PD targets of fragment k: base + offset lerped prev -> new."""
        s = (np.arange(1, self.F + 1) / self.F)[None, :, None]
        base = self.ref.ctrl[self.ref.fragment_slice(k)][None]
        return base + prev[:, None, :] * (1 - s) + new[:, None, :] * s

    def _score(self, k: int, res: RolloutResult, offset: int) -> np.ndarray:
        """Cost at fragment k's evaluation points, for records starting ``offset`` steps
        before fragment k; inf for blown-up samples."""
        F = self.F
        total = np.zeros(len(res.failed))
        for frac in self.cfg.eval_fractions:
            # sensordata[i] and sites[i] describe the state before step i's
            # integration, i.e. qpos[i - 1]: compare all at step index i.
            i = offset + max(1, int(round(frac * F)) - 1)
            terms = sample_cost(
                self.cfg.weights,
                self.ref,
                k * F + i - offset,
                qpos=res.qpos[:, i - 1],
                qvel=res.qvel[:, i - 1],
                com=res.sensordata[:, i, 0:3],
                com_vel=res.sensordata[:, i, 3:6],
                sites=res.sites[:, i],
            )
            total += terms.total
        total[res.failed | ~np.isfinite(total)] = np.inf
        return total

    def _select(self, cost: np.ndarray, parent: np.ndarray, n_parents: int) -> np.ndarray:
        """Indices of the n_s best samples, at most a fair share per parent."""
        order = np.argsort(cost, kind="stable")
        order = order[np.isfinite(cost[order])]
        cap = max(1, int(np.ceil(self.cfg.diversity * self.cfg.n_saved / max(1, n_parents))))
        taken = np.zeros(n_parents, int)
        keep = []
        for i in order:
            if taken[parent[i]] < cap:
                keep.append(i)
                taken[parent[i]] += 1
                if len(keep) == self.cfg.n_saved:
                    break
        if len(keep) < self.cfg.n_saved:  # fill from the rest, best first
            rest = [i for i in order if i not in set(keep)]
            keep += rest[: self.cfg.n_saved - len(keep)]
        return np.array(keep, int)

    # -- one pass -------------------------------------------------------------
    def _new_pass(self) -> PassState:
        return PassState(
            k=0,
            states=self.start_state[None].copy(),
            last=np.zeros((1, skeleton.NU)),
            cum=np.zeros(1),
            parents=[],
            deltas=[],
            frag_best=[],
            prot_state=self.start_state.copy(),
            anchor=self._closure_features_of_state(self.start_state)[None],
            prot_cum=0.0,
            prot_costs=[],
        )

    def step_fragment(self) -> float:
        """Sample, simulate and select one fragment of the current pass.

        Returns the lowest sample cost of the fragment.
        """
        cfg = self.cfg
        if self.current is None:
            self.current = self._new_pass()
        ps = self.current
        k, p = ps.k, self.pass_index
        t0w, t0c = time.perf_counter(), time.process_time()
        mean_k, spread = self._distribution(k, p)
        restart = cfg.recenter == "restart"
        prot = None if self.best is None or restart else self.best.deltas

        # 1. samples: every saved state gets N / n_s offsets around the mean
        m = len(ps.states)
        n = cfg.n_samples
        parent = np.arange(n) % m
        delta = self._draw(n, mean_k, spread)
        delta[:m] = mean_k  # each saved state also tries the mean itself
        start = ps.states[parent]
        prev = ps.last[parent]
        if prot is not None:  # the protected sample: the best path so far
            start = np.concatenate([start, ps.prot_state[None]])
            prev = np.concatenate([prev, (prot[k - 1] if k else np.zeros(skeleton.NU))[None]])
            delta = np.concatenate([delta, prot[k][None]])

        # 2. simulate them all at once, each for its fragment and the look-ahead
        L = min(cfg.lookahead, self.K - 1 - k)
        parts = [self._controls(k, prev, delta)]
        for j in range(1, L + 1):
            nxt = self._distribution(k + j, p)[0]
            a = (
                delta
                if j == 1
                else np.broadcast_to(self._distribution(k + j - 1, p)[0], delta.shape)
            )
            parts.append(self._controls(k + j, a, np.broadcast_to(nxt, delta.shape)))
        ctrl = np.concatenate(parts, axis=1)
        ts = time.perf_counter()
        res = self.rollout.rollout(start, ctrl)
        self.sim_wall_seconds += time.perf_counter() - ts
        self.sim_steps += len(start) * ctrl.shape[1]

        robust = None
        if cfg.robust_copies > 0:
            from terrain_runner.sim.simulation import perturb_rows

            R = cfg.robust_copies
            pert = perturb_rows(
                self.model,
                np.tile(start, (R, 1)),
                self.rng,
                joint_sigma=cfg.robust_joint_sigma,
                root_vel_sigma=cfg.robust_vel_sigma,
            )
            ts = time.perf_counter()
            rp = self.rollout.rollout(pert, np.tile(ctrl, (R, 1, 1)))
            self.sim_wall_seconds += time.perf_counter() - ts
            self.sim_steps += len(pert) * ctrl.shape[1]
            cp = self._score(k, rp, 0) + sum(
                (self._score(k + j, rp, j * self.F) for j in range(1, L + 1)), 0.0
            )
            down = (rp.qpos[:, :, 2] < cfg.fall_height).any(axis=1) | rp.failed | ~np.isfinite(cp)
            cp = np.where(down, cfg.robust_fall_cost, cp)
            robust = cfg.robust_weight * cp.reshape(R, len(start)).mean(axis=0)

        # 3. score (own fragment, then the look-ahead); 4. keep the best, many parents
        own = self._score(k, res, 0)
        if cfg.touch_penalty > 0 and len(self._forbidden):
            touched = (res.sensordata[:, : self.F, self._forbidden] > 0).any(axis=2).mean(axis=1)
            own = own + cfg.touch_penalty * touched
        ahead = sum(
            (self._score(k + j, res, j * self.F) for j in range(1, L + 1)), np.zeros_like(own)
        )
        fallen = (res.qpos[:, :, 2] < cfg.fall_height).any(axis=1) | res.failed
        own[fallen] = np.inf
        rank = own + ahead if robust is None else own + ahead + robust
        F = self.F
        end = np.concatenate(
            [
                (self.start_state[0] + (k + 1) * F * self.ref.dt) * np.ones((len(start), 1)),
                res.qpos[:, F - 1],
                res.qvel[:, F - 1],
            ],
            axis=1,
        )
        cost = own
        feats = self._closure_features(
            res.qpos[:, F - 1], res.qvel[:, F - 1], res.sensordata[:, F - 1, 3:6]
        )
        anchor = ps.anchor[parent] if ps.anchor is not None else None
        cycle_end = cfg.cycle_fragments > 0 and (k + 1) % cfg.cycle_fragments == 0
        if cycle_end and cfg.closure_weight > 0 and anchor is not None:
            gap = self._closure_distance(feats[:n], anchor)
            cost = cost.copy()
            cost[:n] += cfg.closure_weight * gap
            rank = rank.copy()
            rank[:n] += cfg.closure_weight * gap
        end, cost_s, delta_s, rank_s = end[:n], cost[:n], delta[:n], rank[:n]
        if prot is not None:
            ps.prot_state = np.concatenate(
                [
                    [self.start_state[0] + (k + 1) * F * self.ref.dt],
                    res.qpos[n, F - 1],
                    res.qvel[n, F - 1],
                ]
            )
            ps.prot_costs.append(float(cost[n]))
            ps.prot_cum += float(cost[n])
        # the first pass is greedy; later ones rank whole paths (see select_by)
        by_path = cfg.select_by == "cumulative" and p > 0 and not restart
        keep = self._select(ps.cum[parent] + rank_s if by_path else rank_s, parent, m)
        if len(keep) == 0:
            if self.best is None:
                raise TrackingFailed(
                    f"every sample fell in fragment {k} of pass {p}: try more samples, "
                    "a wider sigma, or check the clip"
                )
            # every new sample fell (only the protected best path, if any, lives):
            # this pass cannot improve on the best one, which stays
            self.wall_seconds += time.perf_counter() - t0w
            self.core_seconds += time.process_time() - t0c
            self._finish_pass(fell_at=k)
            return float(np.min(cost_s))
        ps.states = end[keep]
        if anchor is not None:  # a new cycle starts where one ended
            ps.anchor = feats[:n][keep] if cycle_end else anchor[keep]
        ps.last = delta_s[keep]
        ps.cum = ps.cum[parent[keep]] + cost_s[keep]
        ps.parents.append(parent[keep])
        ps.deltas.append(delta_s[keep])
        ps.frag_best.append(float(cost_s[keep[0]]))
        ps.k += 1
        self.wall_seconds += time.perf_counter() - t0w
        self.core_seconds += time.process_time() - t0c
        if ps.k == self.K:
            self._finish_pass()
        return float(np.min(cost_s))

    def _finish_pass(self, fell_at: int | None = None) -> None:
        """Trace the best final lineage back to one control sequence.

        ``fell_at``: the fragment where every sample but the protected one fell;
        the pass then keeps the best path it had.
        """
        ps = self.current
        assert ps is not None
        if fell_at is not None:
            assert self.best is not None
            self.history.append(
                {
                    "pass": self.pass_index,
                    "cost": None,
                    "best_cost": self.best.cost,
                    "fell_at_fragment": fell_at,
                    "fragment_best": ps.frag_best,
                }
            )
            self.pass_index += 1
            self.current = None
            return
        i = int(np.argmin(ps.cum))
        best_cum = float(ps.cum[i])
        seq = np.empty((self.K, skeleton.NU))
        for k in range(self.K - 1, -1, -1):
            seq[k] = ps.deltas[k][i]
            i = int(ps.parents[k][i])
        result = PassResult(deltas=seq, cost=best_cum, fragment_cost=np.array(ps.frag_best))
        self.elite = self._elite_stats(ps)
        protected = self.best is not None and self.cfg.recenter != "restart"
        if protected and np.isfinite(ps.prot_cum) and ps.prot_cum <= best_cum:
            result = PassResult(self.best.deltas.copy(), ps.prot_cum, np.array(ps.prot_costs))
        if self.best is None or result.cost <= self.best.cost:
            self.best = result
        self.history.append(
            {
                "pass": self.pass_index,
                "cost": result.cost,
                "best_cost": self.best.cost,
                "spread": float(self._spread(self.pass_index).max()),
                "fragment_best": ps.frag_best,
            }
        )
        self.pass_index += 1
        self.current = None

    def _elite_stats(self, ps: PassState) -> tuple[np.ndarray, np.ndarray]:
        """Rank-weighted mean and std (K, nu) of the offsets of the final saved lineages."""
        order = np.argsort(ps.cum, kind="stable")
        n = len(order)
        w = np.log(n + 0.5) - np.log(np.arange(1, n + 1))  # CMA-ES style rank weights
        w = np.clip(w, 0, None)
        w /= w.sum()
        idx = order.copy()
        traced = np.empty((n, self.K, skeleton.NU))
        for k in range(self.K - 1, -1, -1):
            traced[:, k] = ps.deltas[k][idx]
            idx = ps.parents[k][idx]
        mean = np.einsum("i,ikj->kj", w, traced)
        std = np.sqrt(np.einsum("i,ikj->kj", w, (traced - mean) ** 2))
        return mean, std

    @property
    def done(self) -> bool:
        return self.pass_index >= self.cfg.n_passes

    # -- checkpoints ----------------------------------------------------------
    def checkpoint_path(self) -> Path | None:
        return None if self.out_dir is None else self.out_dir / "samcon_checkpoint.npz"

    def save_checkpoint(self) -> None:
        path = self.checkpoint_path()
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "version": CHECKPOINT_VERSION,
            "fingerprint": self.cfg.fingerprint(),
            "pass_index": self.pass_index,
            "best_cost": None if self.best is None else self.best.cost,
            "history": self.history,
            "current": None if self.current is None else self.current.header(),
            "rng": self.rng.bit_generator.state,
            "core_seconds": self.core_seconds,
            "wall_seconds": self.wall_seconds,
            "sim_steps": self.sim_steps,
            "sim_wall_seconds": self.sim_wall_seconds,
        }
        arrays = {"header": np.array(json.dumps(header)), "start_state": self.start_state}
        if self.best is not None:
            arrays["best_deltas"] = self.best.deltas
            arrays["best_fragment_cost"] = self.best.fragment_cost
        if self.elite is not None:
            arrays["elite_mean"], arrays["elite_std"] = self.elite
        if self.current is not None:
            arrays.update(self.current.arrays())
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)

    def load_checkpoint(self) -> bool:
        """Resume from the checkpoint if it matches this config; True if resumed."""
        path = self.checkpoint_path()
        if path is None or not path.is_file():
            return False
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if (
                header.get("version") != CHECKPOINT_VERSION
                or header.get("fingerprint") != self.cfg.fingerprint()
            ):
                return False
            if not np.array_equal(z["start_state"], self.start_state):
                return False
            if "best_deltas" in z:
                self.best = PassResult(
                    deltas=np.array(z["best_deltas"]),
                    cost=float(header["best_cost"]),
                    fragment_cost=np.array(z["best_fragment_cost"]),
                )
            if "elite_mean" in z:
                self.elite = (np.array(z["elite_mean"]), np.array(z["elite_std"]))
            self.current = (
                None if header["current"] is None else PassState.load(header["current"], z)
            )
        self.pass_index = header["pass_index"]
        self.history = header["history"]
        self.rng.bit_generator.state = header["rng"]
        self.core_seconds = header["core_seconds"]
        self.wall_seconds = header["wall_seconds"]
        self.sim_steps = header["sim_steps"]
        self.sim_wall_seconds = header["sim_wall_seconds"]
        return True

    def run(self, progress=None, *, checkpoint_every: float = 0.0) -> PassResult:
        """All remaining fragments of all passes.

        Checkpoints after a fragment whenever ``checkpoint_every`` seconds
        have passed since the last one (0: after every fragment), and after
        every pass. ``progress(pass_index, fragment, cost)`` is called per fragment.
        """
        last_save = time.perf_counter()
        while not self.done:
            p = self.pass_index
            k = 0 if self.current is None else self.current.k
            cost = self.step_fragment()
            if self.current is None or time.perf_counter() - last_save >= checkpoint_every:
                self.save_checkpoint()
                last_save = time.perf_counter()
            if progress is not None:
                progress(p, k, cost)
        assert self.best is not None
        return self.best

    # -- replay -----------------------------------------------------------------
    def controls_of(self, deltas: np.ndarray) -> np.ndarray:
        """``(K*F, nu)`` per-step PD targets of a whole offset sequence."""
        out = np.empty((self.K * self.F, skeleton.NU))
        prev = np.zeros(skeleton.NU)
        for k in range(self.K):
            out[self.ref.fragment_slice(k)] = self._controls(k, prev[None], deltas[k][None])[0]
            prev = deltas[k]
        return out
