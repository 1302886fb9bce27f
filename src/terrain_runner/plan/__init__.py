"""Planning (paper §6): the step-length model and the speed plan of Eq. 15."""

from terrain_runner.plan.speed import SpeedPlan, StepLengthModel, estimate_steps, plan_speeds

__all__ = ["SpeedPlan", "StepLengthModel", "estimate_steps", "plan_speeds"]
