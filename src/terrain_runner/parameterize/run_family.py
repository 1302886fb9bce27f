"""The run as a family over turning ϕ per step and speed v (paper §4.1, Eq. 4).

The controller at θ = (ϕ, v) is the run controller (the guided law under one
step of sampled foresight, :mod:`terrain_runner.feedback.foresight`) with the
augmented action set of §4.1.1, the numbers ``z``:

- a_r, a_l: an offset on the law's action set, added to â_k on the
  right-stance fragments (a_r) and on the left-stance ones (a_l), both in the
  right-stance frame like the law's own output. a_r ≠ a_l is an asymmetric
  gait: the character can turn;
- α: the spatial scale of the reference (Eqs. 5–6), applied to every
  reference state and to ã: joint angles and the root height move towards
  (α < 1) or away from their cycle means, the root's tilt towards upright,
  and every velocity scales by α;
- β: the time scale of the reference: the cycle lasts β times as long;
- γ (only with ``strides:``, before α and β): the stride of the reference at
  the same cadence. The run is tracked again from its clip with the stride
  scaled (the recipe edit ``stride_scaled``) into a few *stride bases*, each
  with its own law; the member at γ runs on the reference and law linearly
  interpolated between the two bases around it (:func:`blended`). α scales
  joint amplitudes and cannot lengthen this character's stride by more than
  5 %; γ changes it by what the bases were tracked at.

The law's matrices M_k stay those of the base controller; the family changes
what they act around. A turn is the frame the controller senses in turning
by ϕ every running step (:attr:`~terrain_runner.feedback.closedloop.ClosedLoop.heading_rate`),
so the law and the foresight steer towards the turning direction.

A left turn's z mirrors to the right turn's by swapping a_r and a_l
(:func:`mirror_z`); at ϕ = 0 the control is symmetric, a_l = a_r (§4.1.2).

The Eq. 8 cost of a run from a noisy start, over ``cycles`` cycles:

E = w_t (N_d T_c − T_s) + (w_h / T_s) Σ ‖d_h − d̄_h‖ Δt
    + w_ϕ |ϕ̄ − ϕ*| + w_v |v̄ − v*| + w_f |f − f*|

with f* from (f*/c_f) = 0.2 (v*/c_v) + 0.8, c_f and c_v the clip's step
frequency and speed, and ϕ̄, v̄ the run's turn per step and speed after its
first cycle. A run *succeeds* when it does not fall; a point θ is held when
the runs that succeed also average ϕ̄ and v̄ within ``turn_tol`` and
``speed_tol`` of the targets (:meth:`RunFamily.validate`).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import FeedbackReference, perturb_states
from terrain_runner.feedback.evaluate import JOINT_SIGMA, ROOT_VEL_SIGMA
from terrain_runner.feedback.foresight import ForesightConfig, ForesightController
from terrain_runner.feedback.policy import FeedbackPolicy, role_joint
from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop
from terrain_runner.motion import quat
from terrain_runner.parameterize.family import quat_adrs, time_scaled
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.sim.simulation import split_state

#: Bounds of α, β and of each a_r, a_l entry (rad).
BOUNDS = {"alpha": (0.5, 1.5), "beta": (0.7, 1.5)}
A_BOUND = 0.3
#: CMA's per-coordinate step sizes: a_r, a_l (rad), α, β, γ.
STEP = {"a": 0.04, "alpha": 0.04, "beta": 0.04, "gamma": 0.04}


@dataclass(frozen=True)
class FamilyWeights:
    """Eq. 8's weights for the family: per s short of the cycles, per m of head sway, per degree
    of turn a step, per m/s, per step/s (the feedback stage's
    :class:`~terrain_runner.feedback.objective.RunWeights` weighs Episodes' per-cycle turns in rad)."""

    time: float = 10.0
    head: float = 5.0
    turn: float = 1.0
    speed: float = 4.0
    frequency: float = 1.0


@dataclass(frozen=True)
class RunFamilyConfig:
    """Settings of the run family and its continuation (a run recipe's ``parameterize:``).

    Attributes:
      speed, turn: the box to cover (m/s; degrees per running step).
      grid: the lattice spacing of the continuation samples (m/s, degrees):
        the RBF's axes are scaled by it, so one lattice step is one unit on each.
      trials, cycles: noisy starts a CMA candidate is scored on (fresh every
        generation) and the run cycles it is scored over.
      validation_trials, validation_cycles: fresh noisy starts and cycles that
        confirm a sample inside the walk (new starts for every sample).
      popsize, max_generations, check_every: CMA population and generations
        per sample, and how often its mean is validated.
      target, accept: validation success that ends a search (and that a
        prediction needs to be solved without one); success a sample needs.
      speed_tol, turn_tol: a run succeeds within these of v* (m/s) and ϕ* (°).
      foresight: the foresight around each member's law; None: the recipe's.
      actions: action roles added to the law's action set for z and the foresight
        (e.g. ``["stance_ankle"]``: a push-off that can lengthen the stride). The
        law's rows for them are zero; a_r, a_l and the foresight's samples cover them.
      strides: run skill folders (relative to the family's folder) tracked from
        the same clip with ``stride_scaled``, each with its own law: the stride
        bases of z's γ. The family's own folder is the base at its recipe's γ.
      seed: seeds the noise and CMA.
    """

    speed: tuple[float, float] = (2.0, 5.0)
    turn: tuple[float, float] = (-6.0, 6.0)
    grid: tuple[float, float] = (0.5, 2.0)
    trials: int = 4
    cycles: int = 3
    validation_trials: int = 12
    validation_cycles: int = 6
    popsize: int = 8
    max_generations: int = 12
    check_every: int = 4
    target: float = 0.9
    accept: float = 0.9
    speed_tol: float = 0.2
    turn_tol: float = 1.0
    weights: FamilyWeights = field(default_factory=FamilyWeights)
    foresight: dict | None = None
    actions: tuple[str, ...] = ()
    strides: tuple[str, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        for role in self.actions:
            role_joint(role)  # raises on an unknown role
        for name in ("speed", "turn", "grid"):
            lo, hi = getattr(self, name)
            if name != "grid" and not lo < hi:
                raise ValueError(f"{name} must be an interval lo < hi, got {lo, hi}")
        if min(self.grid) <= 0:
            raise ValueError(f"grid spacings must be > 0, got {self.grid}")
        if min(self.trials, self.cycles, self.validation_trials, self.validation_cycles) < 1:
            raise ValueError("trials, cycles and their validation counts must be >= 1")
        if self.cycles < 3 or self.validation_cycles < 3:
            raise ValueError(
                "cycles must be >= 3 (speed and turn are measured from one step after the first cycle)"
            )
        if self.popsize < 2 or self.max_generations < 1 or self.check_every < 1:
            raise ValueError("popsize >= 2, max_generations >= 1 and check_every >= 1 are needed")
        if not 0 < self.accept <= self.target <= 1:
            raise ValueError("need 0 < accept <= target <= 1")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("speed", "turn", "grid", "actions", "strides"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict | None) -> RunFamilyConfig:
        d = dict(d or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"unknown parameterize keys {sorted(unknown)}")
        for k in ("speed", "turn", "grid"):
            if k in d:
                d[k] = tuple(float(v) for v in d[k])
        for k in ("actions", "strides"):
            if k in d:
                d[k] = tuple(str(r) for r in d[k] or ())
        if "weights" in d:
            w = dict(d["weights"] or {})
            bad = set(w) - {f.name for f in dataclasses.fields(FamilyWeights)}
            if bad:
                raise ValueError(f"unknown weights {sorted(bad)}")
            d["weights"] = FamilyWeights(**w)
        return cls(**d)

    def lattice(self, fine: bool = False) -> list[tuple[float, float]]:
        """The (ϕ, v) grid over the box (half the spacing when ``fine``)."""
        dv, dp = self.grid
        if fine:
            dv, dp = dv / 2, dp / 2
        v = np.round(np.arange(self.speed[0], self.speed[1] + 1e-9, dv), 6)
        p = np.round(np.arange(self.turn[0], self.turn[1] + 1e-9, dp), 6)
        return [(float(a), float(b)) for b in v for a in p]


def mirror_z(z: np.ndarray, m: int) -> np.ndarray:
    """The right turn's z of a left turn's (a_r and a_l swap; §4.1.2)."""
    z = np.array(z, float)
    out = z.copy()
    out[..., :m], out[..., m : 2 * m] = z[..., m : 2 * m], z[..., :m]
    return out


def augmented(setup, policy: FeedbackPolicy, roles: tuple[str, ...]):
    """The setup and law with ``roles`` appended to the action set (§4.1.1's augmentation).

    The law's matrices get zero rows and â zero entries for the new roles, so
    the law acts as before; the new entries are what z and the foresight's
    samples move. A role already in the set is refused.
    """
    s = setup.structure
    dup = sorted(set(roles) & set(s.actions))
    if dup or len(set(roles)) != len(roles):
        raise ValueError(
            f"parameterize.actions: {dup or list(roles)} repeat the law's action set {list(s.actions)}"
        )
    structure = dataclasses.replace(s, actions=tuple(s.actions) + tuple(roles))
    extra = structure.m - s.m
    M = tuple(np.vstack([Mk, np.zeros((extra, Mk.shape[1]))]) for Mk in policy.M)
    a_hat = np.hstack([policy.a_hat, np.zeros((len(policy.a_hat), extra))])
    return (
        dataclasses.replace(setup, structure=structure),
        FeedbackPolicy(structure, M, a_hat),
    )


def recipe_gamma(folder: Path) -> float:
    """The stride scale γ of a run folder's reference: its recipe's ``stride_scaled`` edit, or 1."""
    from terrain_runner.tracking.recipe import load_recipe

    g = [
        kw.get("gamma")
        for name, kw in load_recipe(Path(folder) / "recipe.yaml").edits
        if name == "stride_scaled"
    ]
    return float(np.prod(g)) if g else 1.0


def blended(model, a: FeedbackReference, b: FeedbackReference, w: float) -> FeedbackReference:
    """``(1 − w) a + w b``: ã and the states, the root's and ball joints' quaternions renormalized.

    Both references must share K, F and the stance sequence (stride bases of one clip)."""
    if a.ctrl.shape != b.ctrl.shape or not np.array_equal(a.stance, b.stance):
        raise ValueError("stride bases must share their fragments and stance sides")
    if w == 0.0:
        return a
    ctrl = (1 - w) * a.ctrl + w * b.ctrl
    _, q, v = split_state(model, (1 - w) * a.states + w * b.states)
    _, qa, _ = split_state(model, a.states)
    _, qb, _ = split_state(model, b.states)
    for adr in quat_adrs(model):
        qa4, qb4 = qa[:, adr : adr + 4], qb[:, adr : adr + 4]
        sign = np.where((qa4 * qb4).sum(1, keepdims=True) < 0, -1.0, 1.0)
        x = (1 - w) * qa4 + w * sign * qb4
        q[:, adr : adr + 4] = x / np.linalg.norm(x, axis=1, keepdims=True)
    states = np.concatenate([a.states[:, :1], q, v], 1)
    return dataclasses.replace(a, ctrl=ctrl, states=states)


def scale_states(model, states: np.ndarray, alpha: float) -> np.ndarray:
    """Eqs. 5–6 on ``(T, nstate)`` reference states: positions about their means, velocities × α.

    h_0 and every hinge angle scale about their means; ball joints' rotations
    about their mean rotation (the angle scales, the axis stays: a SLERP with
    the mean); the root's tilt about upright (zero mean), its heading and
    horizontal position untouched.
    """
    if alpha == 1.0:
        return np.array(states, float)
    t, q, v = split_state(model, states)
    q, v = q.copy(), v * alpha
    q[:, 2] = alpha * (q[:, 2] - q[:, 2].mean()) + q[:, 2].mean()
    root = q[:, 3:7]
    heading = quat.yaw_quat(quat.yaw(root))
    tilt = quat.to_rotvec(quat.mul(quat.inv(heading), root))
    q[:, 3:7] = quat.mul(heading, quat.from_rotvec(alpha * tilt))
    for j in skeleton.JOINTS:
        a = j.qpos_adr
        if j.kind == skeleton.BALL:
            qq = q[:, a : a + 4]
            mean = quat.from_rotvec(quat.to_rotvec(qq).mean(0))
            rel = quat.to_rotvec(quat.mul(quat.inv(mean)[None], qq))
            q[:, a : a + 4] = quat.mul(mean[None], quat.from_rotvec(alpha * rel))
        else:
            x = q[:, a : a + 1]
            q[:, a : a + 1] = alpha * (x - x.mean(0)) + x.mean(0)
    return np.concatenate([t[:, None], q, v], axis=1)


@dataclass
class Member:
    """One (α, β, γ) variant's closed loop, its reference and its law."""

    loop: object
    ref: FeedbackReference
    policy: FeedbackPolicy


class RunFamily:
    """The run controller, varied over (ϕ, v) (see the module docstring)."""

    def __init__(
        self, folder: Path, cfg: RunFamilyConfig, *, nthread: int | None = None, scene=None,
        member_laws=None,
    ):  # fmt: skip
        """``scene``: an ``MjModel`` to run on instead of the skill's own course (a course
        the runner crosses, :mod:`terrain_runner.compose`); the same character.
        ``member_laws``: the recipe's :class:`~terrain_runner.parameterize.member_law.
        MemberLawConfig` (``parameterize.member_laws``), or None."""
        self.folder = Path(folder)
        self.cfg = cfg
        self.member_law_cfg = member_laws
        #: the corrections of :mod:`~terrain_runner.parameterize.member_law`, read on first use
        self._member_laws: object = None
        self._member_laws_read = False
        skill, _track, model, ref, setup = load_setup(self.folder)
        if scene is not None:
            model = scene
        if not ref.cyclic:
            raise ValueError(f"{self.folder}: a run family needs the cyclic run skill")
        policy = FeedbackPolicy.load(self.folder / POLICY_FILE, setup.structure)
        own_sets = setup.structure.to_dict()
        if cfg.actions:
            setup, policy = augmented(setup, policy, cfg.actions)
        self.skill, self.model, self.ref, self.setup = skill, model, ref, setup
        self.policy = policy
        #: the stride bases: γ, reference and law of each, ordered by γ (§ module docstring)
        self.bases: list[tuple[float, FeedbackReference, FeedbackPolicy]] = []
        #: the folder's own γ (1 without stride bases: z has no γ then)
        self.gamma0 = recipe_gamma(self.folder) if cfg.strides else 1.0
        if cfg.strides:
            self.bases.append((self.gamma0, ref, policy))
            for rel in cfg.strides:
                f = self.folder / rel
                _s, _t, _m, r_b, setup_b = load_setup(f)
                if setup_b.structure.to_dict() != own_sets:
                    raise ValueError(f"{f}: its law's action or sensory set is not the family's")
                p_b = FeedbackPolicy.load(f / POLICY_FILE, setup_b.structure)
                if cfg.actions:
                    _sb, p_b = augmented(setup_b, p_b, cfg.actions)
                self.bases.append((recipe_gamma(f), r_b, p_b))
            self.bases.sort(key=lambda b: b[0])
            gs = [b[0] for b in self.bases]
            if len(set(gs)) != len(gs):
                raise ValueError(f"parameterize.strides: two bases have the same γ ({gs})")
        fdict = cfg.foresight if cfg.foresight is not None else setup.foresight
        self.foresight = ForesightConfig.from_dict(fdict)
        self.m = setup.structure.m
        self.K = ref.K
        self.per_frag = ref.F // (setup.control_steps or ref.F)
        self.rollout = BatchRollout(model, nthread=nthread)
        self._members: dict = {}
        base = self.member(1.0, ref.F, self.gamma0)
        #: c_v (m/s) and c_f (steps/s) of Eq. 8's f* rule: the clip's speed and step rate.
        self.c_v = self._speed(ref)
        self.c_f = 2.0 / ref.duration
        self.theta0 = (0.0, round(self.c_v, 6))
        self._base_speeds = [self._speed(r) for _g, r, _p in self.bases]
        if np.any(np.diff(self._base_speeds) <= 0):
            raise ValueError(f"stride bases' speeds {self._base_speeds} do not grow with γ")
        self._frame0 = base.loop.frame_heading

    # ---- the parameter vector z -------------------------------------------
    @property
    def names(self) -> list[str]:
        return (
            [f"a_r[{i}]" for i in range(self.m)]
            + [f"a_l[{i}]" for i in range(self.m)]
            + (["gamma"] if self.bases else [])
            + ["alpha", "beta"]
        )

    @property
    def dim(self) -> int:
        return 2 * self.m + 2 + bool(self.bases)

    def gamma(self, z: np.ndarray) -> float:
        """z's stride scale γ (the folder's own when the family has no stride bases)."""
        return float(z[2 * self.m]) if self.bases else self.gamma0

    def zero(self) -> np.ndarray:
        z = np.zeros(self.dim)
        z[-2:] = 1.0
        if self.bases:
            z[2 * self.m] = self.gamma0
        return z

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = 2 * self.m
        g = [[self.bases[0][0]], [self.bases[-1][0]]] if self.bases else [[], []]
        lo = np.r_[np.full(n, -A_BOUND), g[0], BOUNDS["alpha"][0], BOUNDS["beta"][0]]
        hi = np.r_[np.full(n, A_BOUND), g[1], BOUNDS["alpha"][1], BOUNDS["beta"][1]]
        return lo, hi

    def steps(self) -> np.ndarray:
        g = [STEP["gamma"]] if self.bases else []
        return np.r_[np.full(2 * self.m, STEP["a"]), g, STEP["alpha"], STEP["beta"]]

    def free(self, theta=None) -> np.ndarray:
        """Entries of z optimized at θ: at ϕ = 0 a_l is a_r (symmetric control, §4.1.2);
        with stride bases α stays 1 (the stride comes from γ, see :meth:`clip`)."""
        f = np.ones(self.dim, bool)
        if theta is not None and abs(theta[0]) < 1e-9:
            f[self.m : 2 * self.m] = False
        if self.bases:
            f[-2] = False
        return f

    def clip(self, z: np.ndarray, theta=None) -> np.ndarray:
        lo, hi = self.bounds()
        z = np.clip(np.asarray(z, float), lo, hi)
        if self.bases:
            # α and γ both change the speed, and Eq. 8 cannot tell them apart: a walk that
            # kept α free held γ at its start and shrank α instead (to 0.75 at 3 m/s, where
            # 42-83 % of runs held). With stride bases the stride is γ's, and α stays 1.
            z = z.copy()
            z[..., -2] = 1.0
        if theta is not None and abs(theta[0]) < 1e-9:
            z = z.copy()
            z[..., self.m : 2 * self.m] = z[..., : self.m]
        return z

    def f_star(self, v: float) -> float:
        """Eq. 8's step frequency target (steps/s): (f*/c_f) = 0.2 (v*/c_v) + 0.8."""
        return self.c_f * (0.2 * v / self.c_v + 0.8)

    def guess(self, theta) -> np.ndarray:
        """A starting z from the f* rule alone: β = c_f/f*; then γ (with stride bases; α is
        1) or α (without) so that the scaled reference runs at v* = α · speed(γ) / β."""
        z = self.zero()
        beta = self.c_f / self.f_star(theta[1])
        z[-1] = beta
        if self.bases:
            gs = [b[0] for b in self.bases]
            z[2 * self.m] = float(np.interp(theta[1] * beta, self._base_speeds, gs))
        else:
            z[-2] = theta[1] * beta / self.c_v
        return self.clip(z, theta)

    def search_start(self, theta, z: np.ndarray) -> np.ndarray:
        """The family's own prior at θ, tried after the walk's prediction z and searched from
        where that fails: with stride bases, the f*-rule guess (:meth:`guess`: γ and β from
        the bases' speeds, no offsets); without them, z itself.

        The walk extrapolates z from centres that all begin at the folder's own γ: its
        offsets suit that γ and not another. Started from the prediction's γ, 10
        generations at γ's step (0.04) did not leave it, and the searches slowed the
        cadence (β up to 1.14 at 3 m/s) where a shorter stride held better; started from
        the guess's γ and β with the prediction's offsets, the search at 3.5 m/s held 10
        of 12 runs where the guess alone holds 12 of 12."""
        if not self.bases:
            return z
        return self.guess(theta)

    def frames(self, beta: float) -> int:
        F, p = self.ref.F, self.per_frag
        return max(p, int(round(beta * F / p)) * p)

    def stride_bases_record(self) -> list[dict]:
        """Each stride base's γ, folder, reference speed and the compute of its track and
        feedback stages (core-s, from its ``skill.json``): part of the family's cost."""
        from terrain_runner.tracking import artifact

        out = []
        folders = [self.folder] + [self.folder / r for r in self.cfg.strides]
        by_gamma = {recipe_gamma(f): f for f in folders}
        for (g, _r, _p), v in zip(self.bases, self._base_speeds, strict=True):
            f = by_gamma[g]
            stages = artifact.read_skill_json(f)["stages"]
            out.append(
                {
                    "gamma": g,
                    "folder": str(f.relative_to(self.folder)) if f != self.folder else ".",
                    "speed_mps": v,
                    "step_length_m": v * self.ref.duration / 2,
                    "core_seconds": {
                        k: float(stages[k]["compute"]["core_seconds"])
                        for k in ("track", "feedback")
                        if k in stages
                    },
                }
            )
        return out

    def kept_stride_ranges(self, old_strides) -> list[tuple[float, float]] | None:
        """The γ intervals where a member of the family with stride bases ``old_strides``
        (folders, as in the config) is the same in this one; None if the two are not
        comparable (an old base is gone, or the old family had no bases).

        A member at γ is interpolated between the two bases around it (:meth:`at_stride`).
        Between two neighbouring old bases with no new base inside, those two are still
        the ones around it: that interval is kept (:func:`.continuation.migrated_walk`)."""
        old = set(old_strides)
        if not old or not old <= set(self.cfg.strides):
            return None
        g_old = sorted([self.gamma0] + [recipe_gamma(self.folder / r) for r in old])
        added = [recipe_gamma(self.folder / r) for r in set(self.cfg.strides) - old]
        return [
            (lo, hi)
            for lo, hi in zip(g_old[:-1], g_old[1:], strict=True)
            if not any(lo < g < hi for g in added)
        ]

    def _speed(self, ref: FeedbackReference) -> float:
        _, q, _ = split_state(self.model, ref.states[[0, -1]])
        return float(np.linalg.norm(q[1, :2] - q[0, :2]) / ref.duration)

    # ---- members ---------------------------------------------------------------
    def at_stride(self, gamma: float) -> tuple[FeedbackReference, FeedbackPolicy]:
        """The reference and law at stride scale γ: linear between the two bases around it."""
        if not self.bases:
            return self.ref, self.policy
        gs = np.array([b[0] for b in self.bases])
        gamma = float(np.clip(gamma, gs[0], gs[-1]))
        i = int(np.clip(np.searchsorted(gs, gamma) - 1, 0, len(gs) - 2))
        w = (gamma - gs[i]) / (gs[i + 1] - gs[i])
        (_, ra, pa), (_, rb, pb) = self.bases[i], self.bases[i + 1]
        if w in (0.0, 1.0):
            return (ra, pa) if w == 0.0 else (rb, pb)
        M = tuple((1 - w) * Ma + w * Mb for Ma, Mb in zip(pa.M, pb.M, strict=True))
        law = FeedbackPolicy(pa.structure, M, (1 - w) * pa.a_hat + w * pb.a_hat)
        return blended(self.model, ra, rb, w), law

    def member(self, alpha: float, F_new: int, gamma: float | None = None) -> Member:
        gamma = self.gamma0 if gamma is None else gamma
        key = (round(float(alpha), 4), int(F_new), round(float(gamma), 3))
        if key not in self._members:
            if len(self._members) > 64:
                self._members.clear()
            r, law = self.at_stride(key[2])
            r = time_scaled(self.model, r, int(F_new))
            if key[0] != 1.0:  # ã and s̃ about their means (Eqs. 5-6)
                cm = r.ctrl.reshape(-1, r.ctrl.shape[-1]).mean(0)
                r = dataclasses.replace(
                    r,
                    ctrl=key[0] * (r.ctrl - cm) + cm,
                    states=scale_states(self.model, r.states, key[0]),
                )
            setup = self.setup
            if setup.control_steps is not None:
                setup = dataclasses.replace(setup, control_steps=int(F_new) // self.per_frag)
            loop = make_loop(self.skill, self.model, r, setup, nthread=self.rollout.nthread)
            loop.rollout = self.rollout
            self._members[key] = Member(loop, r, law)
        return self._members[key]

    def controller(
        self, theta, z: np.ndarray, foresight: ForesightConfig | None = None, *, correct=True
    ):
        """The :class:`ForesightController` of z at θ = (ϕ°, v): its loop turns at ϕ per step.

        Its law is the member's stride-base law with z's a_r, a_l added to â and, where the
        folder has them and ``correct``, the member laws' ΔM(θ), Δâ(θ)
        (:mod:`~terrain_runner.parameterize.member_law`)."""
        z = self.clip(z, theta)
        mem = self.member(z[-2], self.frames(z[-1]), self.gamma(z))
        loop = mem.loop
        loop.heading_rate = np.deg2rad(theta[0]) / (self.K / 2)
        loop.frame_heading = self._frame0
        a = np.array(mem.policy.a_hat)
        a[mem.ref.stance == 0] += z[: self.m]
        a[mem.ref.stance == 1] += z[self.m : 2 * self.m]
        policy = dataclasses.replace(mem.policy, a_hat=a)
        laws = self.member_laws if correct else None
        if laws is not None:
            from terrain_runner.parameterize.member_law import corrected

            policy = corrected(policy, *laws.at(theta))
        return ForesightController(loop, policy, foresight or self.foresight)

    @property
    def member_laws(self):
        """The folder's member laws (``member_laws.npz``), or None without them; raises
        :class:`InputError` when they were learned on another family."""
        if not self._member_laws_read:
            from terrain_runner.parameterize.member_law import MEMBER_LAWS_FILE, MemberLaws
            from terrain_runner.parameterize.model import FAMILY_FILE

            path, fam = self.folder / MEMBER_LAWS_FILE, self.folder / FAMILY_FILE
            if path.is_file() and fam.is_file():
                laws = MemberLaws.load(path)
                with np.load(fam, allow_pickle=False) as f:
                    thetas, Z = np.array(f["theta"]), np.array(f["z"])
                laws.check(path, thetas, Z, self.K, self.policy.M[0].shape)
                self._member_laws = laws
            self._member_laws_read = True
        return self._member_laws

    @member_laws.setter
    def member_laws(self, laws) -> None:
        self._member_laws, self._member_laws_read = laws, True

    def start_states(self, z: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """The base run's noisy starts moved onto z's scaled reference (its α, β start)."""
        z = np.asarray(z, float)
        mem = self.member(round(float(z[-2]), 4), self.frames(z[-1]), self.gamma(z))
        out = np.array(starts, float)
        return out + (mem.ref.start_state - self.ref.start_state)[None]

    def noisy_starts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return perturb_states(
            self.model, self.ref.start_state, n, rng,
            joint_sigma=JOINT_SIGMA, root_vel_sigma=ROOT_VEL_SIGMA,
        )  # fmt: skip

    # ---- runs and their Eq. 8 cost --------------------------------------------
    def run(self, theta, z, starts, cycles: int, *, foresight=None, record_qpos=False):
        """Run z at θ from ``starts`` for ``cycles`` cycles: ``(stats, measures)``."""
        ctl = self.controller(theta, z, foresight)
        st = ctl.run(self.start_states(z, starts), cycles * self.K, record_qpos=record_qpos)
        return st, self.measure(theta, z, ctl, st)

    def measure(self, theta, z, ctl, st) -> dict:
        """Per run: speed v̄ (m/s), turn per step ϕ̄ (°) after the first cycle, survival, cost."""
        K, loop = self.K, ctl.loop
        b = st.boundary_states
        n, G1, _ = b.shape
        _, q, _ = split_state(self.model, b.reshape(-1, b.shape[-1]))
        pos = q[:, :2].reshape(n, G1, 2)
        T_c = loop.ref.duration
        half = K // 2
        # cycle-long displacements starting at every step boundary from the first cycle on
        starts_idx = np.arange(K, G1 - K, half)
        disp = pos[:, starts_idx + K] - pos[:, starts_idx]
        speed = np.linalg.norm(disp, axis=2) / T_c
        ang = np.unwrap(np.arctan2(disp[..., 1], disp[..., 0]), axis=1)
        turn = np.rad2deg(np.diff(ang, axis=1))  # per step
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a run that fell early: all NaN
            v_bar = np.nanmean(speed, axis=1)
            p_bar = np.nanmean(turn, axis=1)
        ok = st.survived
        # head sway (d_h in the facing frame) at the fragment boundaries
        head = np.full(n, 0.0)
        T_s = st.survival_steps() * loop.ref.dt
        frames = np.array([loop.frame_at(g) for g in range(G1)])
        for i in range(n):
            good = np.flatnonzero(np.isfinite(b[i, :, 0]))
            if len(good) < 2:
                continue
            stance = loop.ref.stance[good % K]
            h = loop.sense(b[i, good], stance, frames[good]).head
            head[i] = np.linalg.norm(h - h.mean(0), axis=1).sum() * loop.ref.fragment_duration
        w = self.cfg.weights
        f = 2.0 / T_c
        v_err = np.abs(np.nan_to_num(v_bar, nan=0.0) - theta[1])
        p_err = np.abs(np.nan_to_num(p_bar, nan=0.0) - theta[0])
        cost = (
            w.time * (st.n_steps * loop.ref.dt - T_s)
            + w.head * head / np.maximum(T_s, 1e-9)
            + w.turn * p_err
            + w.speed * v_err
            + w.frequency * abs(f - self.f_star(theta[1]))
        )
        return {
            "survived": ok,
            "speed": v_bar,
            "turn": p_bar,
            "cost": cost,
            "cycles_run": T_s / T_c,
            "step_frequency": f,
        }

    def simulate(self, theta, Z: np.ndarray, starts: np.ndarray, cycles: int | None = None) -> dict:
        """Every candidate of ``Z`` from every start: ``{"ok", "cost"}`` ``(b, n)`` and the steps."""
        Z = np.atleast_2d(np.asarray(Z, float))
        cycles = cycles or self.cfg.cycles
        ok = np.zeros((len(Z), len(starts)), bool)
        cost = np.zeros(ok.shape)
        steps = 0
        for i, z in enumerate(Z):
            st, m = self.run(theta, z, starts, cycles)
            ok[i], cost[i] = m["survived"], m["cost"]
            steps += st.sim_steps
        return {"ok": ok, "cost": cost, "sim_steps": steps}

    def validate(self, theta, z: np.ndarray, starts: np.ndarray) -> tuple[float, int]:
        """How well z holds θ from ``starts`` over ``validation_cycles``, and the steps.

        The rate is the fraction of runs that do not fall, or 0 when the runs
        that stay up miss ϕ* or v* on average by more than ``turn_tol`` or
        ``speed_tol`` (a controller that runs, but at another θ, solves nothing).
        """
        st, m = self.run(theta, z, starts, self.cfg.validation_cycles)
        return self.point_rate(theta, m), st.sim_steps

    def point_rate(self, theta, m: dict) -> float:
        ok = m["survived"]
        if not ok.any():
            return 0.0
        v_err = abs(float(np.nanmean(m["speed"][ok])) - theta[1])
        p_err = abs(float(np.nanmean(m["turn"][ok])) - theta[0])
        if not (v_err <= self.cfg.speed_tol and p_err <= self.cfg.turn_tol):  # NaN fails too
            return 0.0
        return float(ok.mean())
