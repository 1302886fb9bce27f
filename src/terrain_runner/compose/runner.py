"""The online runner (paper §5-§6): the character crosses a course in physics.

The runner steps one course scene (:func:`~terrain_runner.world.build.compile_scene`,
every obstacle in it) through the phases of :mod:`~terrain_runner.compose.machine`:

- **run** steps: the run family's controller (its law under its foresight) at
  θ = (ϕ, v), z from the family's Eq. 7 interpolant. At every step's start the
  runner replans: the speeds of Eq. 15 (:func:`~terrain_runner.plan.speed.plan_speeds`)
  from the stance foot's distance D to the next obstacle, the measured speed v_0
  and the clearing member's (u_h, v_h); the turn ϕ from the direction tracker
  (:func:`~terrain_runner.plan.direction.turn_for_step`). The step count n is
  held to the parity that lands the maneuver's first stance on the right foot;
- **transIn**: the last running step at the entry speed (v_in = v_h within the
  run family's speeds), its reference blended into the clearing's and its
  foresight looking into the clearing reference (§5.3, :mod:`.blend`);
- **clear**: the clearing family's member at the obstacle's height (its law
  under its recipe's foresight), from the state the run left, with its heights
  counted from the obstacle's ground (:attr:`ClosedLoop.level`). Where the
  take-off missed its planned spot by more than ``escalate_error_m``, the law runs
  under the escalated sampling (:data:`ESCALATED`) instead;
- **transOut**: the run family again, from the run reference's fragment whose
  state the clearing's end state matches best, up to the next step boundary; it
  and the next ``recovery_steps`` run steps sample as :data:`ESCALATED` does.

What is not built: the composition's own learned controllers (θ_in, M'_θin,
M'_h, S_θout of §5.1-5.2, Eq. 14) and the reference blending of §5.3. Every
phase here is a family the earlier stages learned, switched at a fragment
boundary. The report says so, and what each switch gave.

The character moves only by its own servos: every phase runs the same scene
through :class:`~terrain_runner.feedback.closedloop.ClosedLoop`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from terrain_runner.compose.machine import FINAL, Phase, View, next_phase
from terrain_runner.compose.report import CourseReport, ObstacleReport
from terrain_runner.feedback.foresight import ForesightConfig
from terrain_runner.world.course import Course

#: Speeds the runner asks of the run family are rounded to this (m/s): each
#: distinct speed builds one time-scaled member (its reference and loop).
SPEED_QUANTUM = 0.05
#: Turns likewise (°).
TURN_QUANTUM = 0.5
#: The slowest speed the runner asks of the run family (m/s): its centres reach down
#: to 2.5 m/s only turning, and straight at 2.5 m/s 2 of 6 noisy runs fell within
#: 15 cycles, at 2.75 m/s none (``scripts/compose/run_speeds.py``).
MIN_RUN_SPEED = 2.75
#: A transIn learned at height h serves obstacles within this much of h (m).
TRANSITION_REACH = 0.05
#: The sampling the runner escalates to where a learned law is off its training states
#: (:class:`RunnerConfig`): 32 candidates, σ 0.3 rad, 4 fragments of look-ahead, the
#: law's own action kept where its look-ahead costs under 5. From the run's states at
#: the switch, the re-tracked jump cleared 12 of 12 with its take-off 0.4 m nearer the
#: riser than planned, against 5 of 12 under its recipe's foresight; the run took over
#: 6 of 7 of the re-tracked drop-roll's ends for 3 cycles, against 1 of 7. Always
#: sampling did as well at 2-3 times the cost; 16 candidates held the jump but only
#: 3 of 7 ends (``scripts/compose/placement_ceiling.py``,
#: ``scripts/compose/transout_probe.py``, ``docs/composition.md``).
ESCALATED = ForesightConfig(samples=32, sigma=0.3, lookahead=4, accept=5.0, seed=0)


@dataclass(frozen=True)
class RunnerConfig:
    """The runner's settings.

    Attributes:
      skills_dir: the folder holding the skill folders (run, jump, vault, drop-roll).
      max_turn_deg: the largest turn per step the direction tracker asks for (°);
        the run family holds ±2° from 2.5 to 4 m/s (its centres, family.npz).
      lookahead_m: the direction tracker's look-ahead (m). At 4 m the turns swung
        ±2° step to step and the run fell within 120 m of flat ground; at 8 m it
        held 150 m within 1 m of the centre line (with no turning it drifted 13 m).
      max_seconds: stop after this much simulated time (s); None: twice the time
        of the course at the run family's slowest speed.
      success_height_m: a cleared obstacle leaves the pelvis at least this high
        above the ground under it.
      w_speed: Eq. 15's w_i, the weight of a step's speed change (w_u = 1). With 1 a
        0.6 m miss can cost less than the speed change that avoids it. On the jump
        re-tracked from the run (the §7 test every 1 m, 71 starts), 0.2 cut the 95th
        percentile of the take-off error from 0.44 to 0.34 m (median 0.11 m both),
        but held 58 jumps against 61: its wider arrival speeds (3.0-3.5 m/s) fell
        5 times in transOut against 1. So 1 stays (``python
        scripts/compose/planner_sweep.py``, ``docs/composition.md``).
      hold_steps: the last steps of a plan held at the entry speed v_in (Eq. 15 holds
        the last one). Holding 2 missed by 0.24 m (w_speed 0.2, the sweep above): the
        earlier steps' larger changes carry over into the held ones.
      step_memory: if > 0, the planner's step-length model l(v) is corrected by the
        mean error of this many of the last run steps' measured lengths (stance foot
        to stance foot). Off by default: on the jump placed at d = 30, 40, ... 100 m
        the take-offs came out +0.56 m (mean) and 0.53 m (median |error|) from the
        plan without it, +0.42 m and 0.68 m with 6 steps
        (``python scripts/compose/takeoff_error.py``).
      threads: simulation threads of the foresight's candidates (the batched rollout's
        ``nthread``); results are the same for every count.
      escalate: False runs every phase under its recipe's foresight: no escalated
        sampling, whatever ``escalate_error_m`` and ``recovery_steps`` say.
      escalate_error_m: where the take-off lands farther than this from the planned
        spot (m), the clear runs under ``clear_foresight`` instead of its recipe's; None:
        never. The clearing law was learned from its spot: from 0.2 m off it the
        re-tracked jump still cleared 12 of 12 under its recipe's foresight, from 0.4 m
        nearer 5 of 12.
      clear_foresight: that escalated sampling of the clear.
      recovery_steps: after a clear, the transOut segment and this many run steps more
        run under ``recovery_foresight`` instead of the run's recipe's (0: never): the
        clear hands back a state 5-10 σ from the run, where its own noisy starts are
        about 2 σ.
      recovery_foresight: that escalated sampling of the run.
    """

    skills_dir: Path = Path("skills")
    max_turn_deg: float = 2.0
    lookahead_m: float = 8.0
    max_seconds: float | None = None
    success_height_m: float = 0.6
    step_memory: int = 0
    w_speed: float = 1.0
    hold_steps: int = 1
    threads: int = 1
    escalate: bool = True
    escalate_error_m: float | None = 0.25
    clear_foresight: ForesightConfig = ESCALATED
    recovery_steps: int = 4
    recovery_foresight: ForesightConfig = ESCALATED


@dataclass
class Crossing:
    """One crossing: the report, every physics step's pose and the phase of each."""

    report: CourseReport
    dt: float
    qpos: np.ndarray
    phases: list[tuple[int, str]] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return (len(self.qpos) - 1) * self.dt


def run_speed_bounds(thetas: np.ndarray, validation: np.ndarray, accept: float):
    """(v_min, v_max): from :data:`MIN_RUN_SPEED` (or the slowest accepted centre) to
    the fastest accepted centre of the run family."""
    ok = validation >= accept
    v = thetas[ok, 1]
    return (max(float(v.min()), MIN_RUN_SPEED), float(v.max()))


def offset_z(run, z: np.ndarray, dz: np.ndarray, theta) -> np.ndarray:
    """A run family's z at θ with a learned step's offsets ``dz`` = (α, β, â...): the
    same â on both stances (:mod:`.transition`)."""
    z = np.array(z, float)
    z[-2:] += dz[:2]
    z[: run.m] += dz[2:]
    z[run.m : 2 * run.m] += dz[2:]
    return run.clip(z, theta)


def _round(x: float, q: float) -> float:
    return round(round(x / q) * q, 6)


class ClearingSkill:
    """One clearing skill's family on the course scene, and its held heights."""

    def __init__(self, folder: Path, scene, nthread: int = 1):
        from terrain_runner.loader import load_skill
        from terrain_runner.parameterize.model import FAMILY_FILE, family_model, rbf_model

        sk = load_skill(folder)
        self.family = fam = sk.family(nthread=nthread, scene=scene)
        #: whether the skill has a family (``terrain-runner parameterize``); without one
        #: it is its own controller (the family's zero z) and clears only its clip's height
        self.parameterized = (Path(folder) / FAMILY_FILE).is_file()
        if self.parameterized:
            t, Z, _ = family_model(folder, fam.dim)
        else:
            t, Z = np.array([fam.h0]), fam.zero()[None]
        self._model = rbf_model(t, Z, fam.cfg.step)
        #: the heights its family holds (:meth:`read_held`)
        self.held = self.read_held(folder) if self.parameterized else (fam.h0, fam.h0)
        self.foresight = fam.setup.foresight_config()
        self.stance0 = int(fam.ref.stance[0])
        #: the learned transIn and transOut (``terrain-runner compose``), or None
        self.transition = sk.transition("in")
        self.transition_out = sk.transition("out")

    def transin(self, h: float, phase: str = "in") -> dict | None:
        """The learned transIn (or transOut) where it was learned for this height
        (within :data:`TRANSITION_REACH`), else None: the direct switch."""
        t = self.transition if phase == "in" else self.transition_out
        if t is None or abs(float(t["height"]) - h) > TRANSITION_REACH:
            return None
        return t

    @staticmethod
    def read_held(folder: Path) -> tuple[float, float] | None:
        """The heights the family holds at its point success (``evaluate --stage
        parameterize``'s reach); ``()`` where it holds none, not even its own clip's
        height; None where that was not measured."""
        from terrain_runner.tracking import artifact

        metrics = artifact.read_skill_json(folder)["stages"]["parameterize"].get("metrics", {})
        if "reach" not in metrics:
            return None
        lo, hi = (
            metrics["reach"].get("lowest_ok_from_h0"),
            metrics["reach"].get("highest_ok_from_h0"),
        )
        return () if lo is None or hi is None else (float(lo), float(hi))

    def holds(self, h: float) -> bool | None:
        """Whether its family holds height ``h``; None where that was not measured."""
        if self.held is None:
            return None
        return bool(self.held) and self.held[0] - 1e-9 <= h <= self.held[1] + 1e-9

    def own_obstacle(self, h: float):
        """The obstacle of the skill's own world for its member at height ``h``: where its
        reference's end height above the ground is measured (:class:`ClearingTask`). The
        reference keeps the x of its own world, not the course's."""
        from terrain_runner.feedback.clearing import obstacle

        own = obstacle(self.family.base_model)
        return None if own is None else dataclasses.replace(own, top=float(h))

    def z(self, h: float) -> np.ndarray:
        return self.family.clip(self._model(h)[0])

    def uv(self, h: float) -> tuple[float, float]:
        """u_h and v_h (§4.2): the stance foot's distance to the obstacle and the speed."""
        return self.family.uv(self.z(h))


class CourseRunner:
    """Crosses one course (see the module docstring)."""

    def __init__(self, course: Course, cfg: RunnerConfig | None = None):
        from terrain_runner.loader import load_skill
        from terrain_runner.parameterize.model import family_model, plane_rbf
        from terrain_runner.plan.speed import StepLengthModel
        from terrain_runner.world.build import compile_scene, scene_obstacle_geoms

        self.course = course
        self.cfg = cfg = cfg or RunnerConfig()
        self.scene = compile_scene(course)
        run_dir = Path(cfg.skills_dir) / "run"
        self.run = run = load_skill(run_dir).family(nthread=cfg.threads, scene=self.scene)
        th, Z, val = family_model(run_dir, run.dim)
        self._run_model = plane_rbf(th, Z, (run.cfg.grid[1], run.cfg.grid[0]))
        #: the planner's speed bounds: those the run family holds (:func:`run_speed_bounds`)
        self.speed_bounds = run_speed_bounds(th, val, run.cfg.accept)
        self.step_model = StepLengthModel.from_skill(run_dir)
        self.sensor = run.member(1.0, run.ref.F).loop.sense
        self._skills: dict[str, ClearingSkill] = {}
        self._bias = 0.0  # the step-length model's running correction (m)
        self._geoms = scene_obstacle_geoms(self.scene)
        for ob in course.obstacles:  # loaded here, so that a crossing's wall time is its own
            self.skill(ob.skill)

    def skill(self, name: str) -> ClearingSkill:
        if name not in self._skills:
            self._skills[name] = ClearingSkill(
                Path(self.cfg.skills_dir) / name, self.scene, self.cfg.threads
            )
        return self._skills[name]

    # ---- levels and what the runner measures ---------------------------------
    def clear_level(self, i: int) -> float:
        """The ground the clearing skill's own world had at z = 0: the landing for a drop."""
        ob = self.course.obstacles[i]
        return self.course.landing_height(i) if ob.type == "ledge" else self.course.base_height(i)

    def start_state(self) -> np.ndarray:
        """The run reference's start, moved to x = 0 on the course's start ground."""
        s = np.array(self.run.ref.start_state, float)
        s[1] = 0.0
        s[3] += self.course.ground_height(0.0)
        return s

    def stance_foot(self, state: np.ndarray, stance: int, heading: float, level: float):
        """(x, y) of the stance ankle in the world, and the forward CoM speed (m/s)."""
        sens = self.sensor(state[None], np.array([stance]), heading, level)
        q = state[1:4]
        c, s = math.cos(heading), math.sin(heading)
        dx, dy = sens.com[0, 0] + sens.d_stance[0, 0], sens.com[0, 1] + sens.d_stance[0, 1]
        return (q[0] + c * dx - s * dy, q[1] + s * dx + c * dy), float(sens.com_vel[0, 0])

    # ---- the phases ------------------------------------------------------------
    def _run_steps(
        self, state, g, theta, n_frag, level, heading, dz=None, into=None, foresight=None
    ):
        """The run family at θ for ``n_frag`` fragments from global fragment ``g``; ``dz``:
        a learned transIn's change of the step's α, β and â (:mod:`.transition`);
        ``into``: the clearing member's loop that a transIn step blends into;
        ``foresight``: the run's sampling (None: its recipe's)."""
        run = self.run
        theta = (_round(theta[0], TURN_QUANTUM), _round(theta[1], SPEED_QUANTUM))
        z = run.clip(self._run_model(np.array(theta))[0], theta)
        if dz is not None:
            z = offset_z(run, z, dz, theta)
        ctl = run.controller(theta, z, foresight)
        loop = ctl.loop
        loop.level = level
        loop.frame_heading = run._frame0 + heading - loop.heading_rate * g
        if into is not None:  # transIn: the reference blends into the clearing's (§5.3)
            from terrain_runner.compose.blend import transin_controller

            ctl = transin_controller(ctl, into, g, n_frag)
            loop = ctl.loop
        st = ctl.run(state[None], n_frag, start_fragment=g, record_qpos=True)
        return st, loop, theta

    def _plan(self, foot, v0, g, i, heading):
        """Eq. 15 at a step boundary: (speed plan, u_h, v_h) for obstacle ``i``."""
        from terrain_runner.plan.speed import plan_on_stance

        ob = self.course.obstacles[i]
        sk = self.skill(ob.skill)
        u_h, v_h = sk.uv(ob.height)
        lo, hi = self.speed_bounds
        v_in = min(max(v_h, lo), hi)
        t = sk.transin(ob.height)
        if t is not None:  # the composition's own θ_in and take-off distance (§5.1, §6)
            u_h, v_in = float(t["u_in"]), min(max(float(t["v_in"]), lo), hi)
        v0 = min(max(v0, lo), hi)
        D = ob.x - foot[0]
        half = self.run.K // 2
        model = dataclasses.replace(self.step_model, b=self.step_model.b + self._bias)
        K, stance = self.run.K, self.run.ref.stance
        best = plan_on_stance(
            D, v0, u_h=u_h, v_in=v_in, model=model, bounds=self.speed_bounds,
            w_v=self.cfg.w_speed, hold=self.cfg.hold_steps,
            admits=lambda n: int(stance[(g + n * half) % K]) == sk.stance0,
        )  # fmt: skip
        return best, u_h, v_h

    @staticmethod
    def _clear_z(sk: ClearingSkill, h: float) -> np.ndarray:
        """The clearing member's z, with a learned transIn's M'_h offsets (Eq. 13)."""
        z = sk.z(h)
        t = sk.transin(h)
        if t is not None and "dz_clear" in t:
            z = sk.family.clip(z + t["dz_clear"])
        return z

    # ---- the crossing ------------------------------------------------------------
    def cross(self, progress=None) -> Crossing:
        from terrain_runner.feedback.clearing import ClearingTask
        from terrain_runner.feedback.distill import deviations
        from terrain_runner.feedback.foresight import ForesightController
        from terrain_runner.plan.direction import ApproachLine, turn_for_step

        t_wall = time.perf_counter()
        course, run, cfg = self.course, self.run, self.cfg
        K, half, dt = run.K, run.K // 2, float(run.ref.dt)
        max_s = cfg.max_seconds or 2.0 * (course.length - 0.0) / self.speed_bounds[0]
        obstacles = [
            ObstacleReport(
                index=i,
                type=ob.type,
                skill=ob.skill,
                x=ob.x,
                height=ob.height,
                in_range=self.skill(ob.skill).holds(ob.height),
            )  # fmt: skip
            for i, ob in enumerate(course.obstacles)
        ]
        state = run.start_states(run.guess((0.0, run.c_v)), self.start_state()[None])[0]
        q_all = [state[1 : 1 + self.scene.nq][None]]
        phases: list[tuple[int, str]] = []
        steps_log: list[dict] = []
        g, heading, nxt = 0, 0.0, 0
        level = course.ground_height(0.0)
        v_meas = v_cmd = run.c_v
        phase = Phase.RUN
        plan_n = 0
        fall = None
        physics = 0
        t_sim = 0.0
        pending: ObstacleReport | None = None
        residuals: list[float] = []
        last_step = None
        ahead = None  # (fragment, stance foot, plan) made at the end of the last phase
        clear_ctl = None  # the clearing controller the transIn step blended into
        recover = 0  # run steps left under the recovery foresight after a clear
        self._bias = 0.0

        where = state[1:3].copy()

        def record(st, name):
            nonlocal physics, t_sim, where
            q = st.qpos[0]
            ok = ~np.isnan(q).any(axis=1)
            n = int(ok.sum())
            if n:
                where = q[ok, :2].mean(axis=0)
            phases.append((sum(len(x) for x in q_all) - 1, name))
            q_all.append(q[ok])
            physics += st.sim_steps
            t_sim += n * dt
            return n, st.fall_step[0] >= 0

        while phase not in FINAL:
            x0 = float(state[1])
            ob = course.obstacles[nxt] if nxt < len(course.obstacles) else None
            # ---- choose θ for a running step ----
            if phase in (Phase.RUN, Phase.TRANS_IN):
                stance = int(run.ref.stance[g % K])
                if ahead is not None and ahead[0] == g:  # planned when the last phase ended
                    _, foot, planned = ahead
                else:
                    foot, _ = self.stance_foot(state, stance, heading, level)
                    planned = None
                ahead = None
                if last_step is not None and cfg.step_memory > 0:  # its length against l(v)
                    residuals.append(foot[0] - last_step[0] - float(self.step_model(last_step[1])))
                    del residuals[: -cfg.step_memory]
                    self._bias = float(np.clip(np.mean(residuals), -0.5, 0.5))
                if ob is not None:
                    # v_0: the speed the last step was asked for (the measured one is
                    # noisy; fed back it makes the plan chase the noise); D is measured
                    plan, u_h, v_h = planned or self._plan(foot, v_cmd, g, nxt, heading)
                    v_step = float(plan.speeds[0]) if plan is not None else v_meas
                    line = ApproachLine((ob.x, ob.y), math.radians(ob.yaw))
                else:
                    # nothing ahead: Eq. 15 keeps only its speed-change terms, so the
                    # speed stays (at the clip's own speed from the start)
                    plan, v_step = None, v_cmd
                    line = ApproachLine((0.0, 0.0), 0.0)
                # where the runner is: the pelvis's mean over the last step, not its
                # sway at the step's end (which alternates with the stance foot)
                phi = turn_for_step(
                    where, heading, line, max_turn=math.radians(cfg.max_turn_deg),
                    lookahead=cfg.lookahead_m,
                )  # fmt: skip
                dz = into = None
                if phase is Phase.TRANS_IN:
                    sk = self.skill(ob.skill)
                    t = sk.transin(ob.height)
                    if t is not None:
                        v_step, dz = float(t["v_in"]), t["dz"]
                    # the clearing controller, built once for the blend and the clear
                    clear_ctl, _ = sk.family.controller(
                        ob.height, self._clear_z(sk, ob.height), sk.foresight
                    )
                    if t is None or bool(t.get("blend", True)):
                        into = clear_ctl.loop
                fs = None
                if phase is Phase.RUN and recover > 0:  # still recovering from a clear
                    fs, recover = cfg.recovery_foresight, recover - 1
                st, loop, theta = self._run_steps(
                    state, g, (math.degrees(phi), v_step), half, level, heading, dz, into, fs
                )
                v_cmd = theta[1]
                n, fell = record(st, phase.value)
                last_step = (foot[0], theta[1]) if phase is Phase.RUN else None
                heading += math.radians(theta[0])
                steps_log.append({
                    "phase": phase.value, "t_s": round(t_sim, 4), "x_m": round(x0, 3),
                    "planned_steps": None if plan is None else plan.n,
                    "speed_mps": theta[1], "turn_deg": theta[0],
                    "sampling": "recipe" if fs is None else "escalated",
                })  # fmt: skip
                g += half
                if not fell:
                    x1 = float(st.boundary_states[0, half, 1])
                    v_meas = (x1 - x0) / (n * dt)
                    state = st.boundary_states[0, half]
            # ---- the maneuver ----
            elif phase is Phase.CLEAR:
                sk = self.skill(ob.skill)
                z = self._clear_z(sk, ob.height)
                u_h, v_h = sk.uv(ob.height)
                t = sk.transin(ob.height)
                if t is not None:
                    u_h, v_h = float(t["u_in"]), float(t["v_in"])
                foot, v_now = self.stance_foot(state, sk.stance0, heading, level)
                pending = obstacles[nxt]
                pending.planned_takeoff_distance, pending.planned_takeoff_speed = u_h, v_h
                pending.actual_takeoff_distance = ob.x - foot[0]
                pending.actual_takeoff_speed = v_now
                ctl, clear_ctl = clear_ctl, None  # built for the transIn step
                miss = pending.actual_takeoff_distance - u_h
                limit = cfg.escalate_error_m if cfg.escalate else None
                if ctl is None:
                    ctl, _ = sk.family.controller(ob.height, z, sk.foresight)
                if limit is not None and abs(miss) > limit:
                    # off the spot the clearing law was learned from: the same member
                    # and law, sampled harder
                    ctl = ForesightController(ctl.loop, ctl.policy, cfg.clear_foresight)
                    pending.escalated = True
                ctl.loop.level = self.clear_level(nxt)
                pending.handover_in_sigma = float(
                    np.linalg.norm(deviations(ctl.loop, state[None], 0))
                )
                st = ctl.run(state[None], ctl.loop.ref.K, record_steps=True)
                n, fell = record(st, f"clear {ob.skill}")
                # the skill's own task check, on this obstacle and its ground
                task = ClearingTask(
                    ob.skill, ctl.loop, geom=self._geoms[nxt][0],
                    ref_obstacle=sk.own_obstacle(ob.height),
                )  # fmt: skip
                ok, det = task.check(st.episode())
                pending.task_check = {k: bool(v[0]) for k, v in det.items()}
                steps_log.append({
                    "phase": "clear", "t_s": round(t_sim, 4), "x_m": round(x0, 3),
                    "skill": ob.skill, "height_m": ob.height,
                    "stance": int(run.ref.stance[g % K]),
                    "sampling": "escalated" if pending.escalated else "recipe",
                })  # fmt: skip
                if not fell:
                    state = st.boundary_states[0, -1]
                level = course.landing_height(nxt)
            # ---- back to the run ----
            else:  # TRANS_OUT
                loop = run.member(1.0, run.ref.F).loop
                loop.level, loop.frame_heading = level, run._frame0 + heading
                d = np.linalg.norm(
                    np.concatenate([deviations(loop, state[None], k) for k in range(K)]), axis=1
                )
                k = int(np.argmin(d))
                if pending is not None:
                    pending.handover_out_sigma = float(d[k])
                g = g + ((k - g) % K)  # the global fragment at that run phase
                n_frag = half - (k % half) + half  # to the next step boundary, and a step
                v_out, dz = min(max(v_meas, self.speed_bounds[0]), self.speed_bounds[1]), None
                t = self.skill(course.obstacles[nxt].skill).transin(
                    course.obstacles[nxt].height, "out"
                )
                if t is not None:  # the learned transOut segment (θ_out and its offsets)
                    v_out, dz = float(t["v_out"]), t["dz"]
                recover = cfg.recovery_steps if cfg.escalate else 0
                fs = cfg.recovery_foresight if recover > 0 else None
                st, loop, theta = self._run_steps(
                    state, g, (0.0, v_out), n_frag, level, heading, dz, foresight=fs
                )  # fmt: skip
                v_cmd = theta[1]
                n, fell = record(st, "transOut")
                steps_log.append({
                    "phase": "transOut", "t_s": round(t_sim, 4), "x_m": round(x0, 3),
                    "run_fragment": k, "deviation": round(float(d[k]), 3),
                    "sampling": "recipe" if fs is None else "escalated",
                })  # fmt: skip
                g += n_frag
                if not fell:
                    state = st.boundary_states[0, n_frag]
                    v_meas = (float(state[1]) - x0) / max(n * dt, 1e-9)
                if pending is not None:
                    self._judge(pending, state, fell)
                    pending = None
                    nxt += 1
            if fell:
                q = q_all[-1]
                fall = (t_sim, float(q[-1, 0]) if len(q) else x0, phase.value)
                if pending is not None:
                    pending.reason = f"fell in {phase.value}"
            x = float(state[1])
            plan_n = 0
            if not fell and nxt < len(course.obstacles) and phase in (Phase.RUN, Phase.TRANS_OUT):
                # the plan the next step starts from: the machine's n is its n
                stance = int(run.ref.stance[g % K])
                foot, _ = self.stance_foot(state, stance, heading, level)
                planned = self._plan(foot, v_cmd, g, nxt, heading)
                ahead = (g, foot, planned)
                plan_n = 0 if planned[0] is None else planned[0].n
            view = View(
                fell=fell,
                passed_end=x >= course.length,
                obstacle_ahead=nxt < len(course.obstacles),
                steps_left=plan_n,
            )
            phase = next_phase(phase, view)
            if phase not in FINAL and t_sim > max_s:
                fall = (t_sim, x, "timeout")
                phase = Phase.FELL
            if progress is not None:
                progress(min(x, course.length), course.length)

        wall = time.perf_counter() - t_wall
        report = CourseReport(
            course=course.name,
            completed=phase is Phase.DONE and all(o.success for o in obstacles),
            obstacles=obstacles,
            sim_seconds=t_sim,
            wall_seconds=wall,
            fall_time=None if fall is None else fall[0],
            fall_x=None if fall is None else fall[1],
            fall_phase=None if fall is None else fall[2],
            distance=float(state[1]),
            steps=steps_log,
            physics_steps=physics,
            controllers={
                "run": "the run family (skills/run/family.npz) under its foresight, θ = (ϕ, v) "
                f"from Eq. 7; speeds {self.speed_bounds[0]:g}-{self.speed_bounds[1]:g} m/s",
                "transIn": "the run family's last step at v_in, its foresight looking into the "
                "clearing reference (§5.3); the learned θ_in, u_in and step offsets where used",
                "clear": "the skill's height family member under its recipe's foresight, with "
                "the learned M'_h offsets where used",
                "transOut": "the run family from its best-matching fragment, with the learned "
                "θ_out and offsets where used (no S_θout, Eq. 14)",
                "learned_used": {
                    f"{ob.skill} {ob.height:g} m": {
                        "transIn": self.skill(ob.skill).transin(ob.height) is not None,
                        "transOut": self.skill(ob.skill).transin(ob.height, "out") is not None,
                    }
                    for ob in course.obstacles
                },
            },
        )
        return Crossing(report=report, dt=dt, qpos=np.concatenate(q_all, 0), phases=phases)

    def _judge(self, rep: ObstacleReport, state: np.ndarray, fell: bool) -> None:
        """Success: the skill's own task check passed (:class:`ClearingTask`, as its
        robustness harness counts it), no fall through transOut, and the pelvis past
        the obstacle and upright above the ground under it."""
        ob = self.course.obstacles[rep.index]
        q = state[1:4]
        past = ob.x_max if ob.type != "step" else ob.x
        height = float(q[2] - self.course.ground_height(float(q[0])))
        failed = [k.replace("_", " ") for k, v in rep.task_check.items() if not v]
        if failed:
            rep.success, rep.reason = False, "task check: not " + ", not ".join(failed)
        elif fell:
            rep.success, rep.reason = False, "fell in transOut"
        elif q[0] <= past:
            rep.success, rep.reason = False, f"pelvis at x {q[0]:.2f} m, not past {past:.2f} m"
        elif height < self.cfg.success_height_m:
            rep.success, rep.reason = False, f"pelvis {height:.2f} m above the ground"
        else:
            rep.success, rep.reason = True, None
