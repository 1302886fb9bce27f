"""A clearing skill as a family over obstacle height h (paper §4.2, Eq. 9).

The controller for height h is the skill's learned feedback with a few more
numbers, ``z_h``:

- â_h: an affine offset on the feedback's action set, added to the learned
  laws' own â (Eq. 9, M_h fixed). It is given at ``knots`` evenly spaced
  fragments and linear in between (one knot: constant);
- α: the spatial scale of the reference (Eqs. 5–6): ã and s̃ move away
  from (α > 1) or towards their clip means;
- β: the time scale of the reference: the whole clip lasts β times as long;
- Δu: how much further from the obstacle the maneuver starts (m), so the
  start distance is u_h = u_0 + Δu;
- Δv: how much faster it starts (m/s), so the entry speed is v_h = v_0 + Δv.

:class:`HeightFamily` turns ``(h, z)`` into simulations: the course with its
obstacle at h, the scaled reference, the start state, and the Eq. 10 cost of
:class:`~terrain_runner.feedback.clearing.ClearingTask` plus the contact
term E_c of §4.2.1 (jump: the soles below the step top once over it; vault:
the soles below the box top while over it).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback import sensing
from terrain_runner.feedback.clearing import _SOLES, ClearingTask
from terrain_runner.feedback.closedloop import FeedbackReference, perturb_states
from terrain_runner.feedback.evaluate import JOINT_SIGMA, ROOT_VEL_SIGMA
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy, role_joint
from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop
from terrain_runner.sim.simulation import split_state
from terrain_runner.skills import SKILL_RULES

#: Each clearing skill's height range (the issue's, the paper's Table 1), how
#: far beyond it continuation may explore, and whether α is used (§4.2: not
#: for the drop-roll).
SKILL_RANGES = {
    name: {"range": r.heights, "explore": r.explore_heights, "alpha": r.alpha}
    for name, r in SKILL_RULES.items()
    if r.heights is not None
}
#: Bounds of (α, β, Δu, Δv) and of each â_h entry (rad).
BOUNDS = {"alpha": (0.6, 1.5), "beta": (0.7, 1.5), "du": (-0.8, 1.2), "dv": (-1.5, 2.0)}
A_HAT_BOUND = 0.3
#: CMA's per-coordinate step sizes: â_h (rad), α, β, Δu (m), Δv (m/s).
STEP = {"a_hat": 0.05, "alpha": 0.04, "beta": 0.04, "du": 0.08, "dv": 0.2}
#: Weight of the contact term E_c (per m of sole below the obstacle top).
W_CONTACT = 10.0


@dataclass(frozen=True)
class FamilyConfig:
    """Settings of a clearing skill's height family and its continuation.

    Attributes:
      step: spacing of the continuation samples in h (m).
      range: the height interval the family must cover (m).
      explore: how far continuation may go beyond it, to find the limits.
      knots: fragments at which â_h is given (linear in between).
      extra_actions: action roles outside the feedback's set that get an
        offset too, with the same knots (§4.2.1 adds the stance knee and
        shoulder for high vaults), e.g. ``[stance_knee, swing_knee]``.
      alpha: whether the spatial scale α is optimized (else fixed at 1).
      popsize, trials: CMA population, and noisy starts each candidate is
        scored on (fresh starts every generation, shared by the candidates).
      validation_trials: fixed noisy starts on which a sample is judged.
      max_generations, check_every: CMA generations per sample, and how often
        the distribution mean is validated (the search stops at ``target``).
      target: validation success that ends a search (and that a prediction
        must reach to be accepted without a search).
      accept: validation success a sample needs to count as solved.
      validate_under_controller: judge each sample's validation under the
        recipe's ``feedback.foresight`` (the law plus sampled foresight, as the
        harness and the grid run it) instead of the law alone; the CMA search
        still scores candidates by the law alone, which is cheap.
      seed: seeds the noise and CMA.
    """

    step: float = 0.05
    range: tuple[float, float] = (0.1, 0.7)
    explore: tuple[float, float] = (0.05, 1.0)
    knots: int = 2
    extra_actions: tuple[str, ...] = ()
    alpha: bool = True
    popsize: int = 12
    trials: int = 12
    validation_trials: int = 100
    max_generations: int = 40
    check_every: int = 5
    target: float = 0.9
    accept: float = 0.9
    validate_under_controller: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if self.step <= 0:
            raise ValueError(f"step must be > 0, got {self.step}")
        lo, hi = self.range
        elo, ehi = self.explore
        if not (elo <= lo < hi <= ehi):
            raise ValueError(f"need explore[0] <= range[0] < range[1] <= explore[1], got {self}")
        if self.knots < 1 or self.popsize < 2 or self.trials < 1 or self.validation_trials < 1:
            raise ValueError("knots, trials and validation_trials must be >= 1, popsize >= 2")
        if not 0 < self.accept <= self.target <= 1:
            raise ValueError("need 0 < accept <= target <= 1")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["range"], d["explore"] = list(self.range), list(self.explore)
        d["extra_actions"] = list(self.extra_actions)
        return d

    @classmethod
    def for_skill(cls, skill: str, overrides: dict | None = None) -> FamilyConfig:
        if skill not in SKILL_RANGES:
            raise ValueError(
                f"no height family for {skill!r} (clearing skills: {', '.join(SKILL_RANGES)})"
            )
        d = dict(SKILL_RANGES[skill])
        d.update(overrides or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown parameterize keys {sorted(unknown)}")
        for k in ("range", "explore"):
            d[k] = tuple(float(v) for v in d[k])
        d["extra_actions"] = tuple(d.get("extra_actions") or ())
        for r in d["extra_actions"]:
            role_joint(r)
        return cls(**d)


def time_scaled(model, ref: FeedbackReference, F_new: int) -> FeedbackReference:
    """The reference played over ``F_new`` steps per fragment instead of ``ref.F`` (β = F_new/F).

    ã and the states are resampled linearly in time (quaternions renormalized);
    velocities are divided by β.
    """
    K, F, nu = ref.ctrl.shape
    if F_new == F:
        return ref
    beta = F_new / F
    t_old = np.arange(K * F + 1)
    t_new = np.arange(K * F_new + 1) / beta
    ctrl = ref.ctrl.reshape(K * F, nu)
    ctrl = np.concatenate([ctrl, ctrl[-1:]], 0)
    new_ctrl = np.stack([np.interp(t_new[:-1], t_old, ctrl[:, i]) for i in range(nu)], 1)
    st = ref.states
    cols = np.stack([np.interp(t_new, t_old, st[:, i]) for i in range(st.shape[1])], 1)
    cols[:, 0] = st[0, 0] + ref.dt * np.arange(len(t_new))
    _, q, v = split_state(model, cols)
    for adr in quat_adrs(model):
        q[:, adr : adr + 4] /= np.linalg.norm(q[:, adr : adr + 4], axis=1, keepdims=True)
    v /= beta
    states = np.concatenate([cols[:, :1], q, v], 1)
    return dataclasses.replace(ref, ctrl=new_ctrl.reshape(K, F_new, nu), states=states)


def quat_adrs(model) -> list[int]:
    """qpos addresses of the root's and every ball joint's quaternion."""
    return [3] + [j.qpos_adr for j in skeleton.JOINTS if j.kind == skeleton.BALL]


#: Sensory parts scaled about zero by α (orientations and velocities, Eq. 6);
#: the others are positions, scaled about their clip mean (Eq. 5).
_ABOUT_ZERO = {"root_orient", "com_vel", "root_angvel", "swing_foot_vel"}


def _alpha_kind(parts: tuple[str, ...]) -> np.ndarray:
    return np.concatenate(
        [np.full(sensing.SENSOR_PARTS[p], p in _ABOUT_ZERO) for p in parts]
    ).astype(bool)


def _lifted(s_ref: np.ndarray, parts: tuple[str, ...], lift: np.ndarray) -> np.ndarray:
    """s̃ with its heights over the floor (``com`` and ``swing_foot`` z) raised by ``lift`` (P,).

    At height h the character stands (h − h_0) higher wherever the reference
    stands on the obstacle; the other parts are relative to the CoM.
    """
    out = np.array(s_ref)
    i = 0
    for p in parts:
        if p in ("com", "swing_foot"):
            out[:, i + 2] += lift
        i += sensing.SENSOR_PARTS[p]
    return out


@dataclass
class _Variant:
    """One (h, F') of a family: its closed loop, task and per-phase references."""

    loop: object
    task: ClearingTask
    ctrl_mean: np.ndarray
    s_ref: list[np.ndarray]
    s_mean: list[np.ndarray]
    kinds: list[np.ndarray]


@dataclass
class HeightFamily:
    """A clearing skill's learned controller, varied over obstacle height (see module doc)."""

    folder: Path
    cfg: FamilyConfig
    nthread: int | None = None
    #: An ``MjModel`` to run every member on instead of its own course (a course the
    #: runner crosses, :mod:`terrain_runner.compose`); None: :meth:`model_at`'s.
    scene: object = None
    _variants: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        from terrain_runner.world.course import get_course

        self.folder = Path(self.folder)
        skill, track, model, ref, setup = load_setup(self.folder)
        self.skill, self.ref, self.setup = skill, ref, setup
        self.rules = SKILL_RULES[skill]
        self.policy = FeedbackPolicy.load(self.folder / POLICY_FILE, setup.structure)
        self.course = get_course(track["config"]["course"])
        if len(self.course.obstacles) != 1:
            raise ValueError(f"{self.folder}: the skill's course must have one obstacle")
        self.h0 = float(self.course.obstacles[0].height)
        self.base_model = model
        self.m = setup.structure.m
        self.K = ref.K
        per_frag = ref.F // (setup.control_steps or ref.F)
        self.per_frag = per_frag
        self._knot_w = self._knot_weights()
        idx = []
        for r in self.cfg.extra_actions:
            j = skeleton.JOINT_BY_NAME[role_joint(r)]
            idx.extend(range(j.ctrl_adr, j.ctrl_adr + j.nv))
        self.extra_index = np.array(idx, int)
        self.m_extra = len(idx)
        self.start_u0, self.start_v0 = self._start_uv(ref.start_state)

    # ---- the parameter vector z -------------------------------------------
    @property
    def names(self) -> list[str]:
        a = [f"a_hat[{k}][{i}]" for k in range(self.cfg.knots) for i in range(self.m)]
        e = [f"extra[{k}][{i}]" for k in range(self.cfg.knots) for i in range(self.m_extra)]
        return a + e + ["alpha", "beta", "du", "dv"]

    @property
    def dim(self) -> int:
        return self.cfg.knots * (self.m + self.m_extra) + 4

    def zero(self) -> np.ndarray:
        z = np.zeros(self.dim)
        z[-4:-2] = 1.0
        return z

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.cfg.knots * (self.m + self.m_extra)
        lo = np.r_[np.full(n, -A_HAT_BOUND), [BOUNDS[k][0] for k in ("alpha", "beta", "du", "dv")]]
        hi = np.r_[np.full(n, A_HAT_BOUND), [BOUNDS[k][1] for k in ("alpha", "beta", "du", "dv")]]
        return lo, hi

    def free(self, theta=None) -> np.ndarray:
        """Which entries of z are optimized (α is fixed at 1 when ``cfg.alpha`` is off; any h)."""
        f = np.ones(self.dim, bool)
        f[-4] = self.cfg.alpha
        return f

    def steps(self) -> np.ndarray:
        n = self.cfg.knots * (self.m + self.m_extra)
        return np.r_[np.full(n, STEP["a_hat"]), [STEP[k] for k in ("alpha", "beta", "du", "dv")]]

    def clip(self, z: np.ndarray) -> np.ndarray:
        lo, hi = self.bounds()
        return np.clip(z, lo, hi)

    def _knot_weights(self) -> np.ndarray:
        """``(K, knots)``: how much each knot's â_h each fragment gets."""
        n = self.cfg.knots
        if n == 1:
            return np.ones((self.K, 1))
        pos = np.linspace(0, self.K - 1, n)
        w = np.zeros((self.K, n))
        for k in range(self.K):
            i = min(int(np.searchsorted(pos, k, side="right")) - 1, n - 2)
            t = (k - pos[i]) / (pos[i + 1] - pos[i])
            w[k, i], w[k, i + 1] = 1 - t, t
        return w

    def a_hat_of(self, z: np.ndarray) -> np.ndarray:
        """``(b, K, m)`` affine terms: the learned laws' own plus the family's â_h."""
        z = np.atleast_2d(z)
        knots = z[:, : self.cfg.knots * self.m].reshape(len(z), self.cfg.knots, self.m)
        return self.policy.a_hat[None] + np.einsum("kn,bnm->bkm", self._knot_w, knots)

    def extra_ctrl(self, z: np.ndarray) -> np.ndarray:
        """``(b, K, nu)`` the extra actions' offsets per fragment, mirrored on left stance."""
        z = np.atleast_2d(z)
        b, nu = len(z), self.base_model.nu
        out = np.zeros((b, self.K, nu))
        if not self.m_extra:
            return out
        n0 = self.cfg.knots * self.m
        knots = z[:, n0 : n0 + self.cfg.knots * self.m_extra].reshape(b, self.cfg.knots, -1)
        e = np.einsum("kn,bnm->bkm", self._knot_w, knots)
        out[:, :, self.extra_index] = e
        if self.setup.structure.mirror:
            left = self.ref.stance == 1
            out[:, left] = skeleton.mirror_action(out[:, left])
        return out

    def frames(self, beta: np.ndarray) -> np.ndarray:
        """Steps per fragment for each β (a multiple of the control points per fragment)."""
        F, p = self.ref.F, self.per_frag
        return np.maximum(p, np.round(np.asarray(beta) * F / p).astype(int) * p)

    # ---- worlds and references ----------------------------------------------
    def course_at(self, h: float):
        """The skill's course with its obstacle at height ``h``."""
        o = self.course.obstacles[0]
        changes: dict = {"obstacles": (dataclasses.replace(o, height=h),)}
        if self.rules.starts_on_obstacle:  # the ledge is the start platform: both move at once
            changes["start_height"] = h
        return dataclasses.replace(self.course, **changes)

    def model_at(self, h: float):
        from terrain_runner.world.build import compile_scene

        if self.scene is not None:
            return self.scene
        return compile_scene(self.course_at(h))

    def variant(self, h: float, F_new: int) -> _Variant:
        key = (round(h, 6), int(F_new))
        if key not in self._variants:
            if len(self._variants) > 24:
                self._variants.clear()
            models = {k[0]: v.loop.model for k, v in self._variants.items()}
            model = models.get(key[0]) or self.model_at(h)
            ref = time_scaled(model, self.ref, int(F_new))
            setup = self.setup
            if setup.control_steps is not None:
                setup = dataclasses.replace(setup, control_steps=int(F_new) // self.per_frag)
            loop = make_loop(self.skill, model, ref, setup, nthread=self.nthread)
            task = ClearingTask(self.skill, loop)
            ctrl = ref.ctrl.reshape(-1, ref.ctrl.shape[-1])
            parts = setup.structure.sensors
            lift = (h - self.h0) * self.ground_fraction(loop)
            s_ref = [_lifted(np.array(v), parts[k], lift) for k, v in enumerate(loop._s_ref)]
            self._variants[key] = _Variant(
                loop,
                task,
                ctrl.mean(0),
                s_ref,
                [v.mean(0) for v in s_ref],
                [_alpha_kind(parts[k]) for k in range(len(parts))],
            )
        return self._variants[key]

    def ground_fraction(self, loop) -> np.ndarray:
        """``(P,)`` per control point, how far the reference has moved onto the obstacle's level.

        Jump: 0 up to the reference's last control point with a foot on the
        floor before it first stands on the step (its lowest ankle above 70 %
        of h_0), 1 from there, linear in between (the flight). Drop-roll: the
        same, from 1 on the platform down to 0 at the first floor touch. The
        vault goes over its box and lands on the floor: 0 throughout.
        """
        ref = loop.ref
        idx = np.arange(0, ref.K * ref.F + 1, loop.control_steps)
        g = np.zeros(len(idx))
        if not (self.rules.lands_on_obstacle or self.rules.starts_on_obstacle):
            return g
        frag = np.minimum(idx // ref.F, ref.K - 1)
        sens = loop.sense(ref.states[idx], ref.stance[frag], loop.frame_heading)
        low = sens.feet[:, :, 2].min(axis=1)
        floor = low.min()
        up = low > floor + 0.7 * self.h0
        down = low < floor + 0.03
        if self.rules.lands_on_obstacle:
            k1 = int(np.argmax(up)) if up.any() else len(g) - 1
            k0 = max([k for k in range(k1) if down[k]], default=0)
            g[k1:] = 1.0
            g[k0:k1] = np.linspace(0.0, 1.0, k1 - k0, endpoint=False)
            return g
        k0 = max([k for k in range(len(g)) if up[k]], default=0)  # last point on the platform
        after = [k for k in range(k0 + 1, len(g)) if down[k]]
        k1 = after[0] if after else len(g) - 1
        g[: k0 + 1] = 1.0
        g[k0:k1] = np.linspace(1.0, 0.0, k1 - k0, endpoint=False)
        return g

    # ---- start states ---------------------------------------------------------
    def _start_uv(self, state: np.ndarray) -> tuple[float, float]:
        """The reference start's u (stance foot to obstacle, m) and v (CoM speed, m/s)."""
        model = self.base_model
        sens = sensing.StateSensor(model)(state[None], self.ref.stance[:1], 0.0)
        _, q, _ = split_state(model, state[None])
        foot_x = q[0, 0] + sens.com[0, 0] + sens.d_stance[0, 0]
        o = self.course.obstacles[0]
        return float(o.x - foot_x), float(sens.com_vel[0, 0])

    def uv(self, z: np.ndarray) -> tuple[float, float]:
        """u_h and v_h of a parameter vector (§4.2)."""
        return self.start_u0 + float(z[-2]), self.start_v0 + float(z[-1])

    def noisy_starts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return perturb_states(
            self.base_model,
            self.ref.start_state,
            n,
            rng,
            joint_sigma=JOINT_SIGMA,
            root_vel_sigma=ROOT_VEL_SIGMA,
        )

    def starts_for(self, h: float, z: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """``(b * n, nstate)``: each candidate's copy of the starts, moved by Δu, Δv (and h)."""
        b, n = len(z), len(starts)
        out = np.repeat(np.asarray(starts, float)[None], b, 0).reshape(b * n, -1)
        nq = self.base_model.nq
        du = np.repeat(z[:, -2], n)
        dv = np.repeat(z[:, -1], n)
        out[:, 1] -= du  # qpos x: further from the obstacle
        out[:, 1 + nq] += dv  # root velocity along the course
        if self.rules.starts_on_obstacle:  # the start is on the ledge
            out[:, 3] += h - self.h0
        return out

    # ---- simulation -----------------------------------------------------------
    def simulate(self, h: float, Z: np.ndarray, starts: np.ndarray) -> dict:
        """Run every candidate of ``Z`` (b, dim) from every start (n): ``(b, n)`` results.

        Returns ``{"ok", "cost", "e_c"}``, each ``(b, n)``, and the physics steps.
        """
        Z = np.atleast_2d(np.asarray(Z, float))
        b, n = len(Z), len(starts)
        ok = np.zeros((b, n), bool)
        cost = np.zeros((b, n))
        e_c = np.zeros((b, n))
        sim_steps = 0
        Fs = self.frames(Z[:, -3])
        for F_new in np.unique(Fs):
            rows = np.flatnonzero(Fs == F_new)
            var = self.variant(h, int(F_new))
            before = var.loop.steps_simulated
            ep = self._run(h, var, Z[rows], starts)
            sim_steps += var.loop.steps_simulated - before
            c, good = var.task(ep)
            ec = self.contact_term(var.task, ep)
            ok[rows] = good.reshape(len(rows), n) > 0
            cost[rows] = (c + W_CONTACT * ec).reshape(len(rows), n)
            e_c[rows] = ec.reshape(len(rows), n)
        return {"ok": ok, "cost": cost, "e_c": e_c, "sim_steps": sim_steps}

    def episode(self, h: float, z: np.ndarray, starts: np.ndarray):
        """One candidate from ``starts``: ``(success, Episode)`` with per-step records."""
        z = np.asarray(z, float)
        var = self.variant(h, int(self.frames(z[-3:-2])[0]))
        ep = self._run(h, var, z[None], starts)
        return var.task.check(ep)[0], ep

    def _member_refs(self, var: _Variant, Z: np.ndarray, n: int):
        """Each candidate's α-scaled ã (plus its extra actions) and s̃ (Eqs. 5–6), ``n`` copies each."""
        loop = var.loop
        alpha = np.repeat(Z[:, -4], n)
        ref_ctrl = alpha[:, None, None, None] * (loop.ref.ctrl[None] - var.ctrl_mean)
        ref_ctrl += var.ctrl_mean
        if self.m_extra:
            ref_ctrl = ref_ctrl + np.repeat(self.extra_ctrl(Z), n, axis=0)[:, :, None, :]
        s_ref = []
        for v, mean, kind in zip(var.s_ref, var.s_mean, var.kinds, strict=True):
            centre = np.where(kind, 0.0, mean)
            s_ref.append(alpha[:, None, None] * (v[None] - centre) + centre)
        return ref_ctrl, s_ref

    def _run(self, h: float, var: _Variant, Z: np.ndarray, starts: np.ndarray):
        """Candidates ``Z`` (all of ``var``'s β) from every start: one batched closed loop.

        Each rollout gets its candidate's α-scaled ã and s̃ (Eqs. 5–6), â and start.
        """
        loop, n = var.loop, len(starts)
        ref_ctrl, s_ref = self._member_refs(var, Z, n)
        return loop.simulate(
            self.starts_for(h, Z, starts),
            loop.ref.K,
            M=[Mk[None] for Mk in self.policy.M],
            a_hat=np.repeat(self.a_hat_of(Z), n, axis=0),
            ref_ctrl=ref_ctrl,
            ref_sensory=s_ref,
            record_steps=True,
        )

    # ---- the member under foresight ---------------------------------------------
    def controller(self, h: float, z: np.ndarray, foresight: ForesightConfig):
        """The member ``(h, z)`` as a :class:`ForesightController` and its task check.

        Its closed loop tracks the member's own ã and s̃ (α, the extra actions,
        the lift onto the obstacle) and its law carries â + â_h; the foresight
        samples around that law (:mod:`terrain_runner.feedback.foresight`).
        """
        z = self.clip(np.asarray(z, float))
        var = self.variant(h, int(self.frames(z[-3:-2])[0]))
        ref_ctrl, s_ref = self._member_refs(var, z[None], 1)
        loop = copy.copy(var.loop)
        loop.ref = dataclasses.replace(var.loop.ref, ctrl=ref_ctrl[0])
        loop._s_ref = [v[0] for v in s_ref]
        policy = dataclasses.replace(self.policy, a_hat=self.a_hat_of(z)[0])
        return ForesightController(loop, policy, foresight), var.task

    def run_foresight(
        self, h: float, z: np.ndarray, starts: np.ndarray, foresight: ForesightConfig
    ):
        """The member ``(h, z)`` under foresight from ``starts``: ``(success, stats)``."""
        ctl, task = self.controller(h, z, foresight)
        z = np.asarray(z, float)
        st = ctl.run(self.starts_for(h, z[None], starts), ctl.loop.ref.K, record_steps=True)
        ok = task.check(st.episode())[0]
        st.steps = None  # large: the caller keeps the stats
        return ok, st

    def contact_term(self, task: ClearingTask, ep) -> np.ndarray:
        """E_c (§4.2.1), m: how far the soles dip below the obstacle top where they must clear it.

        Jump: any sole beyond the riser (x > x0 − 2 cm) below the step top
        (the paper's |h − h_f|+). Vault: any sole over the box below its top
        plus 3 cm (the first term of Eq. 11, h_d = h + 3 cm). Drop-roll: none.
        """
        o = task.obstacle
        b = len(ep.end_state)
        if o is None:
            return np.zeros(b)
        soles = np.nan_to_num(ep.steps["sites"][:, :, _SOLES, :], nan=-1e3)
        x, zz = soles[..., 0], soles[..., 2]
        # the skill's own terms (terrain_runner.tasks): where a sole must clear, by how much
        terms = task.criteria.sole_clearance(x, zz, x0=o.x0, x1=o.x1, top=o.top)
        if terms is None:
            return np.zeros(b)
        where, below = terms
        return np.where(where & (zz > -100), below, 0.0).max(axis=(1, 2))
