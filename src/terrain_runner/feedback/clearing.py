"""Feedback for the clearing skills (jump, vault, drop-roll): reference, task check, Eq. 10.

A clearing skill's reference is its whole tracked clip (no cycle). A trial
succeeds when it does the skill's task, as the tracking issue defines it, and
ends balanced and ready to run. Each skill's own criteria are its
:mod:`terrain_runner.tasks` class's ``closed_loop``:

- jump: no body but the feet touches anything, and a foot stood on the step
  top in the clip's last 0.3 s (one running step: it ends running on the step);
- vault: the hands and feet are the only bodies touching anything, a hand
  touches the box top, no other body touches the box, and it lands beyond it;
- drop-roll: at the end only the feet touch the ground (over the last 0.3 s);
- all: at the end the root is above 80 % of its reference height over the
  ground and tilted less than 25° from the reference's tilt.

The learning objective follows Eq. 10, E = w_c E_c + w_b E_b + w_p E_p: a
failed task costs ``w_task``, a fall the lost time, E_b is the end
stance-foot-to-CoM error ‖d − d̃‖ and E_p the end tilt and CoM-velocity error.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import (
    ClosedLoop,
    Episode,
    FeedbackReference,
    stance_schedule,
)
from terrain_runner.motion import quat
from terrain_runner.sim.features import SENSOR_SITES
from terrain_runner.sim.simulation import split_state
from terrain_runner.skills import SKILL_RULES
from terrain_runner.tasks import ClosedLoopEnd, JumpTask, ground_under, task_for
from terrain_runner.tracking import artifact

#: Bodies that may touch the world without it being a fall, per skill.
ALLOWED = {n: r.allowed_contacts for n, r in SKILL_RULES.items() if r.fall_height is not None}
#: Root height (m) below which a trial has fallen, per skill (the roll takes
#: the pelvis down to 8.5 cm: it is judged by how it ends).
FALL_HEIGHT = {n: r.fall_height for n, r in SKILL_RULES.items() if r.fall_height is not None}
#: The jump's last seconds in which a foot must have stood on the step top
#: (:attr:`terrain_runner.tasks.JumpTask.ON_TOP_WINDOW_S`).
ON_TOP_WINDOW_S = JumpTask.ON_TOP_WINDOW_S
_SOLES = [SENSOR_SITES.index(n) for n in ("right_toe", "right_heel", "left_toe", "left_heel")]
_HANDS = [SENSOR_SITES.index(n) for n in ("right_wrist", "left_wrist")]


def clearing_reference(folder, *, F: int, dt: float) -> FeedbackReference:
    """The whole tracked clip of a clearing skill as the policy's reference."""
    arrays = artifact.load_tracking(folder)
    ctrl = arrays["ctrl"]
    K = len(ctrl) // F
    t = arrays["start_state"][0] + dt * np.arange(K * F + 1)
    states = np.concatenate(
        [t[:, None], arrays["sim_qpos"][: K * F + 1], arrays["sim_qvel"][: K * F + 1]], axis=1
    )
    stance = stance_schedule(arrays["sim_contacts"], K, F)
    return FeedbackReference(
        ctrl[: K * F].reshape(K, F, -1), states, stance, np.zeros(K, int), False, dt
    )


@dataclass(frozen=True)
class Obstacle:
    """The skill's obstacle in the scene: x range (m) and top height (m)."""

    x0: float
    x1: float
    top: float
    geom: int


def obstacle(model: mujoco.MjModel, geom: int | None = None) -> Obstacle | None:
    """The obstacle box of geom ``geom``; None: the scene's first ``obstacle_*`` geom."""
    for i in range(model.ngeom) if geom is None else (geom,):
        name = model.geom(i).name
        if name.startswith("obstacle_"):
            pos, size = model.geom_pos[i], model.geom_size[i]
            return Obstacle(pos[0] - size[0], pos[0] + size[0], pos[2] + size[2], i)
    return None


class ClearingTask:
    """Task success and the Eq. 10 objective of one clearing skill, batched."""

    needs_steps = True  # the learner records per-step contacts for it

    def __init__(
        self,
        skill: str,
        loop: ClosedLoop,
        *,
        w_task: float = 10.0,
        w_time: float = 10.0,
        w_balance: float = 2.0,
        w_pose: float = 1.0,
        w_action: float = 1.0,
        geom: int | None = None,
        ref_obstacle: Obstacle | None = None,
    ):
        """``geom``: the obstacle's geom on a course with several (default: the first);
        heights count from ``loop.level``, the ground the skill's own world had at 0.
        ``ref_obstacle``: the obstacle of the reference's own world, at z = 0 ground,
        where the reference's end height above its ground is measured; None: this
        scene's. On a course the reference's x is not the course's (the runner)."""
        self.skill = skill
        self.criteria = task_for(skill)  # the skill's task criteria
        self.loop = loop
        self.model = loop.model
        self.obstacle = obstacle(loop.model, geom)
        self.w = (w_task, w_time, w_balance, w_pose, w_action)
        ref = loop.ref
        end = ref.states[-1][None]
        self.ref_end = loop.sense(end, ref.stance[-1:], None)
        _, q, _ = split_state(self.model, end)
        if ref_obstacle is None:
            ground = self._ground(q[0, 0])
        else:
            o = ref_obstacle
            ground = ground_under(SKILL_RULES[skill], q[0, 0], x0=o.x0, x1=o.x1, top=o.top)
        self.ref_end_height = float(q[0, 2] - ground)
        self.ref_end_tilt = quat.to_rotvec(self._tilt(q[:, 3:7]))[0]

    def _ground(self, x: float | np.ndarray) -> np.ndarray:
        """Height (m) of the ground under ``x``: the skill's rules say which (:func:`ground_under`)."""
        x = np.asarray(x, float)
        o = self.obstacle
        level = getattr(self.loop, "level", 0.0)
        if o is None:
            return np.full_like(x, level)
        rules = SKILL_RULES[self.skill]
        return level + ground_under(rules, x, x0=o.x0, x1=o.x1, top=o.top - level)

    @staticmethod
    def _tilt(q: np.ndarray) -> np.ndarray:
        return quat.mul(quat.inv(quat.yaw_quat(quat.yaw(q))), q)

    def n_fragments(self, goal: int = 1) -> int:
        return self.loop.ref.K

    def check(self, ep: Episode) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(b,)`` success, and the per-criterion details."""
        st = ep.steps
        alive = ep.survived
        _, q, _ = split_state(self.model, ep.end_state)
        height = q[:, 2] - self._ground(q[:, 0])
        tilt = quat.to_rotvec(self._tilt(q[:, 3:7]))
        tilt_err = np.degrees(np.linalg.norm(tilt - self.ref_end_tilt, axis=1))
        ready = (height > 0.8 * self.ref_end_height) & (tilt_err < 25.0)
        d = {"no_fall": alive, "upright_at_end": ready}
        o = self.obstacle
        end = ClosedLoopEnd(
            contacts=st["contacts"],
            sole_z=st["sites"][:, :, _SOLES, 2],
            hand_z=st["sites"][:, :, _HANDS, 2],
            box_touch=self._box_touch(ep) if self.criteria.needs_box_touch else None,
            end_x=q[:, 0],
            ok=alive & ready,
            dt=self.loop.ref.dt,
            x0=None if o is None else o.x0,
            x1=None if o is None else o.x1,
            top=None if o is None else o.top,
        )
        ok, more = self.criteria.closed_loop(end)
        d.update(more)
        return ok, d

    def _box_touch(self, ep: Episode) -> np.ndarray:
        """``(b, S, nbody)`` touches of the vault box, from its per-body touch sensors."""
        m = self.model
        out = np.zeros(ep.steps["contacts"].shape, bool)
        for i, b in enumerate(skeleton.BODY_NAMES):
            for k in range(m.nsensor):
                name = m.sensor(k).name
                if name.startswith("touch_") and name.endswith("_" + b):
                    adr = m.sensor_adr[k]
                    out[:, :, i] |= np.nan_to_num(ep.steps["sensordata"][:, :, adr]) > 0
        return out

    def __call__(self, ep: Episode, goal: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 10 cost ``(b,)`` and progress ``(b,)`` (1 for a success)."""
        w_task, w_time, w_bal, w_pose, w_act = self.w
        ok, _ = self.check(ep)
        ref = self.loop.ref
        T = ref.K * ref.F
        lost = (T - ep.survival_steps()) * ref.dt
        _, q, _ = split_state(self.model, ep.end_state)
        stance = np.full(len(q), ref.stance[-1])
        sens = self.loop.sense(ep.end_state, stance, None)
        e_b = np.linalg.norm(sens.d_stance - self.ref_end.d_stance, axis=1)
        tilt = quat.to_rotvec(self._tilt(q[:, 3:7]))
        e_p = np.linalg.norm(tilt - self.ref_end_tilt, axis=1) + 0.3 * np.linalg.norm(
            sens.com_vel - self.ref_end.com_vel, axis=1
        )
        cost = w_task * (~ok) + w_time * lost + w_bal * e_b + w_pose * e_p + w_act * ep.action_size
        return cost, ok.astype(float)
