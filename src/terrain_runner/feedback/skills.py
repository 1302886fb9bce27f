"""Each skill's feedback setup: the paper's sensory and action sets (§3), and its reference.

A recipe may override any of it in a ``feedback:`` section::

    feedback:
      actions: [swing_hip, stance_hip, chest]
      sensors: [[root_orient, com, com_vel, d_stance]]
      rank: 3
      control_steps: 50
      learn: {full_generations: 60, refine_generations: 30, trials: 6}
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from terrain_runner.errors import InputError
from terrain_runner.feedback.learn import LearnConfig
from terrain_runner.feedback.policy import FeedbackStructure
from terrain_runner.skills import RUN_SENSORS, SKILL_RULES  # noqa: F401 (RUN_SENSORS: re-exported)

#: The paper's sets (§3), from each skill's rules (:mod:`terrain_runner.skills`).
DEFAULT_STRUCTURES = {
    name: FeedbackStructure(
        actions=r.feedback_actions, sensors=r.feedback_sensors, rank=3, mirror=r.feedback_mirror
    )
    for name, r in SKILL_RULES.items()
}


@dataclass(frozen=True)
class FeedbackSetup:
    """What ``terrain-runner feedback`` needs for a skill."""

    structure: FeedbackStructure
    learn: LearnConfig
    control_steps: int | None = None  # None: once per fragment
    grip: bool = False  # vault: the hand-box ball joint (the recipe's feedback.grip)
    method: str = "cma"  # "cma" (one law per phase, CMA-ES), "distill" or "guided" (per fragment)
    distill: dict | None = None  # DistillConfig settings for method "distill"
    guided: dict | None = None  # GuidedLawConfig settings for method "guided"
    foresight: dict | None = None  # ForesightConfig settings: the law runs under foresight
    #: A cyclic skill's reference made left/right symmetric and its per-fragment
    #: law shared by the two half cycles (M_{k+K/2} = P_s M_k P_a; :func:`~terrain_runner.feedback.closedloop.symmetrized`).
    symmetric: bool = False

    @property
    def per_fragment(self) -> bool:
        """One law per reference fragment, switched by the clock (distill, guided)."""
        return self.method in ("distill", "guided")

    def foresight_config(self):
        """The :class:`~terrain_runner.feedback.foresight.ForesightConfig`, or None (law alone)."""
        from terrain_runner.feedback.foresight import ForesightConfig

        if self.foresight is None:
            return None
        cfg = ForesightConfig.from_dict(self.foresight)
        return cfg if cfg.enabled else None

    def to_dict(self) -> dict:
        return {
            "structure": self.structure.to_dict(),
            "learn": self.learn.to_dict(),
            "control_steps": self.control_steps,
            "grip": self.grip,
            "method": self.method,
            "distill": self.distill,
            "guided": self.guided,
            "foresight": self.foresight,
            "symmetric": self.symmetric,
        }


def setup_for(
    skill: str, overrides: dict, recipe_path: str | Path = "recipe.yaml"
) -> FeedbackSetup:
    """The skill's default setup with a recipe's ``feedback:`` overrides applied."""
    if skill not in DEFAULT_STRUCTURES:
        raise InputError(
            recipe_path,
            f"no feedback setup for skill {skill!r} yet (have: {', '.join(DEFAULT_STRUCTURES)})",
        )
    base = DEFAULT_STRUCTURES[skill]
    o = dict(overrides or {})
    unknown = set(o) - {
        "method",
        "distill",
        "guided",
        "foresight",
        "grip",
        "actions",
        "sensors",
        "rank",
        "action_limit",
        "mirror",
        "control_steps",
        "learn",
        "symmetric",
    }
    if unknown:
        raise InputError(recipe_path, f"feedback: unknown keys {sorted(unknown)}")
    try:
        d = base.to_dict()
        d.update(
            {k: o[k] for k in ("actions", "sensors", "rank", "action_limit", "mirror") if k in o}
        )
        structure = FeedbackStructure.from_dict(d)
        learn = LearnConfig.from_dict(o.get("learn") or {})
    except (TypeError, ValueError) as e:
        raise InputError(recipe_path, f"feedback: {e}") from None
    cs = o.get("control_steps")
    grip = bool(o.get("grip", False))
    if grip and not SKILL_RULES[skill].grip:
        raise InputError(recipe_path, "feedback: grip (the hand-box joint) is for the vault only")
    method = str(o.get("method", "cma"))
    if method not in ("cma", "distill", "guided"):
        raise InputError(
            recipe_path, f"feedback: method must be cma, distill or guided, got {method!r}"
        )
    distill = dict(o.get("distill") or {})
    try:
        from terrain_runner.feedback.distill import DistillConfig

        DistillConfig.from_dict(distill)
    except TypeError as e:
        raise InputError(recipe_path, f"feedback: distill: {e}") from None
    guided = dict(o.get("guided") or {})
    foresight = o.get("foresight")
    try:
        from terrain_runner.feedback.foresight import ForesightConfig
        from terrain_runner.feedback.guided_law import GuidedLawConfig

        GuidedLawConfig.from_dict(guided)
        if foresight is not None:
            ForesightConfig.from_dict(foresight)
    except (TypeError, ValueError) as e:
        raise InputError(recipe_path, f"feedback: {e}") from None
    symmetric = o.get("symmetric", False)
    if not isinstance(symmetric, bool):
        raise InputError(
            recipe_path, f"feedback: symmetric must be true or false, got {symmetric!r}"
        )
    if symmetric and (not SKILL_RULES[skill].cyclic or method == "cma"):
        raise InputError(
            recipe_path,
            "feedback: symmetric is for a cyclic skill with a per-fragment law (guided)",
        )
    return FeedbackSetup(
        structure,
        learn,
        None if cs is None else int(cs),
        grip,
        method,
        distill,
        guided,
        None if foresight is None else dict(foresight),
        symmetric,
    )


def with_learn(setup: FeedbackSetup, **changes) -> FeedbackSetup:
    return dataclasses.replace(setup, learn=dataclasses.replace(setup.learn, **changes))
