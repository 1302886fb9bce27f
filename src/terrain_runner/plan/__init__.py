"""Planning (paper §6): the step-length model, the speed plan of Eq. 15 and
direction tracking for a perpendicular approach."""

from terrain_runner.plan.direction import ApproachLine, turn_for_step
from terrain_runner.plan.speed import (
    SpeedPlan,
    StepLengthModel,
    estimate_steps,
    plan_on_stance,
    plan_speeds,
)

__all__ = [
    "ApproachLine",
    "SpeedPlan",
    "StepLengthModel",
    "estimate_steps",
    "plan_on_stance",
    "plan_speeds",
    "turn_for_step",
]
