"""What each clearing skill's task is: its task checks, in one place per skill.

A clearing skill (jump, vault, drop-roll) succeeds when it does its job on
its obstacle. Each has one class here holding its task criteria as named
functions of plain arrays (contacts, site heights, the root's end, the
obstacle box); :data:`TASKS` looks a skill's up by its name. The stages that
judge a trial call them instead of testing the skill's name:

- the tracking check (:func:`terrain_runner.tracking.evaluate.task_success`)
  judges one re-simulated clip from its sampled ``(body, geom, z)`` contacts,
  as :meth:`~JumpTask.track` (a :class:`TrackedClip`);
- the closed-loop check (:class:`terrain_runner.feedback.clearing.ClearingTask`)
  judges a batch of trials from their per-step records, as
  :meth:`~JumpTask.closed_loop` (a :class:`ClosedLoopEnd`);
- the height family's contact term E_c (§4.2.1,
  :meth:`terrain_runner.parameterize.family.HeightFamily.contact_term`) is
  :meth:`~JumpTask.sole_clearance`.

The tracking and the closed-loop checks test the same things with their own
numbers (a contact's height against a sole site's, a window in contact
samples against one in seconds): each is its own named criterion here, so
that the difference is seen in one place, and neither is changed.

The run is cyclic: its task is only not to fall (``SkillRules.cyclic``), so it
has no class here. Which ground lies under a point and whether the skill
starts on its obstacle are plain data of its rules
(``SkillRules.lands_on_obstacle``, ``SkillRules.starts_on_obstacle``), read by
:func:`ground_under`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.skills import SkillRules

_FOOT_IDX = [skeleton.BODY_NAMES.index(b) for b in skeleton.FOOT_BODIES]
_HAND_IDX = [skeleton.BODY_NAMES.index(b) for b in skeleton.HAND_BODIES]
_NOT_HAND_IDX = [i for i, b in enumerate(skeleton.BODY_NAMES) if b not in skeleton.HAND_BODIES]
_NOT_FOOT_IDX = [i for i, b in enumerate(skeleton.BODY_NAMES) if b not in skeleton.FOOT_BODIES]


@dataclass(frozen=True)
class TrackedClip:
    """What the tracking check reads of one re-simulated clip.

    Attributes:
      touches: per contact sample (every ``sample_dt`` s), the set of
        ``(body, world geom name, contact height (m))`` touches.
      obstacle_geoms: names of the geoms of the skill's obstacle type.
      top: their highest top (m); None without any.
      far: their farthest x (m); 0 without any.
      end_x: the root's x at the end (m).
      end_height: the root's height over the ground below it at the end (m).
      standing: the root height over the ground (m) above which it stands.
      fell: whether the clip fell.
      sample_dt: seconds between contact samples.
    """

    touches: list[set]
    obstacle_geoms: list[str]
    top: float | None
    far: float
    end_x: float
    end_height: float
    standing: float
    fell: bool
    sample_dt: float


@dataclass(frozen=True)
class ClosedLoopEnd:
    """What the closed-loop check reads of a batch of ``b`` trials of ``S`` steps.

    Attributes:
      contacts: ``(b, S, nbody)`` whether each body touches anything.
      sole_z: ``(b, S, 4)`` heights (m) of the toe and heel sites.
      hand_z: ``(b, S, 2)`` heights (m) of the wrist sites.
      box_touch: ``(b, S, nbody)`` whether each body touches the obstacle
        box (its touch sensors); None where the task does not read it.
      end_x: ``(b,)`` root x at the end (m).
      ok: ``(b,)`` the criteria every skill shares (no fall, upright at end).
      dt: seconds per step.
      x0, x1, top: the obstacle's x range and top (m); None without one.
    """

    contacts: np.ndarray
    sole_z: np.ndarray
    hand_z: np.ndarray
    box_touch: np.ndarray | None
    end_x: np.ndarray
    ok: np.ndarray
    dt: float
    x0: float | None
    x1: float | None
    top: float | None


class JumpTask:
    """The jump (§3): run up onto the step and on."""

    name = "jump"
    needs_box_touch = False
    #: Tracking: the last share of the contact samples in which a foot contact
    #: must sit at the step top, and how near (m).
    TRACK_ON_TOP_SHARE = 20
    TRACK_ON_TOP_TOL = 0.03
    #: Closed loop: the last seconds in which a foot must have stood on the
    #: step top: one running step (the clip ends running on the step, so its
    #: last 0.1 s may be a flight phase; on a lower or higher step than the
    #: clip's the flight falls earlier or later), and how near a sole (m).
    ON_TOP_WINDOW_S = 0.3
    ON_TOP_SOLE_TOL = 0.04

    @classmethod
    def feet_on_step_top_contacts(cls, c: TrackedClip) -> bool:
        """Tracking: a foot touches a step geom at its top (±3 cm) in the clip's last 1/20."""
        last = c.touches[-max(1, len(c.touches) // cls.TRACK_ON_TOP_SHARE) :]
        return any(
            b in skeleton.FOOT_BODIES
            and g in c.obstacle_geoms
            and abs(z - c.top) < cls.TRACK_ON_TOP_TOL
            for s in last
            for b, g, z in s
        )

    @classmethod
    def foot_on_step_top_sites(cls, e: ClosedLoopEnd) -> np.ndarray:
        """Closed loop ``(b,)``: a sole within 4 cm of the step top, a foot touching, in the last 0.3 s."""
        S = e.sole_z.shape[1]
        last = max(1, int(round(cls.ON_TOP_WINDOW_S / e.dt)))
        soles = e.sole_z[:, S - last :]
        feet_down = e.contacts[:, S - last :][:, :, _FOOT_IDX].any(-1)
        on_top = (np.abs(soles - e.top) < cls.ON_TOP_SOLE_TOL).any(-1) & feet_down
        return on_top.any(1)

    @classmethod
    def track(cls, c: TrackedClip) -> tuple[bool, dict]:
        on_top = cls.feet_on_step_top_contacts(c)
        return not c.fell and on_top, {"step_top_m": c.top, "feet_on_step_top_at_end": on_top}

    @classmethod
    def closed_loop(cls, e: ClosedLoopEnd) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        d = {"foot_on_step_top": cls.foot_on_step_top_sites(e)}
        return e.ok & d["foot_on_step_top"], d

    @staticmethod
    def sole_clearance(x, z, *, x0: float, x1: float, top: float):
        """E_c's terms: any sole beyond the riser (x > x0 − 2 cm) below the step top (|h − h_f|+)."""
        return x > x0 - 0.02, np.clip(top - 0.01 - z, 0.0, 0.3)


class VaultTask:
    """The vault (§3): a hand on the box top, nothing else on it, land beyond it."""

    name = "vault"
    needs_box_touch = True
    #: Tracking: how near the box top (m) a hand contact must be.
    TRACK_HAND_TOL = 0.03
    #: Tracking: the last share of the contact samples in which a foot must
    #: touch the ground beyond the box.
    TRACK_LANDED_SHARE = 5
    #: Closed loop: how far below the box top (m) a touching wrist may be.
    HAND_BELOW_TOP = 0.1

    @classmethod
    def hand_on_box_top_contacts(cls, c: TrackedClip) -> tuple[bool, list[str]]:
        """Tracking: a hand contact on the box at its top (±3 cm); the other bodies on the box."""
        on_box = {(b, z) for s in c.touches for b, g, z in s if g in c.obstacle_geoms}
        hand_on_top = any(
            b in skeleton.HAND_BODIES and abs(z - c.top) < cls.TRACK_HAND_TOL for b, z in on_box
        )
        others = sorted({b for b, _ in on_box if b not in skeleton.HAND_BODIES})
        return hand_on_top, others

    @classmethod
    def landed_beyond_box_contacts(cls, c: TrackedClip) -> bool:
        """Tracking: the root ends beyond the box, a foot on the ground in the clip's last fifth."""
        return bool(c.end_x > c.far) and any(
            b in skeleton.FOOT_BODIES and g not in c.obstacle_geoms
            for s in c.touches[-max(1, len(c.touches) // cls.TRACK_LANDED_SHARE) :]
            for b, g, _ in s
        )

    @classmethod
    def hand_on_box_sensors(cls, e: ClosedLoopEnd) -> np.ndarray:
        """Closed loop ``(b,)``: a hand touches the box with its wrist above the top − 10 cm."""
        hands = e.box_touch[:, :, _HAND_IDX].any(-1)
        hand_z = e.hand_z.min(-1)
        return (hands & (hand_z > e.top - cls.HAND_BELOW_TOP)).any(1)

    @staticmethod
    def nothing_else_on_box_sensors(e: ClosedLoopEnd) -> np.ndarray:
        """Closed loop ``(b,)``: no body but the hands ever touches the box."""
        return ~e.box_touch[:, :, _NOT_HAND_IDX].any((1, 2))

    @staticmethod
    def landed_beyond_box_root(e: ClosedLoopEnd) -> np.ndarray:
        """Closed loop ``(b,)``: the root ends beyond the box's far side."""
        return e.end_x > e.x1

    @classmethod
    def track(cls, c: TrackedClip) -> tuple[bool, dict]:
        hand_on_top, others = cls.hand_on_box_top_contacts(c)
        upright = c.end_height > c.standing
        landed = cls.landed_beyond_box_contacts(c)
        details = {
            "box_top_m": c.top,
            "hand_on_box_top": hand_on_top,
            "other_bodies_on_box": others,
            "landed_beyond_box": landed,
            "upright_at_end": upright,
        }
        ok = not c.fell and hand_on_top and not others and landed and upright
        return ok, details

    @classmethod
    def closed_loop(cls, e: ClosedLoopEnd) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        d = {
            "hand_on_box": cls.hand_on_box_sensors(e),
            "nothing_else_on_box": cls.nothing_else_on_box_sensors(e),
            "landed_beyond_box": cls.landed_beyond_box_root(e),
        }
        return e.ok & d["hand_on_box"] & d["nothing_else_on_box"] & d["landed_beyond_box"], d

    @staticmethod
    def sole_clearance(x, z, *, x0: float, x1: float, top: float):
        """E_c's terms: any sole over the box below its top + 3 cm (Eq. 11's first, h_d = h + 3 cm)."""
        return (x > x0) & (x < x1), np.clip(top + 0.03 - z, 0.0, 0.5)


class DropRollTask:
    """The drop-roll (§3): off the ledge, roll, and stand on the feet alone."""

    name = "drop-roll"
    needs_box_touch = False
    #: The last seconds in which only the feet may touch the ground (both checks).
    FEET_WINDOW_S = 0.3

    @classmethod
    def only_feet_at_end_contacts(cls, c: TrackedClip) -> bool:
        """Tracking: only feet touch in the last ``int(0.3 s / sample_dt)`` contact samples."""
        last = c.touches[-max(1, int(cls.FEET_WINDOW_S / c.sample_dt)) :]
        return all(b in skeleton.FOOT_BODIES for s in last for b, _, _ in s)

    @classmethod
    def only_feet_at_end_steps(cls, e: ClosedLoopEnd) -> np.ndarray:
        """Closed loop ``(b,)``: no body but the feet touches in the last ``round(0.3 s / dt)`` steps."""
        S = e.contacts.shape[1]
        last = max(1, int(round(cls.FEET_WINDOW_S / e.dt)))
        return ~e.contacts[:, S - last :, _NOT_FOOT_IDX].any((1, 2))

    @classmethod
    def track(cls, c: TrackedClip) -> tuple[bool, dict]:
        # judged by how it ends: no fall rule (the roll takes the pelvis down)
        only_feet = cls.only_feet_at_end_contacts(c)
        upright = c.end_height > c.standing
        return upright and only_feet, {
            "standing_at_end": upright,
            "only_feet_touch_in_last_0.3s": only_feet,
        }

    @classmethod
    def closed_loop(cls, e: ClosedLoopEnd) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        d = {"only_feet_at_end": cls.only_feet_at_end_steps(e)}
        return e.ok & d["only_feet_at_end"], d

    @staticmethod
    def sole_clearance(x, z, *, x0: float, x1: float, top: float):
        """No E_c: the roll leaves the ledge downwards."""
        return None


#: Each clearing skill's task, by name.
TASKS: dict[str, type[JumpTask] | type[VaultTask] | type[DropRollTask]] = {
    t.name: t for t in (JumpTask, VaultTask, DropRollTask)
}


def task_for(skill: str):
    """The task of clearing skill ``skill``; ValueError for another name."""
    try:
        return TASKS[skill]
    except KeyError:
        raise ValueError(f"unknown skill {skill!r}") from None


def ground_under(rules: SkillRules, x, *, x0: float, x1: float, top: float) -> np.ndarray:
    """Height (m) of the ground under ``x`` (m) on the skill's obstacle course.

    The step's top from its riser on (a skill that lands on its obstacle), the
    ledge's top up to its edge (one that starts on it), the floor elsewhere
    and for a skill that goes over its obstacle.
    """
    x = np.asarray(x, float)
    if rules.lands_on_obstacle:
        return np.where(x >= x0, top, 0.0)
    if rules.starts_on_obstacle:
        return np.where(x <= x1, top, 0.0)
    return np.zeros_like(x)


__all__ = [
    "ClosedLoopEnd",
    "DropRollTask",
    "JumpTask",
    "TASKS",
    "TrackedClip",
    "VaultTask",
    "ground_under",
    "task_for",
]
