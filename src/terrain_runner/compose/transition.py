"""The transIn composition of one clearing skill (paper §5.1-5.2, Eq. 12), as a problem.

A trial, as in §5.2: the character runs one step at θ_in = (0°, v_in) from a
perturbed running state, runs the transIn step, then clears the obstacle, and
the trial's cost is the clearing skill's own Eq. 10 cost
(:class:`~terrain_runner.feedback.clearing.ClearingTask`), which measures its success.

The free parameters x (each in units of its natural step, :data:`SCALE`):

- ``v_in``: the entry speed, from the member's v_h clipped to the run family's
  speeds (θ_in of §5.1; zero turning);
- ``du``: the change of the take-off distance the planner aims for, u_in = u_h + du;
- ``alpha, beta``: the transIn step's time-scaling of the run reference (the run
  family's own α, β, §4.1);
- ``a[0..m)``: the transIn step's action offsets â (symmetric, both stances):
  the affine part of M'_θin (Eq. 12). The gain matrix M stays the run's;
- ``c[0..m)``: the clearing member's â_h offsets on its last knot (the landing
  half of the maneuver): the affine part of M'_h (Eq. 13).

The transIn step's reference is blended into the clearing's (§5.3,
:mod:`~terrain_runner.compose.blend`) where ``blend`` is set.

The perturbed running states are the run family's noisy starts run for two steps
at the clip's speed; each trial moves them along x so that the transIn step
starts where the planner would start it (the stance foot l(v_in) + u_in before
the obstacle), so the trial measures the transition, not the approach.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: Natural step of each free parameter (x = 1 is one step).
SCALE = {"v_in": 0.3, "du": 0.2, "alpha": 0.05, "beta": 0.05, "a": 0.1}
#: Where the obstacle stands in a trial's scene (m).
OBSTACLE_X = 12.0


class _RunSteps:
    """The run family on a problem's scene, and its z at θ = (0°, v) (the paper enters
    and leaves a maneuver running straight, §5.1), with a learned step's offsets."""

    def _load_run(self, skills_dir: Path, scene) -> None:
        from terrain_runner.compose.runner import run_speed_bounds
        from terrain_runner.parameterize.model import family_model, plane_rbf
        from terrain_runner.parameterize.train import load_family

        self.run = run = load_family(skills_dir / "run", nthread=1, scene=scene)
        th, Z, val = family_model(skills_dir / "run", run.dim)
        self._run_model = plane_rbf(th, Z, (run.cfg.grid[1], run.cfg.grid[0]))
        self.speed_bounds = run_speed_bounds(th, val, run.cfg.accept)
        self.m = run.m

    def step_z(self, v: float, dz: np.ndarray | None = None) -> tuple[tuple, np.ndarray]:
        """(θ, z) of a straight run step at ``v``; with ``dz``, the step's offsets."""
        from terrain_runner.compose.runner import SPEED_QUANTUM, _round, offset_z

        run = self.run
        theta = (0.0, _round(v, SPEED_QUANTUM))
        z = run.clip(self._run_model(np.array(theta))[0], theta)
        return theta, (z if dz is None else offset_z(run, z, dz, theta))


@dataclass(frozen=True)
class TransitionConfig:
    """A transIn problem's settings (the recipe's ``compose:`` section).

    Attributes:
      height: the obstacle height (m); None: the skill's clip height.
      starts: perturbed running states each candidate is scored on.
      seed: the noise of those states.
      blend: the transIn step's reference blends into the clearing's (§5.3,
        :mod:`~terrain_runner.compose.blend`); False: the run's own.
      placement_sigma: each running state's transIn starts this far (m, a normal
        draw fixed per state) from the planner's spot: the runner's take-offs land
        0.5 m from the plan (median, ``scripts/compose/takeoff_error.py``).
    """

    height: float | None = None
    starts: int = 8
    seed: int = 0
    blend: bool = True
    placement_sigma: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


class Transition(_RunSteps):
    """The transIn problem of one skill at one height (module docstring)."""

    def __init__(self, skills_dir: Path, skill: str, cfg: TransitionConfig | None = None):
        from terrain_runner.compose.runner import ClearingSkill
        from terrain_runner.parameterize.train import load_family
        from terrain_runner.plan.speed import StepLengthModel
        from terrain_runner.world.build import compile_scene
        from terrain_runner.world.course import single_obstacle_course

        self.cfg = cfg = cfg or TransitionConfig()
        skills_dir = Path(skills_dir)
        # the skill's clip height, from its family (loaded once on its own scene first)
        h = cfg.height
        if h is None:
            h = load_family(skills_dir / skill, nthread=1).h0
        self.h = float(h)
        self.course = single_obstacle_course(skill, self.h, x=OBSTACLE_X)
        self.scene = compile_scene(self.course)
        self._load_run(skills_dir, self.scene)
        self.step_model = StepLengthModel.from_skill(skills_dir / "run")
        self.skill = ClearingSkill(skills_dir / skill, self.scene)
        self.u_h, self.v_h = self.skill.uv(self.h)
        self.run_level = self.course.ground_height(0.0)
        self.clear_level = 0.0  # the skill's own world: a drop lands on z = 0
        fam = self.skill.family
        #: the clearing z's entries M'_h moves: its last knot's â_h (the landing half)
        self.clear_index = np.arange((fam.cfg.knots - 1) * fam.m, fam.cfg.knots * fam.m)
        self.names = (
            ["v_in", "du", "alpha", "beta"]
            + [f"a[{i}]" for i in range(self.m)]
            + [f"c[{i}]" for i in range(len(self.clear_index))]
        )
        self.scale = np.r_[
            SCALE["v_in"], SCALE["du"], SCALE["alpha"], SCALE["beta"],
            np.full(self.m, SCALE["a"]), np.full(len(self.clear_index), SCALE["a"]),
        ]  # fmt: skip
        rng = np.random.default_rng(cfg.seed)
        self.starts = self._running_states(cfg.starts, rng)
        self.placement = cfg.placement_sigma * rng.standard_normal(len(self.starts))

    @property
    def dim(self) -> int:
        return len(self.names)

    def _running_states(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Noisy run starts after two steps at the clip's speed (fragment K, stance 1)."""
        run = self.run
        theta, z = self.step_z(run.c_v)
        ctl = run.controller(theta, z)
        ctl.loop.level = self.run_level
        s = run.noisy_starts(n, rng)
        s[:, 3] += self.run_level
        st = ctl.run(run.start_states(z, s), run.K)
        keep = st.survived
        return st.boundary_states[keep, run.K]

    # ---- x -> the controllers -------------------------------------------------
    def decode(self, x: np.ndarray) -> dict:
        """The parameters in their units: v_in (m/s), u_in (m), the transIn z."""
        x = np.asarray(x, float) * self.scale
        lo, hi = self.speed_bounds
        v_in = float(np.clip(np.clip(self.v_h, lo, hi) + x[0], lo, hi))
        dz_clear = np.zeros(self.skill.family.dim)
        dz_clear[self.clear_index] = x[4 + self.m :]
        return {
            "v_in": v_in, "u_in": float(self.u_h + x[1]), "dz": x[2 : 4 + self.m],
            "dz_clear": dz_clear,
        }  # fmt: skip

    def clear_z(self, dz_clear: np.ndarray) -> np.ndarray:
        """The clearing member's z with M'_h's offsets (Eq. 13's affine part)."""
        return self.skill.family.clip(self.skill.z(self.h) + dz_clear)

    # ---- one candidate ----------------------------------------------------------
    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(b,)`` Eq. 10 costs and successes of candidate ``x`` over the running states."""
        from terrain_runner.compose.blend import transin_controller
        from terrain_runner.feedback.clearing import ClearingTask

        p = self.decode(x)
        run, K, half = self.run, self.run.K, self.run.K // 2
        theta_in, z_in = self.step_z(p["v_in"])
        # one step at θ_in
        ctl = run.controller(theta_in, z_in)
        ctl.loop.level = self.run_level
        st = ctl.run(self.starts, half, start_fragment=K)
        s = st.boundary_states[:, half]
        b = len(s)
        cost = np.full(b, 100.0)
        ok = np.zeros(b, bool)
        alive = st.survived
        if not alive.any():
            return cost, ok
        # move each run so that the transIn step starts where the planner starts it
        s = s[alive].copy()
        stance = int(run.ref.stance[(K + half) % K])
        sens = ctl.loop.sense(s, np.full(len(s), stance), ctl.loop.frame_heading, self.run_level)
        foot = s[:, 1] + sens.com[:, 0] + sens.d_stance[:, 0]
        want = OBSTACLE_X - float(self.step_model(p["v_in"])) - p["u_in"]
        s[:, 1] += want - foot + self.placement[alive]
        theta, z = self.step_z(p["v_in"], p["dz"])
        zc = self.clear_z(p["dz_clear"])
        c_ctl, _ = self.skill.family.controller(self.h, zc, self.skill.foresight)
        c_ctl.loop.level = self.clear_level
        ctl = run.controller(theta, z)
        ctl.loop.level = self.run_level
        if self.cfg.blend:
            ctl = transin_controller(ctl, c_ctl.loop, K + half, half)
        st2 = ctl.run(s, half, start_fragment=K + half)
        up = st2.survived
        ids = np.flatnonzero(alive)[up]
        if len(ids) == 0:
            return cost, ok
        st3 = c_ctl.run(st2.boundary_states[up, half], c_ctl.loop.ref.K, record_steps=True)
        task = ClearingTask(self.skill.family.skill, c_ctl.loop)
        c, _ = task(st3.episode())
        good, self.last_check = task.check(st3.episode())
        #: the clearing's end states that passed the task check (for a transOut search)
        self.last_ends = st3.boundary_states[good, -1]
        cost[ids] = c
        ok[ids] = good
        return cost, ok


@dataclass(frozen=True)
class TransOutConfig:
    """A transOut problem's settings (the recipe's ``compose: {out: ...}``).

    Attributes:
      starts: the clearing maneuver's noisy starts whose end states (those that pass
        its task check) the transOut is scored from.
      cycles: run cycles after the transOut segment that the run must hold.
      seed: the noise of those starts.
      from_runs: the clearing ends come instead from ``starts`` perturbed running
        states through the skill's transIn (its learned one where there is one,
        the placement off by ``entry_placement_sigma``, as in the runner): the
        paper's second round, from the states composition really meets (§5.2).
    """

    starts: int = 8
    cycles: int = 2
    seed: int = 0
    from_runs: bool = False
    entry_placement_sigma: float = 0.4

    def to_dict(self) -> dict:
        return asdict(self)


class TransOut(_RunSteps):
    """The transOut of one skill (§5.2): from the clearing's end back to the run.

    The segment runs the run family from the run reference's fragment that the
    end state matches best up to the next step boundary and one step more, at
    θ_out = (0°, v_out) with the segment's own α, β and â offsets (x: ``v_out``,
    ``alpha``, ``beta``, ``a[0..m)``, in :data:`SCALE` steps); then the plain run
    family at θ_out must hold ``cycles`` cycles. The cost is Eq. 14's first and
    third terms: the time lost to a fall (×10) and the end state's distance to
    the run reference (×0.1). The paper learns a SIMBICON-style S_θout here; this
    is the run family's own controller with a learned offset instead.
    """

    def __init__(self, skills_dir: Path, skill: str, cfg: TransOutConfig | None = None):
        from terrain_runner.compose.runner import ClearingSkill

        self.cfg = cfg = cfg or TransOutConfig()
        skills_dir = Path(skills_dir)
        if cfg.from_runs:
            from terrain_runner.compose.artifact import load_transition

            tr = Transition(
                skills_dir, skill,
                TransitionConfig(
                    starts=cfg.starts, seed=cfg.seed, placement_sigma=cfg.entry_placement_sigma
                ),
            )  # fmt: skip
            learned = load_transition(skills_dir / skill, "in")
            x = np.zeros(tr.dim)
            if learned is not None and len(learned["x"]) == tr.dim:
                x = learned["x"]
            _, ok = tr.evaluate(x)
            self.h, self.scene = tr.h, tr.scene
            self.landing = float(tr.course.landing_height(0))
            self.ends = tr.last_ends
        else:
            sk = ClearingSkill(skills_dir / skill, None)
            fam = sk.family
            self.h = float(fam.h0)
            self.scene = fam.model_at(self.h)
            self.landing = float(fam.course.landing_height(0))
            ok, st = fam.run_foresight(
                self.h, sk.z(self.h),
                fam.noisy_starts(cfg.starts, np.random.default_rng(cfg.seed)), sk.foresight,
            )  # fmt: skip
            self.ends = st.boundary_states[ok, -1]
        self.clear_success = float(np.mean(ok))
        self._load_run(skills_dir, self.scene)
        run = self.run
        self.names = ["v_out", "alpha", "beta"] + [f"a[{i}]" for i in range(self.m)]
        self.scale = np.r_[
            SCALE["v_in"], SCALE["alpha"], SCALE["beta"], np.full(self.m, SCALE["a"])
        ]
        # the clearing's end speed: θ_out's speed before x moves it (§5.2)
        q = self.ends[:, 1 + self.scene.nq : 1 + self.scene.nq + 1]
        self.v_end = float(np.clip(np.mean(q) if len(q) else run.c_v, *self.speed_bounds))
        self.match = [self._match(s) for s in self.ends]

    @property
    def dim(self) -> int:
        return len(self.names)

    def _match(self, s: np.ndarray) -> int:
        from terrain_runner.feedback.distill import deviations

        loop = self.run.member(1.0, self.run.ref.F).loop
        loop.level = self.landing
        d = [np.linalg.norm(deviations(loop, s[None], k)) for k in range(self.run.K)]
        return int(np.argmin(d))

    def decode(self, x: np.ndarray) -> dict:
        x = np.asarray(x, float) * self.scale
        lo, hi = self.speed_bounds
        return {"v_out": float(np.clip(self.v_end + x[0], lo, hi)), "dz": x[1:]}

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(b,)`` costs and whether each run held, over the clearing's end states."""
        from terrain_runner.feedback.distill import deviations

        p = self.decode(x)
        run, K, half = self.run, self.run.K, self.run.K // 2
        theta, z = self.step_z(p["v_out"], p["dz"])
        theta0, z0 = self.step_z(p["v_out"])
        b = len(self.ends)
        cost, held = np.zeros(b), np.zeros(b, bool)
        T = self.cfg.cycles * K * run.ref.F * run.ref.dt
        for i, (s, k) in enumerate(zip(self.ends, self.match, strict=True)):
            n_seg = half - (k % half) + half
            ctl = run.controller(theta, z)
            ctl.loop.level = self.landing
            st = ctl.run(s[None], n_seg, start_fragment=k)
            if not st.survived[0]:
                cost[i] = 10.0 * (T + 1.0)
                continue
            ctl2 = run.controller(theta0, z0)
            ctl2.loop.level = self.landing
            g = k + n_seg
            st2 = ctl2.run(st.boundary_states[:, n_seg], self.cfg.cycles * K, start_fragment=g)
            lost = (st2.n_steps - st2.survival_steps()[0]) * run.ref.dt
            cost[i] = 10.0 * lost
            if st2.survived[0]:
                held[i] = True
                e = st2.boundary_states[0, -1][None]
                cost[i] += 0.1 * float(
                    np.linalg.norm(deviations(ctl2.loop, e, g + self.cfg.cycles * K))
                )
        return cost, held
