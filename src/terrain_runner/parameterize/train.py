"""``terrain-runner parameterize SKILL``: one controller becomes a family over θ (§4).

For a clearing skill θ is the obstacle height h (§4.2): continuation walks h
outward from the skill's own height in steps of ``parameterize.step``
(recipe), solving each sample's z_h = (â_h, α, β, Δu, Δv) with the
predictor-corrector of §4.1.2 (:mod:`terrain_runner.parameterize.continuation`).
The solved samples are the RBF centres of the family (Eq. 7), stored as
``family.npz``; the controller at any h is the interpolant there.

``--method naive`` runs naive continuation instead (CMA-ES at every sample,
from the nearest solved one) and records only its cost, for the comparison
the issue asks for; it does not replace the family.

For the run θ = (ϕ, v), turning per step and speed (§4.1): ``terrain-runner
parameterize run`` walks the (ϕ ≥ 0, v) lattice from the run controller with
:func:`~terrain_runner.parameterize.continuation.continue_plane`
(:mod:`terrain_runner.parameterize.run_family`), mirrors the left turns into
right turns, and writes the centres, the coverage map and the step-length
model l(v) = a·v + b (§6) that :class:`terrain_runner.plan.StepLengthModel` reads.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner import __version__
from terrain_runner.errors import InputError
from terrain_runner.parameterize.continuation import checkpoint_path
from terrain_runner.parameterize.model import FAMILY_FILE
from terrain_runner.tracking import artifact

PARAMS_PLOT = "family_params.png"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("skill", help="skill name (jump, vault, drop-roll) or a skill folder")
    p.add_argument(
        "--method",
        choices=("predictor-corrector", "naive"),
        default="predictor-corrector",
        help="continuation method (naive: only measured, the family is not replaced)",
    )
    p.add_argument("--fresh", action="store_true", help="start over instead of resuming")
    p.add_argument(
        "--extend",
        action="store_true",
        help="resume and reopen directions that ended at a failure (e.g. after widening bounds)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="search the family's centres again until fresh noisy starts reach 95 %%",
    )
    p.add_argument(
        "--finish",
        action="store_true",
        help="end the walk where its checkpoint stands and write the family (--extend goes on)",
    )
    p.add_argument(
        "--axis",
        choices=("speed",),
        help="run: walk only the speed axis at ϕ = 0 (for the predictor-corrector against naive "
        "comparison; records its cost, writes no family)",
    )
    p.add_argument(
        "--member-laws",
        action="store_true",
        help="run: re-learn the law around each centre of the walked family, labelled by a "
        "strong foresight (the recipe's parameterize.member_laws); writes member_laws.npz",
    )
    p.add_argument("--threads", type=int, default=None, help="simulation threads (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from terrain_runner.parallel import add_arguments as add_parallel

    add_parallel(p)


def load_family(folder: Path, *, nthread: int | None = None, scene=None):
    """The skill's :class:`HeightFamily` with the recipe's ``parameterize:`` settings."""
    from terrain_runner.feedback.setup import require_policy
    from terrain_runner.parameterize.family import FamilyConfig, HeightFamily
    from terrain_runner.skills import is_cyclic
    from terrain_runner.tracking.recipe import load_recipe

    require_policy(folder)
    recipe_path = folder / "recipe.yaml"
    recipe = load_recipe(recipe_path)
    if is_cyclic(recipe.skill):
        from terrain_runner.parameterize.member_law import MemberLawConfig
        from terrain_runner.parameterize.run_family import RunFamily, RunFamilyConfig

        d = dict(recipe.parameterize or {})
        laws = d.pop("member_laws", None)
        try:
            cfg = RunFamilyConfig.from_dict(d)
            law_cfg = None if laws is None else MemberLawConfig.from_dict(laws)
        except (TypeError, ValueError) as e:
            raise InputError(recipe_path, f"parameterize: {e}") from None
        return RunFamily(folder, cfg, nthread=nthread, scene=scene, member_laws=law_cfg)
    try:
        cfg = FamilyConfig.for_skill(recipe.skill, recipe.parameterize)
    except (TypeError, ValueError) as e:
        raise InputError(recipe_path, f"parameterize: {e}") from None
    return HeightFamily(folder, cfg, nthread=nthread, scene=scene)


def run(args: argparse.Namespace) -> int:
    from terrain_runner.feedback.setup import skill_folder
    from terrain_runner.parameterize.continuation import continue_family

    folder = skill_folder(args.skill)
    family = load_family(folder, nthread=args.threads)
    if getattr(family, "theta0", None) is not None:
        from terrain_runner.parameterize.run_train import run_plane

        return run_plane(args, folder, family)
    from terrain_runner.parameterize.continuation import prepare_checkpoint

    ckpt = prepare_checkpoint(
        checkpoint_path(folder, args.method), fresh=args.fresh, quiet=args.quiet
    )
    t_wall = time.perf_counter()
    say = None if args.quiet else (lambda m: print(m, flush=True))
    if args.refine:
        from terrain_runner.parameterize.continuation import refine_family

        if args.method != "predictor-corrector":
            raise InputError("--refine", "refines the family (the predictor-corrector walk)")
        try:
            walk = refine_family(family, ckpt, progress=say)
        except ValueError as e:
            raise InputError(ckpt, str(e)) from None
    else:
        walk = continue_family(
            family, args.method, ckpt, progress=say, extend=args.extend, finish=args.finish
        )
    totals = walk.totals()
    doc = artifact.read_skill_json(folder)
    entry = dict(doc["stages"].get("parameterize") or {})
    walks = dict(entry.get("continuation") or {})
    walks[args.method] = {**totals, "checkpoint": ckpt.name}
    entry["continuation"] = walks
    solved = walk.solved
    if args.method == "predictor-corrector" and not solved:
        # record what was spent, so the failure is in the skill's record too
        entry.update(
            {
                "complete": False,
                "config": family.cfg.to_dict(),
                "compute": {
                    "core_seconds": totals["core_seconds"],
                    "sim_steps": totals["sim_steps"],
                    "machine": f"{platform.machine()} {os.cpu_count()} cpus",
                },
            }
        )
        artifact.write_stage(folder, "parameterize", entry)
        s0 = walk.samples[0]
        print(
            f"{family.skill}: continuation solved no sample; at its own height "
            f"{s0.theta:g} m the best controller found reached {s0.validation:.0%} of the "
            f"validation starts (needs {family.cfg.accept:.0%}); {totals['core_seconds']:.0f} "
            f"core-s. No family written."
        )
        return 1
    if args.method == "predictor-corrector":
        np.savez_compressed(
            folder / FAMILY_FILE,
            theta=np.array([s.theta for s in solved]),
            z=np.array([s.z for s in solved]),
            validation=np.array([s.validation for s in solved]),
        )
        entry.update(
            {
                "complete": True,
                "parameter": "obstacle height h (m)",
                "config": family.cfg.to_dict(),
                "z_names": family.names,
                "provenance": {
                    "terrain_runner": __version__,
                    "mujoco": mujoco.__version__,
                    "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                    "command": f"terrain-runner parameterize {family.skill}",
                    "theta0": family.h0,
                    "u0_m": family.start_u0,
                    "v0_mps": family.start_v0,
                },
                "centres": [
                    {
                        "h": s.theta,
                        "validation": s.validation,
                        "u_h": family.uv(np.array(s.z))[0],
                        "v_h": family.uv(np.array(s.z))[1],
                        "alpha": s.z[-4],
                        "beta": s.z[-3],
                    }
                    for s in solved
                ],
                "compute": {
                    "core_seconds": totals["core_seconds"],
                    "wall_seconds_this_call": time.perf_counter() - t_wall,
                    "sim_steps": totals["sim_steps"],
                    "machine": f"{platform.machine()} {os.cpu_count()} cpus",
                },
            }
        )
        plot_params(folder / PARAMS_PLOT, family, walk)
    artifact.write_stage(folder, "parameterize", entry)
    lo = min((s.theta for s in walk.solved), default=float("nan"))
    hi = max((s.theta for s in walk.solved), default=float("nan"))
    print(
        f"{family.skill} ({args.method}): solved h in [{lo:.2f}, {hi:.2f}] m with "
        f"{totals['solved']} of {totals['samples']} samples, {totals['optimizations']} "
        f"optimizations, {totals['core_seconds']:.0f} core-s"
    )
    return 0


def plot_params(path: Path, family, walk) -> None:
    """u_h, v_h (§4.2) and α, β of the solved samples over h, failed samples marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    solved = walk.solved
    h = np.array([s.theta for s in solved])
    Z = np.array([s.z for s in solved])
    uv = np.array([family.uv(z) for z in Z])
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    ax[0].plot(h, uv[:, 0], "o-", color="tab:blue")
    ax[0].set_ylabel("u_h: stance foot to obstacle at start (m)")
    ax[1].plot(h, uv[:, 1], "o-", color="tab:orange")
    ax[1].set_ylabel("v_h: entry speed (m/s)")
    ax[2].plot(h, Z[:, -4], "o-", label="α (space)")
    ax[2].plot(h, Z[:, -3], "s-", label="β (time)")
    ax[2].legend()
    ax[2].set_ylabel("reference scale")
    for a in ax:
        a.set_xlabel("obstacle height h (m)")
        a.axvspan(*family.cfg.range, color="0.92", zorder=0)
        a.grid(alpha=0.3)
    fig.suptitle(f"{family.skill}: the family's start distance, entry speed and scales (§4.2)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
