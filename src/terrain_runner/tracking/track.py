"""``terrain-runner track SKILL``: SAMCON tracking of a skill's clip (§3).

Reads ``skills/<skill>/recipe.yaml`` (clip, edits, course, settings), runs
SAMCON with a progress bar, checkpointing after every fragment to the skill
folder (re-running resumes), then writes the artifact (``tracking.npz``),
``skill.json`` (config, provenance, metrics, compute) and a plot of the cost
per fragment (``tracking_cost.png``).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import os
import platform
import shutil
import time
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner import __version__
from terrain_runner.errors import InputError, TerrainRunnerError
from terrain_runner.tracking import artifact
from terrain_runner.tracking.recipe import SKILLS, Recipe, build_clip, load_recipe
from terrain_runner.tracking.reference import TrackingReference, build_reference
from terrain_runner.tracking.samcon import Samcon, SamconConfig
from terrain_runner.world.build import scene_model


def cycle_fragments(recipe: Recipe, ref: TrackingReference) -> int | None:
    """Fragments per cycle of a cyclic skill: SAMCON's ``cycle_fragments`` if set,
    else from the recipe's ``looped`` edit."""
    if not recipe.cyclic:
        return None
    if recipe.samcon.get("cycle_fragments"):
        return int(recipe.samcon["cycle_fragments"])
    cycles = next((a["cycles"] for n, a in recipe.edits if n == "looped"), 1)
    return max(1, int(round(ref.n_fragments / cycles)))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("skill", help=f"skill name ({', '.join(SKILLS)}) or a skill folder")
    p.add_argument("--clip", help="clip file to track instead of the recipe's")
    p.add_argument("--course", help="course instead of the recipe's")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="skill folder to write (default skills/SKILL); a new one gets a copy of "
        "SKILL's recipe.yaml",
    )
    p.add_argument("--samples", type=int, help="SAMCON samples per fragment (N)")
    p.add_argument("--saved", type=int, help="SAMCON saved states (n_s)")
    p.add_argument("--passes", type=int, help="SAMCON passes")
    p.add_argument("--seed", type=int, help="sampler seed")
    p.add_argument("--threads", type=int, help="simulation threads (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _skill_source(skill: str) -> Path:
    """The folder whose ``recipe.yaml`` describes ``skill`` (a skill folder or a name)."""
    return artifact.skill_folder(skill, marker="recipe.yaml")


def run(args: argparse.Namespace) -> int:
    source = _skill_source(args.skill)
    folder = Path(args.out) if args.out else source
    recipe_path = folder / "recipe.yaml"
    if not recipe_path.is_file():  # --out a new folder: the skill's own recipe, copied there
        recipe_path = source / "recipe.yaml"
    if not recipe_path.is_file():
        raise InputError(
            recipe_path,
            f"no recipe for {args.skill!r}: give a skill name ({', '.join(SKILLS)}) "
            "or a folder with a recipe.yaml",
        )
    recipe = load_recipe(recipe_path)
    overrides = {
        k: v
        for k, v in {
            "n_samples": args.samples,
            "n_saved": args.saved,
            "n_passes": args.passes,
            "seed": args.seed,
            "nthread": args.threads,
        }.items()
        if v is not None
    }
    try:
        cfg = recipe.samcon_config(**overrides)
    except ValueError as e:
        raise InputError(recipe_path, f"samcon: {e}") from None
    created = not folder.exists()
    if recipe_path.parent != folder:
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(recipe_path, folder / "recipe.yaml")
    try:
        result = track(
            recipe,
            cfg,
            folder,
            clip_path=args.clip,
            course=args.course,
            fresh=args.fresh,
            quiet=args.quiet,
        )
    except TerrainRunnerError:
        if created:  # bad input (a clip, a course): leave no half-made folder behind
            shutil.rmtree(folder, ignore_errors=True)
        raise
    m = result["metrics"]
    print(
        f"{recipe.skill}: mean joint error {m['mean_joint_error_deg']:.1f} deg, "
        f"root height error <= {m['max_root_height_error_m']:.3f} m, heading <= {m['max_heading_error_deg']:.1f} deg, "
        f"drift <= {m['max_root_drift_m']:.2f} m, contacts matched {100 * m['contacts_matched']:.0f} %, "
        f"task success {m['task_success']}"
    )
    c = result["compute"]
    print(
        f"compute: {c['core_seconds']:.0f} core-s ({c['wall_seconds']:.0f} s wall), "
        f"{c['sim_steps_per_s']:.0f} simulated steps/s ({100 * c['sim_fraction']:.0f} % of the time in simulation)"
    )
    print(f"wrote {folder / artifact.TRACK_FILE}, {folder / artifact.SKILL_FILE}")
    return 0


def track(
    recipe: Recipe,
    cfg: SamconConfig,
    folder: Path,
    *,
    clip_path: str | None = None,
    course: str | None = None,
    fresh: bool = False,
    quiet: bool = False,
) -> dict:
    """Run (or resume) SAMCON and write the artifact; returns the ``track`` stage entry."""
    from terrain_runner.tracking.evaluate import track_metrics

    t_setup = time.process_time()
    clip = build_clip(recipe, clip_path=clip_path)
    course = course or recipe.course
    model = scene_model(course)
    ref = build_reference(clip, fragment_duration=cfg.fragment_duration, dt=model.opt.timestep)
    start_state, start_info = None, None
    if recipe.start is not None:  # the run's own state at the switch (§5's second round)
        start_state, start_info = handover_start_state(recipe, folder, model, ref)
    samcon = Samcon(model, ref, cfg, out_dir=folder, start_state=start_state)
    if fresh and samcon.checkpoint_path().is_file():
        samcon.checkpoint_path().unlink()
    resumed = samcon.load_checkpoint()
    setup_core = time.process_time() - t_setup

    # sample, with a progress bar over all fragments of all passes
    total = cfg.n_passes * ref.n_fragments
    done = samcon.pass_index * ref.n_fragments + (0 if samcon.current is None else samcon.current.k)
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=done, desc=f"track {recipe.skill}", unit="fragment")
        if resumed:
            bar.write(f"resumed from {samcon.checkpoint_path()} at pass {samcon.pass_index}")

    def progress(p, k, cost):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(pass_=p, cost=f"{cost:.1f}")

    best = samcon.run(progress)
    if bar is not None:
        bar.close()

    # replay the best path in a fresh model: the reference s̃ and ã
    t0 = time.process_time()
    ctrl = samcon.controls_of(best.deltas)
    rep = artifact.replay(model, samcon.start_state, ctrl, ref.fragment_steps)
    arrays = {
        "start_state": samcon.start_state,
        "deltas": best.deltas,
        "ctrl": ctrl,
        "ref_qpos": ref.qpos,
        "ref_qvel": ref.qvel,
        "sim_qpos": rep.qpos,
        "sim_qvel": rep.qvel,
        "sim_contacts": rep.contacts,
        "frame_states": rep.frame_states,
        "fragment_cost": best.fragment_cost,
    }
    artifact.save_tracking(folder, arrays)
    kc = cycle_fragments(recipe, ref)
    metrics = track_metrics(
        recipe.skill, model, arrays, ref.dt, ref.fragment_steps, cycle_fragments=kc
    )
    post_core = time.process_time() - t0

    _plot_costs(folder / "tracking_cost.png", samcon, recipe.skill)
    compute = {
        "core_seconds": samcon.core_seconds + setup_core + post_core,
        "sampling_core_seconds": samcon.core_seconds,
        "wall_seconds": samcon.wall_seconds,
        "sim_steps": samcon.sim_steps,
        "sim_steps_per_s": samcon.sim_steps / max(samcon.wall_seconds, 1e-9),
        "sim_fraction": samcon.sim_wall_seconds / max(samcon.wall_seconds, 1e-9),
        "threads": samcon.rollout.nthread,
        "machine": f"{platform.machine()} {os.cpu_count()} cpus",
    }
    entry = {
        "config": {"recipe": recipe.to_dict(), "samcon": cfg.to_dict(), "course": course},
        "provenance": {
            "clip": clip_path or recipe.clip,
            "clip_sha256": _sha256(clip.source.split(" [")[0]),
            "clip_source": clip.source,
            "terrain_runner": __version__,
            "mujoco": mujoco.__version__,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": f"terrain-runner track {recipe.skill}",
            "passes": samcon.history,
            "cycle_fragments": kc,
            "start": start_info or {"from": "the clip's first frame"},
        },
        "metrics": metrics,
        "compute": compute,
    }
    artifact.write_stage(folder, "track", entry, skill=recipe.skill)
    return entry


def handover_start_state(recipe: Recipe, folder: Path, model, ref) -> tuple[np.ndarray, dict]:
    """The recipe's ``start``: the run family's state at the switch, carried to the
    clip's first stance foot (:func:`~terrain_runner.compose.handover.handover_start`)."""
    from terrain_runner.compose.handover import HandoverStart, handover_start
    from terrain_runner.skills import SKILL_RULES

    try:
        cfg = HandoverStart.from_dict(recipe.start)
    except (TypeError, ValueError) as e:
        raise InputError(recipe.path, f"start: {e}") from None
    rules = SKILL_RULES.get(recipe.skill)
    if rules is None or rules.cyclic:
        raise InputError(recipe.path, "start: only a clearing skill starts from the run's state")
    ground = 0.0
    if rules.starts_on_obstacle:  # the ground under the clip's first frame: the ledge
        from terrain_runner.world.course import get_course

        ground = float(get_course(recipe.course).ground_height(float(ref.qpos[0, 0])))
    return handover_start(folder, model, ref.qpos[0], ref.qvel[0], cfg, ground=ground)


def _sha256(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except OSError:
        return None


def _plot_costs(path: Path, samcon: Samcon, skill: str) -> None:
    """Cost of the best saved sample per fragment, one line per pass."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=110)
    t = (np.arange(samcon.K) + 1) * samcon.ref.fragment_duration
    for h in samcon.history:
        fb = h["fragment_best"]
        ax.plot(t[: len(fb)], fb, lw=1, alpha=0.6, label=f"pass {h['pass']}")
    if samcon.best is not None:
        ax.plot(t, samcon.best.fragment_cost, "k-", lw=2, label="chosen path")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("SAMCON cost per fragment")
    ax.set_title(f"{skill}: tracking cost")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
