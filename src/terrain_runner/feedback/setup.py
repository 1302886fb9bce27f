"""What the feedback stage's commands share: a skill folder's setup, its closed loop, its learner.

:func:`load_setup` reads a tracked skill folder (its track stage, recipe,
reference and feedback setup), :func:`make_loop` builds the closed-loop
simulator with the skill's fall rule and :func:`make_learner` the CMA-ES
learner around it. ``terrain-runner feedback`` (:mod:`terrain_runner.feedback.train`),
``evaluate --stage feedback``, ``play --feedback`` and the parameterize stage use them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.feedback.closedloop import ClosedLoop, FeedbackReference, run_reference
from terrain_runner.feedback.learn import FeedbackLearner
from terrain_runner.feedback.objective import RunObjective, run_targets
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.skills import FeedbackSetup, setup_for
from terrain_runner.skills import SKILL_RULES, is_cyclic
from terrain_runner.tracking import artifact
from terrain_runner.tracking.artifact import skill_folder

__all__ = [
    "POLICY_FILE",
    "load_setup",
    "make_learner",
    "make_loop",
    "require_policy",
    "skill_folder",
]

POLICY_FILE = "feedback.npz"


def require_policy(folder: Path) -> Path:
    """The skill folder's ``feedback.npz``, or an error saying how to make it."""
    path = Path(folder) / POLICY_FILE
    if not path.is_file():
        raise InputError(path, "no policy: run `terrain-runner feedback SKILL` first")
    return path


def load_setup(folder: Path):
    """The skill's name, tracking entry, model, reference and feedback setup."""
    from terrain_runner.tracking.recipe import load_recipe
    from terrain_runner.world.build import scene_model

    doc = artifact.read_skill_json(folder)
    track = doc["stages"].get("track")
    if track is None:
        raise InputError(
            folder / artifact.SKILL_FILE, "no track stage: run `terrain-runner track` first"
        )
    recipe_path = folder / "recipe.yaml"
    recipe = load_recipe(recipe_path)
    setup = setup_for(recipe.skill, recipe.feedback, recipe_path)
    model = scene_model(track["config"]["course"])
    F = int(round(track["config"]["samcon"]["fragment_duration"] / model.opt.timestep))
    metrics = track.get("metrics") or {}
    if is_cyclic(recipe.skill):
        if "cycle_start_fragment" not in metrics:
            raise InputError(
                folder / artifact.SKILL_FILE,
                "no cycle metrics in the track stage: run `terrain-runner track run` "
                "(or `terrain-runner evaluate run --stage track --record`)",
            )
        ref = run_reference(
            folder,
            cycle_start=int(metrics["cycle_start_fragment"]),
            cycle_fragments=int(metrics["cycle_fragments"]),
            F=F,
            dt=model.opt.timestep,
        )
        if setup.symmetric:
            from terrain_runner.feedback.closedloop import symmetrized

            ref = symmetrized(ref)
    else:
        from terrain_runner.feedback.clearing import clearing_reference

        ref = clearing_reference(folder, F=F, dt=model.opt.timestep)
    if setup.per_fragment:  # one law per reference fragment, switched by the clock
        import dataclasses

        from terrain_runner.feedback.distill import time_varying

        setup = dataclasses.replace(setup, structure=time_varying(setup.structure, ref.K))
        ref = dataclasses.replace(ref, phase=np.arange(ref.K))
    return recipe.skill, track, model, ref, setup


def make_loop(skill: str, model, ref: FeedbackReference, setup: FeedbackSetup, *, nthread=None):
    """The closed-loop simulator with the skill's fall rule."""
    from terrain_runner.feedback.phases import detector_for

    if setup.per_fragment:
        from terrain_runner.feedback.phases import ClockPhases

        kw = {"phases": ClockPhases(ref.phase)}
    else:
        kw = {"phases": detector_for(skill, model, ref.phase, grip=setup.grip)}
    rules = SKILL_RULES.get(skill)
    if rules is not None and rules.fall_height is not None:
        kw.update(allowed=rules.allowed_contacts, fall_height=rules.fall_height)
    if rules is not None:
        kw.update(on_obstacle=rules.on_obstacle)
    return ClosedLoop(
        model, ref, setup.structure, control_steps=setup.control_steps, nthread=nthread, **kw
    )


def make_learner(
    folder: Path, skill: str, model, ref: FeedbackReference, setup: FeedbackSetup, *, nthread=None
):
    loop = make_loop(skill, model, ref, setup, nthread=nthread)
    if is_cyclic(skill):
        ep = loop.simulate(ref.start_state[None], ref.K)
        targets = run_targets(ref, ep)
        objective = RunObjective(ref, targets, setup.learn.weights)
    else:
        from terrain_runner.feedback.clearing import ClearingTask

        targets = None
        objective = ClearingTask(skill, loop)
    learner = FeedbackLearner(
        loop,
        ref.start_state,
        objective,
        setup.learn,
        init=FeedbackPolicy.zero(setup.structure),
        out_dir=folder,
    )
    return loop, targets, learner
