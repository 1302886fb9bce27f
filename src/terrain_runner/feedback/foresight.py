"""One step of sampled foresight around a feedback law (ALGORITHMS.md §1, "a weak law plus one
step of sampled foresight").

A linear law δa = M_k δs/σ_s + â_k (Eqs. 1-3) alone keeps the run up for about two
cycles; the plant itself can run indefinitely from the same noise when a
controller looks about one running step ahead. This controller adds that
foresight to any skill's law, acting at every control fragment (0.1 s):

1. **check** (optional): simulate the law's own action over the fragment plus
   ``lookahead`` fragments, with the law acting in the look-ahead. If its
   cost is under ``accept``, apply it: the law is good here and no sample is
   spent;
2. **sample**: otherwise simulate ``samples − 1`` Gaussian offsets (σ rad) of
   the law's action the same way, in one batched rollout call;
3. **apply** the cheapest of the law's action and the samples for one fragment.

The cost of a candidate is the mean scaled deviation ‖δs/σ_s‖ from the
reference over its control points, plus ``fall_cost`` for a fall or for a
touch of the obstacle that fails the skill's task (the vault's box by
anything but the hands). The
samples come from a :class:`numpy.random.Generator` made from ``seed`` and
the fragment index, so a run is deterministic. Every foresight simulation is
counted in :attr:`ForesightStats.sim_steps`, so its cost shows in the
real-time factor.

The character acts only through its own PD targets: the foresight picks a
target offset of the law's action set, nothing else.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from terrain_runner.feedback.closedloop import ClosedLoop, Episode, Push
from terrain_runner.feedback.policy import FeedbackPolicy


@dataclass(frozen=True)
class ForesightConfig:
    """Settings of the foresight controller (a recipe's ``feedback.foresight``).

    Attributes:
      enabled: False runs the law alone.
      samples: candidates per fragment when sampling, the law's own action included.
      sigma: standard deviation (rad) of the Gaussian offsets around the law's action.
      lookahead: fragments simulated with the law after the candidate's own.
      fall_cost: cost of a candidate that falls within the horizon.
      accept: cost under which the law's own action is applied without
        sampling (None: always sample).
      seed: seeds the offsets.
    """

    enabled: bool = True
    samples: int = 8
    sigma: float = 0.1
    lookahead: int = 3
    fall_cost: float = 50.0
    accept: float | None = None
    seed: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_spec(cls, spec: str) -> ForesightConfig:
        """A setting written ``N,SIGMA,LOOKAHEAD,ACCEPT`` (ACCEPT a cost or ``none``), as the
        measurement scripts take them on the command line."""
        try:
            n, sigma, lookahead, accept = spec.split(",")
            return cls.from_dict(
                {
                    "samples": int(n),
                    "sigma": float(sigma),
                    "lookahead": int(lookahead),
                    "accept": None if accept == "none" else float(accept),
                }
            )
        except ValueError as e:
            raise ValueError(
                f"foresight setting {spec!r}: expected N,SIGMA,LOOKAHEAD,ACCEPT ({e})"
            ) from None

    @classmethod
    def from_dict(cls, d: dict | None) -> ForesightConfig:
        d = dict(d or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"foresight: unknown keys {sorted(unknown)}")
        cfg = cls(**d)
        if cfg.samples < 1 or cfg.lookahead < 0 or cfg.sigma < 0:
            raise ValueError("foresight: samples ≥ 1, lookahead ≥ 0 and sigma ≥ 0 are needed")
        return cfg


@dataclass
class ForesightStats:
    """What a controlled run cost and did.

    Attributes:
      fall_step: ``(b,)`` physics step of the fall, or -1.
      n_steps: steps of a run that does not fall.
      sim_steps: physics steps simulated in all, foresight included.
      applied_steps: physics steps of the runs themselves.
      sampled: ``(b,)`` fragments in which the controller sampled.
      fragments: ``(b,)`` fragments controlled (up to the fall).
      boundary_states: ``(b, G + 1, nstate)`` states at the fragment starts
        (NaN after a fall).
      actions: ``(b, G, m)`` the applied actions (right-stance frame).
      wall_seconds, cpu_seconds: time spent.
      qpos: ``(b, G·F, nq)`` per-step qpos when asked for (NaN after a fall).
      steps: per-step records as :attr:`Episode.steps <terrain_runner.feedback.closedloop.Episode>`
        when asked for (a clearing skill's task check reads them).
      end_state: ``(b, nstate)`` the last state (at the fall, for a fallen run),
        when steps are recorded.
    """

    fall_step: np.ndarray
    n_steps: int
    sim_steps: int
    applied_steps: int
    sampled: np.ndarray
    fragments: np.ndarray
    boundary_states: np.ndarray
    actions: np.ndarray
    wall_seconds: float
    cpu_seconds: float
    qpos: np.ndarray | None = None
    steps: dict | None = None
    end_state: np.ndarray | None = None

    @property
    def survived(self) -> np.ndarray:
        return self.fall_step < 0

    def survival_steps(self) -> np.ndarray:
        return np.where(self.fall_step < 0, self.n_steps, self.fall_step)

    def episode(self) -> Episode:
        """The applied runs as an :class:`Episode`, for a task check (needs recorded steps)."""
        if self.steps is None:
            raise ValueError("record_steps=True is needed for an episode")
        b, G1 = self.boundary_states.shape[:2]
        nan3 = np.full((b, G1, 3), np.nan)
        return Episode(
            fall_step=self.fall_step,
            n_steps=self.n_steps,
            boundary=nan3,
            heading=np.full((b, G1), np.nan),
            head=nan3,
            touchdowns=np.zeros((b, G1 - 1), int),
            action_size=np.nanmean(np.abs(self.actions), axis=(1, 2)),
            deviation=np.full(b, np.nan),
            steps=self.steps,
            end_state=self.end_state,
        )

    @property
    def physics_per_step(self) -> float:
        """Simulated steps per applied step (1 for the law alone)."""
        return self.sim_steps / max(self.applied_steps, 1)

    @property
    def sample_fraction(self) -> float:
        return float(self.sampled.sum() / max(self.fragments.sum(), 1))


class ForesightController:
    """A feedback law plus one step of sampled foresight, batched over many runs."""

    def __init__(self, loop: ClosedLoop, policy: FeedbackPolicy, cfg: ForesightConfig):
        self.loop = loop
        self.policy = policy
        self.cfg = cfg
        self._M = [Mk[None] for Mk in policy.M]
        self._a = policy.a_hat[None]
        #: keep each candidate's first-fragment qpos (a run recorded for a video takes
        #: the chosen candidate's, as it takes its end state, instead of simulating the
        #: fragment again: the same steps, bit for bit)
        self.keep_qpos = False
        self._qpos = None
        #: the chosen candidates' first-fragment qpos of the last :meth:`choose`, when kept
        self.chosen_qpos = None

    @property
    def sampling(self) -> bool:
        """Whether foresight is on (else the law acts alone)."""
        return self.cfg.enabled and self.cfg.samples > 1

    def law_action(self, states: np.ndarray, g: int) -> np.ndarray:
        """The law's ``(b, m)`` action (right-stance frame, clipped) at fragment ``g``."""
        from terrain_runner.feedback.distill import deviations

        loop, s = self.loop, self.loop.structure
        k = g % loop.ref.K if loop.ref.cyclic else min(g, loop.ref.K - 1)
        ph = int(loop.phases.phase(np.arange(1), k)[0])
        if s.n_phases > 1 and s.sensors[ph] != s.sensors[0]:
            raise ValueError("foresight needs one sensory set for all phases")
        x = deviations(loop, states, g if loop.ref.cyclic else k)  # g: a turning frame's age
        a = x @ self.policy.M[ph].T + self.policy.a_hat[ph]
        return np.clip(a, -s.action_limit, s.action_limit)

    def _horizon(self, g: int) -> int:
        L = self.cfg.lookahead
        if self.loop.ref.cyclic:
            return L
        return max(0, min(L, self.loop.ref.K - 1 - g))

    def _cost(self, states: np.ndarray, g: int, actions: np.ndarray, horizon: int):
        """Each candidate's cost, the state it reaches after its first fragment (NaN if it
        fell there) and the step of a fall in that fragment (or -1). With
        :attr:`keep_qpos`, each candidate's first-fragment qpos is kept in
        :attr:`_qpos`."""
        F = self.loop.ref.F
        e = self.loop.simulate(
            states,
            1 + horizon,
            M=self._M,
            a_hat=self._a,
            start_fragment=g,
            first_action=actions,
            record_states=True,
            record_qpos_steps=F if self.keep_qpos else 0,
        )
        self._qpos = e.qpos_first
        per_frag = F // self.loop.control_steps
        first_fall = np.where((e.fall_step >= 0) & (e.fall_step < F), e.fall_step, -1)
        failed = (e.fall_step >= 0) | e.obstacle_touch
        return (
            e.deviation + self.cfg.fall_cost * failed,
            e.states[:, per_frag],
            first_fall,
        )

    def noise(self, g: int, b: int) -> np.ndarray:
        """Standard-normal draws ``(b, samples − 1, m)`` of fragment ``g`` (row i: run i)."""
        rng = np.random.default_rng([self.cfg.seed, g])
        return rng.standard_normal((b, max(self.cfg.samples - 1, 0), self.loop.structure.m))

    def choose(self, states: np.ndarray, g: int, noise: np.ndarray | None = None):
        """What to apply at fragment ``g`` for ``(b, nstate)`` states.

        Returns ``(actions, sampled, next_state, first_fall)``: the chosen
        actions, which rows sampled, and, from the chosen candidate's own
        simulation, the state after the fragment (NaN where foresight is off)
        and the step of a fall within it (or -1). Without a disturbance the
        run reaches exactly that state, so it need not be simulated again.

        ``noise`` holds each state's standard-normal draws (see :meth:`noise`),
        so that a run's samples do not depend on which other runs share the batch.
        """
        cfg, s = self.cfg, self.loop.structure
        base = self.law_action(states, g)
        b = len(states)
        sampled = np.zeros(b, bool)
        nxt = np.full_like(states, np.nan)
        first_fall = np.full(b, -1)
        if not self.sampling:
            return base, sampled, nxt, first_fall
        horizon = self._horizon(g)
        todo = np.arange(b)
        F, nq = self.loop.ref.F, self.loop.model.nq
        self.chosen_qpos = np.full((b, F, nq), np.nan) if self.keep_qpos else None
        if cfg.accept is not None:
            c0, nxt, first_fall = self._cost(states, g, base, horizon)
            q0 = self._qpos
            if self.keep_qpos:
                self.chosen_qpos[:] = q0
            todo = np.flatnonzero(c0 >= cfg.accept)
        if len(todo) == 0:
            return base, sampled, nxt, first_fall
        if noise is None:
            noise = self.noise(g, b)
        off = cfg.sigma * noise[todo]
        cand = np.clip(base[todo, None, :] + off, -s.action_limit, s.action_limit)
        if cfg.accept is None:
            cand = np.concatenate([base[todo, None, :], cand], axis=1)
        n, k = cand.shape[1], len(todo)
        cost, ends, falls = self._cost(
            np.repeat(states[todo], n, axis=0), g, cand.reshape(-1, s.m), horizon
        )
        cost, ends, falls = cost.reshape(k, n), ends.reshape(k, n, -1), falls.reshape(k, n)
        qs = self._qpos.reshape(k, n, F, nq) if self.keep_qpos else None
        if cfg.accept is not None:  # the law's own action was scored in the check
            cand = np.concatenate([base[todo, None, :], cand], axis=1)
            cost = np.concatenate([c0[todo, None], cost], axis=1)
            ends = np.concatenate([nxt[todo, None], ends], axis=1)
            falls = np.concatenate([first_fall[todo, None], falls], axis=1)
            if self.keep_qpos:
                qs = np.concatenate([q0[todo, None], qs], axis=1)
        best = cost.argmin(axis=1)
        rows = np.arange(k)
        if self.keep_qpos:
            self.chosen_qpos[todo] = qs[rows, best]
        out = base.copy()
        out[todo] = cand[rows, best]
        nxt[todo] = ends[rows, best]
        first_fall[todo] = falls[rows, best]
        sampled[todo] = True
        return out, sampled, nxt, first_fall

    def run(
        self,
        start_states: np.ndarray,
        n_fragments: int,
        *,
        push: Push | None = None,
        start_fragment: int = 0,
        progress=None,
        record_qpos: bool = False,
        record_steps: bool = False,
        row0: int = 0,
    ) -> ForesightStats:
        """Control ``b`` runs for ``n_fragments`` fragments (optionally pushed), all at once.

        ``row0``: the first run's row in a larger batch that this one is a part of (a
        task of :mod:`terrain_runner.parallel`): run ``i`` draws the samples of row
        ``row0 + i``, so that a batch split into parts runs exactly as it does whole.

        ``record_qpos`` keeps every physics step's qpos (``ForesightStats.qpos``,
        NaN after a fall), for a video; ``record_steps`` keeps every per-step
        record (``ForesightStats.steps``, :meth:`ForesightStats.episode`), for a
        clearing skill's task check.
        """
        loop = self.loop
        F = loop.ref.F
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        steps0 = loop.steps_simulated
        state = np.array(start_states, float)
        b = len(state)
        G = n_fragments
        alive = np.ones(b, bool)
        fall = np.full(b, -1)
        sampled = np.zeros(b, int)
        frags = np.zeros(b, int)
        bstates = np.full((b, G + 1, state.shape[1]), np.nan)
        actions = np.full((b, G, loop.structure.m), np.nan)
        record = record_qpos or record_steps
        steps_rec: dict | None = None
        applied = 0
        # undisturbed and recorded for a video only: the chosen candidates' own steps
        fast_qpos = record_qpos and not record_steps and push is None and self.sampling
        self.keep_qpos = fast_qpos
        if fast_qpos:
            steps_rec = {"qpos": np.full((b, G * F, loop.model.nq), np.nan)}
        for g in range(G):
            ids = np.flatnonzero(alive)
            if len(ids) == 0:
                break
            bstates[ids, g] = state[ids]
            gg = start_fragment + g
            p = None
            if push is not None:
                p = Push(start=push.start[ids] - g * F, force=push.force[ids], steps=push.steps)
            frags[ids] += 1
            a, smp, nxt, first_fall = self.choose(
                state[ids], gg, self.noise(gg, row0 + b)[row0 + ids]
            )
            actions[ids, g] = a
            sampled[ids] += smp
            applied += len(ids) * F
            if self.sampling and p is None and (not record or fast_qpos):
                # undisturbed, the run is the chosen candidate's first fragment, already simulated
                fell = first_fall >= 0
                fall[ids[fell]] = g * F + first_fall[fell]
                alive[ids[fell]] = False
                state[ids[~fell]] = nxt[~fell]
                if fast_qpos:
                    steps_rec["qpos"][ids, g * F : (g + 1) * F] = self.chosen_qpos
            else:
                e = loop.simulate(
                    state[ids],
                    1,
                    M=self._M,
                    a_hat=self._a,
                    push=p,
                    start_fragment=gg,
                    first_action=a if self.sampling else None,  # off: the law's own path
                    record_steps=record,
                )
                if record:
                    if steps_rec is None:
                        steps_rec = {
                            key: np.zeros((b, G * F) + v.shape[2:], bool)
                            if v.dtype == bool
                            else np.full((b, G * F) + v.shape[2:], np.nan)
                            for key, v in e.steps.items()
                            if record_steps or key == "qpos"
                        }
                    for key, rec in steps_rec.items():
                        rec[ids, g * F : (g + 1) * F] = e.steps[key]
                fell = e.fall_step >= 0
                fall[ids[fell]] = g * F + e.fall_step[fell]
                alive[ids[fell]] = False
                state[ids] = e.end_state
            if progress is not None:
                progress(g + 1, G)
        self.keep_qpos = False
        ids = np.flatnonzero(alive)
        bstates[ids, G] = state[ids]
        if record and steps_rec is None:  # nothing ran
            steps_rec = {"qpos": np.full((b, 0, loop.model.nq), np.nan)}
        return ForesightStats(
            fall_step=fall,
            n_steps=G * F,
            sim_steps=int(loop.steps_simulated - steps0),
            applied_steps=int(applied),
            sampled=sampled,
            fragments=frags,
            boundary_states=bstates,
            actions=actions,
            wall_seconds=time.perf_counter() - t_wall,
            cpu_seconds=time.process_time() - t_cpu,
            qpos=None if steps_rec is None else steps_rec["qpos"],
            steps=steps_rec if record_steps else None,
            end_state=state if record_steps else None,
        )
