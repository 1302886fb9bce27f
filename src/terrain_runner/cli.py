"""The ``terrain-runner`` command line.

Each subcommand lives in the module of the pipeline stage it belongs to, which
exposes ``add_arguments(parser)`` and ``run(args) -> int``. This file only
dispatches, and turns every :class:`~terrain_runner.errors.TerrainRunnerError`
into one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from terrain_runner import __version__
from terrain_runner.errors import TerrainRunnerError

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": (
        "terrain_runner.compose.cli",
        "cross a parkour course in physics (run, jump, vault, drop-roll): an mp4 and a report",
    ),
    "demo": (
        "terrain_runner.render.demo",
        "what works: the jump, vault and drop-roll under their feedback, to an mp4 and a report",
    ),
    "play": (
        "terrain_runner.render.play",
        "play a clip (or simulate it) and write an mp4 and a strip",
    ),
    "retarget-report": (
        "terrain_runner.motion.report",
        "load every clip and print foot-contact height error and skating",
    ),
    "stand": ("terrain_runner.sim.stand", "standing test: hold a neutral pose under PD alone"),
    "bench": ("terrain_runner.sim.bench", "measure humanoid steps/s, 1 thread and batched"),
    "track": (
        "terrain_runner.tracking.track",
        "SAMCON: open-loop controls that reproduce a skill's clip",
    ),
    "feedback": (
        "terrain_runner.feedback.train",
        "learn a skill's reduced-order linear feedback around its tracked reference: "
        "one law per fragment distilled from sampling control (recipe feedback: "
        "{method: distill}, what the committed skills use) or CMA-ES (method: cma)",
    ),
    "parameterize": (
        "terrain_runner.parameterize.train",
        "continuation: turn a skill's controller into a family over its parameter (height)",
    ),
    "compose": (
        "terrain_runner.compose.learn",
        "learn a clearing skill's transIn from the run (θ_in, u_in, the step's â) by CMA-ES",
    ),
    "evaluate": (
        "terrain_runner.evaluate",
        "measure a skill stage's result: --stage track, feedback or parameterize",
    ),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; only ``command``'s module is imported (fast ``--help``)."""
    parser = argparse.ArgumentParser(
        prog="terrain-runner",
        description="Physics-based parkour from one motion clip per skill (Terrain Runner, 2012).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_module=mod)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args._module.run(args) or 0)
    except TerrainRunnerError as e:
        print(f"terrain-runner {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"terrain-runner {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:  # unreadable/unwritable files outside our own checks
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"terrain-runner {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
