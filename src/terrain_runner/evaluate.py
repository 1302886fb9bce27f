"""``terrain-runner evaluate SKILL --stage STAGE``: measure a stage's result.

Only the arguments and the dispatch live here; each stage measures itself, and
its module is imported only when asked for:

* ``track``: :func:`terrain_runner.tracking.evaluate.run_track`;
* ``feedback``: :func:`terrain_runner.feedback.evaluate.run_feedback`;
* ``parameterize``: :func:`terrain_runner.parameterize.evaluate.run_parameterize`;
* ``compose``: :func:`terrain_runner.compose.evaluate.run_compose`;
* ``placement``: :func:`terrain_runner.compose.evaluate.run_placement`;
* ``evaluate courses`` (no stage): :func:`terrain_runner.compose.evaluate.run_courses`.
"""

from __future__ import annotations

import argparse
import importlib

#: stage -> (module, function) that measures it
STAGE_RUNNERS = {
    "track": ("terrain_runner.tracking.evaluate", "run_track"),
    "feedback": ("terrain_runner.feedback.evaluate", "run_feedback"),
    "parameterize": ("terrain_runner.parameterize.evaluate", "run_parameterize"),
    "compose": ("terrain_runner.compose.evaluate", "run_compose"),
    "placement": ("terrain_runner.compose.evaluate", "run_placement"),
}

STAGES = tuple(STAGE_RUNNERS)

#: One line per stage, for ``--help``.
STAGE_HELP = {
    "track": "replay the SAMCON open-loop controls and measure them against the clip",
    "feedback": "the robustness harness: open loop against closed loop, noisy starts, pushes",
    "parameterize": "the height family on a 0.05 m grid of obstacle heights, and its coverage "
    "plot; the run: its family on the 0.5 m/s x 2° grid of speed x turning",
    "compose": "the paper's robustness test: the runner from d in [30, 100] m every --step "
    "to the skill's obstacle at its default height",
    "placement": "the planner's take-off placement on flat ground: the skill's obstacle 8, 15 "
    "and 30 m ahead, moved every --step (default here 0.5 m) over one run cycle",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = (
        "stages:\n"
        + "\n".join(f"  {k:13s} {v}" for k, v in STAGE_HELP.items())
        + "\n\n`evaluate courses --count N --seed S` (no --stage): the runner on N random "
        "courses.\nNothing in the skill folder changes unless --record is given."
    )
    p.add_argument(
        "skill",
        help="skill name (run, jump, vault, drop-roll) or a skill folder; or `courses`",
    )
    p.add_argument(
        "--stage",
        choices=STAGES,
        help="which stage's result to measure: " + ", ".join(STAGES) + " (see below)",
    )
    p.add_argument("--json", metavar="FILE", help="write the metrics to this JSON file")
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="parameterize: write the coverage plot here (default: --json's path with .png)",
    )
    p.add_argument(
        "--record",
        action="store_true",
        help="also write the metrics into the skill folder's skill.json as the stage's record "
        "(parameterize: and coverage.png there); without it evaluate changes no file in the "
        "skill folder",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=200,
        help="feedback: trials per condition (200); parameterize: per grid point (100; run: 20)",
    )
    p.add_argument(
        "--push-trials",
        type=int,
        help="feedback: trials per push force (default: --trials); a run under foresight costs "
        "tens of simulations per step, so its pushes may be measured on fewer trials",
    )
    p.add_argument("--seed", type=int, default=0, help="feedback and parameterize: noise seed")
    p.add_argument(
        "--fine",
        action="store_true",
        help="parameterize run: the 0.25 m/s x 1° grid (169 points) instead of 0.5 m/s x 2° (49)",
    )
    p.add_argument(
        "--step",
        type=float,
        metavar="D",
        help="compose: start distances every D m in [30, 100] (default 0.1: 701 starts); "
        "placement: the obstacle moved every D m over one cycle (default there 0.5)",
    )
    p.add_argument(
        "--height",
        type=float,
        metavar="H",
        help="compose: the obstacle height (m; default: the skill's clip height)",
    )
    p.add_argument("--count", type=int, default=20, help="courses: how many (default 20)")
    p.add_argument(
        "--skills-dir",
        default="skills",
        metavar="DIR",
        help="courses: folder of the skill folders (default: skills)",
    )
    p.add_argument(
        "--sampling",
        choices=("escalated", "recipe"),
        default="escalated",
        help="compose, placement, courses: the runner's sampling; escalated (default) "
        "samples harder where a take-off misses its spot and after each clear, recipe "
        "runs every phase under its recipe's foresight",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from terrain_runner import parallel

    parallel.add_arguments(p)
    p.add_argument(
        "--noise-scale",
        type=float,
        default=1.0,
        help="feedback: multiply the start noise (default 1: joint 0.05 rad, root 0.2 m/s)",
    )


def run(args: argparse.Namespace) -> int:
    from terrain_runner.errors import InputError

    if args.skill == "courses":
        from terrain_runner.compose.evaluate import run_courses

        return run_courses(args)
    if args.stage is None:
        raise InputError(
            "evaluate", "give --stage (" + ", ".join(STAGES) + ") or `evaluate courses`"
        )
    module, function = STAGE_RUNNERS[args.stage]
    return getattr(importlib.import_module(module), function)(args)
