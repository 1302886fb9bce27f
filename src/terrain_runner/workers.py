"""The tasks that workers run for the lower stages' measurements (:mod:`terrain_runner.parallel`).

A task is passed a skill folder, a seed and plain numbers. It rebuilds the skill with
the one loader (:func:`terrain_runner.loader.load_skill`, kept once per folder and
process) and calls the stage's own function on it. They live here, above every
stage, because the loader assembles a skill from every stage (its family, its
composition): a stage's module does not import it.
"""

from __future__ import annotations

from terrain_runner.loader import load_skill
from terrain_runner.parallel import worker_threads


def harness_part(folder: str, starts, row0: int, fragments: int, push_start=None, push_force=None):
    """Rows ``row0 ...`` of one feedback-harness condition
    (:func:`terrain_runner.feedback.evaluate.harness_part`)."""
    from terrain_runner.feedback import evaluate

    return evaluate.harness_part(
        load_skill(folder), starts, row0, fragments, push_start, push_force
    )


def height_point(folder: str, h: float, trials: int, seed: int) -> dict:
    """One height of a clearing family's grid (:func:`terrain_runner.parameterize.evaluate.height_point`)."""
    from terrain_runner.parameterize import evaluate

    family = load_skill(folder).family(nthread=worker_threads())
    return evaluate.height_point(family, folder, h, trials, seed)


def run_grid_point(folder: str, theta: list, trials: int, cycles: int, seed: int) -> dict:
    """One (ϕ, v) of the run family's grid (:func:`terrain_runner.parameterize.run_evaluate.run_grid_point`)."""
    from terrain_runner.parameterize import run_evaluate

    family = load_skill(folder).family(nthread=worker_threads())
    return run_evaluate.run_grid_point(family, folder, theta, trials, cycles, seed)


def member_law_centre(folder: str, theta: list, z: list, cfg: dict) -> dict:
    """DAgger around one run-family centre (:func:`terrain_runner.parameterize.member_law.learn_centre`)."""
    from terrain_runner.parameterize.member_law import MemberLawConfig, learn_centre

    family = load_skill(folder).family(nthread=worker_threads())
    return learn_centre(family, theta, z, MemberLawConfig.from_dict(cfg))
