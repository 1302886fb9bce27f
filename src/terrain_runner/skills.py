"""What each skill is: its rules, in one place per skill.

Every stage asks :data:`SKILL_RULES` instead of testing a skill's name: whether
it is cyclic (a run cycle to repeat) or clears an obstacle, which bodies may
touch the world, its closed loop's fall rule, its feedback phases, the paper's
feedback sets (§3), its height family (§4) and where its obstacle's ground
lies (whether it lands on the obstacle, or starts on it). Only plain data lives
here, so that every stage may import it; each clearing skill's task checks are
in :mod:`terrain_runner.tasks`, one class per skill.
"""

from __future__ import annotations

from dataclasses import dataclass

from terrain_runner.character import skeleton

#: The run's sensory set s = {q_0, c, ċ, d} (the paper's, 12 values).
RUN_SENSORS = ("root_orient", "com", "com_vel", "d_stance")


@dataclass(frozen=True)
class SkillRules:
    """One skill's rules.

    Attributes:
      name: the skill's name (``skills/<name>``, a recipe's ``skill:``).
      cyclic: a cycle repeated open-ended (the run): its reference is one cycle
        and its task is not to fall; else the skill clears an obstacle once.
      obstacle: the course obstacle type it clears (``world.course``), or None.
      allowed_contacts: bodies that may touch the world without it being a fall.
      fall_height: root height (m) below which a closed-loop trial has fallen
        (the roll takes the pelvis down to 8.5 cm: it is judged by how it ends);
        None: the closed loop's own fall rule.
      phases: the feedback phase detector (``feedback.phases.detector_for``):
        ``"clock"`` (the reference's phases), ``"vault"`` or ``"drop-roll"``.
      grip: whether a recipe may ask for the hand-box joint.
      on_obstacle: the bodies that may touch the obstacle (the vault's box:
        the hands); the closed loop flags a touch by any other, which fails
        the task, so that foresight can avoid it. None: not watched.
      feedback_actions, feedback_sensors, feedback_mirror: the paper's feedback
        sets (§3): action roles, the sensory parts per phase, whether left-stance
        phases are mirrored.
      heights, explore_heights, alpha: the height family (§4): its range (m),
        how far beyond it continuation may explore, whether α is used; None
        for a skill without one.
      lands_on_obstacle: the ground beyond the obstacle's near side is its top
        (the jump ends on the step).
      starts_on_obstacle: the obstacle is the start platform, its top the
        ground up to its far side (the drop-roll's ledge): a course at another
        height starts at that height, and so do the starts.
      Neither: the floor is the ground throughout (the vault goes over its box).
    """

    name: str
    cyclic: bool
    obstacle: str | None
    allowed_contacts: tuple[str, ...]
    fall_height: float | None
    phases: str
    grip: bool
    feedback_actions: tuple[str, ...]
    feedback_sensors: tuple[tuple[str, ...], ...]
    feedback_mirror: bool = True
    on_obstacle: tuple[str, ...] | None = None
    heights: tuple[float, float] | None = None
    explore_heights: tuple[float, float] | None = None
    alpha: bool = True
    lands_on_obstacle: bool = False
    starts_on_obstacle: bool = False

    def __post_init__(self) -> None:
        if self.lands_on_obstacle and self.starts_on_obstacle:
            raise ValueError(
                f"{self.name}: a skill lands on its obstacle or starts on it, not both"
            )


RUN = SkillRules(
    name="run",
    cyclic=True,
    obstacle=None,
    allowed_contacts=skeleton.FOOT_BODIES,
    fall_height=None,
    phases="clock",
    grip=False,
    # a = {swing hip, stance hip, waist} (9; our chest is the waist), r = 3: 63 parameters
    feedback_actions=("swing_hip", "stance_hip", "chest"),
    feedback_sensors=(RUN_SENSORS,),
)
JUMP = SkillRules(
    name="jump",
    cyclic=False,
    obstacle="step",
    allowed_contacts=skeleton.FOOT_BODIES,
    fall_height=0.5,
    phases="clock",
    grip=False,
    feedback_actions=("swing_hip", "stance_hip", "chest"),
    feedback_sensors=(RUN_SENSORS + ("swing_foot",),),
    heights=(0.1, 0.7),
    explore_heights=(0.05, 1.0),
    lands_on_obstacle=True,
)
#: Vault (§3): three phases (reach; over the box; landing), the jump's sets
#: plus the hands in phase 1, and the knees and the supporting (left) shoulder
#: as actions. The vault is one-sided, so it is not mirrored.
VAULT = SkillRules(
    name="vault",
    cyclic=False,
    obstacle="vault",
    allowed_contacts=skeleton.FOOT_BODIES + skeleton.HAND_BODIES,
    fall_height=0.4,
    phases="vault",
    grip=True,
    feedback_actions=("left_hip", "right_hip", "chest", "left_knee", "right_knee", "left_shoulder"),
    feedback_sensors=(
        RUN_SENSORS + ("swing_foot", "hands"),
        RUN_SENSORS + ("swing_foot",),
        RUN_SENSORS + ("swing_foot",),
    ),
    feedback_mirror=False,
    on_obstacle=skeleton.HAND_BODIES,
    heights=(0.6, 1.0),
    explore_heights=(0.4, 1.3),
)
#: Drop-roll (§3): four phases (lift-off; drop; roll; stand up), the run's
#: sets with both feet relative to the CoM in phases 2 and 3; a roll touches
#: the ground with everything; no α in its family (§4.2).
DROP_ROLL = SkillRules(
    name="drop-roll",
    cyclic=False,
    obstacle="ledge",
    allowed_contacts=skeleton.BODY_NAMES,
    fall_height=0.03,
    phases="drop-roll",
    grip=False,
    feedback_actions=("swing_hip", "stance_hip", "chest"),
    feedback_sensors=(RUN_SENSORS, RUN_SENSORS + ("feet",), RUN_SENSORS + ("feet",), RUN_SENSORS),
    heights=(0.9, 2.0),
    explore_heights=(0.5, 3.0),
    alpha=False,
    starts_on_obstacle=True,
)

#: Every skill's rules, by name.
SKILL_RULES: dict[str, SkillRules] = {r.name: r for r in (RUN, JUMP, VAULT, DROP_ROLL)}


def is_cyclic(skill: str) -> bool:
    """Whether ``skill`` is a known cyclic skill (the run); an unknown name is not."""
    rules = SKILL_RULES.get(skill)
    return rules is not None and rules.cyclic
