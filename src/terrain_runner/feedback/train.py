"""``terrain-runner feedback SKILL``: learn the skill's reduced-order feedback.

Reads the tracked reference (``skills/SKILL/tracking.npz``, from ``terrain-runner
track``) and learns δa = M_ap · M_sp · δs + â (Eqs. 1–3) by the method the
recipe's ``feedback:`` section names:

* ``method: guided`` (the run): one linear law per control fragment, refitted
  over rounds on soft-min look-ahead labels sampled around the law itself
  (:mod:`terrain_runner.feedback.guided_law`), checkpointed after every round;
  the law runs under the recipe's ``foresight`` settings
  (:mod:`terrain_runner.feedback.foresight`);
* ``method: distill`` (the clearing skills): one linear law per
  control fragment, regressed on sampling-based control from noisy starts and
  refined by DAgger rounds (:mod:`terrain_runner.feedback.distill`); labels
  are checkpointed, so more rounds resume;
* ``method: cma`` (the default, the paper's route): staged, noisy CMA-ES
  (:mod:`terrain_runner.feedback.learn`), checkpointed after every generation
  and resumed when run again; ``--generations N`` stops after N more
  generations (the checkpoint and the best policy so far are written either
  way), so a long run can be spread over sessions.

It writes ``feedback.npz`` (the matrices), a ``feedback`` stage in
``skill.json`` (structure, settings, learning history, compute) and, for
CMA-ES, ``feedback_learning.png``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time
from pathlib import Path

import mujoco

from terrain_runner import __version__
from terrain_runner.errors import InputError
from terrain_runner.feedback.learn import CHECKPOINT, FeedbackLearner
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import (  # noqa: F401 (re-exported for old callers)
    POLICY_FILE,
    load_setup,
    make_learner,
    make_loop,
    require_policy,
    skill_folder,
)
from terrain_runner.feedback.skills import FeedbackSetup
from terrain_runner.skills import is_cyclic
from terrain_runner.tracking import artifact


def add_arguments(p: argparse.ArgumentParser) -> None:
    from terrain_runner.tracking.recipe import SKILLS

    p.add_argument(
        "skill",
        help=f"skill name ({', '.join(SKILLS)}) or a skill folder; the recipe's feedback: "
        "section picks the method (guided, distill or cma)",
    )
    p.add_argument(
        "--generations",
        type=int,
        help="stop after this many more CMA-ES generations (method guided: rounds)",
    )
    p.add_argument("--threads", type=int, help="simulation threads (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run_distill(folder: Path, skill: str, model, ref, setup: FeedbackSetup, args) -> int:
    """``feedback`` with method "distill": sampling control, then a regression per fragment."""
    from terrain_runner.feedback.distill import CHECKPOINT, DistillConfig, distill

    cfg = DistillConfig.from_dict(setup.distill or {})
    loop = make_loop(skill, model, ref, setup, nthread=args.threads)
    task = None
    if not is_cyclic(skill):
        from terrain_runner.feedback.clearing import ClearingTask

        task = ClearingTask(skill, loop)
    checkpoint = folder / CHECKPOINT
    if args.fresh and checkpoint.exists():
        checkpoint.unlink()
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(desc=f"distill {skill}", unit="fragment", dynamic_ncols=True)

    def progress(done, total):
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    t_wall = time.perf_counter()
    try:
        policy, stats = distill(
            loop,
            ref.start_state,
            cfg,
            task=task,
            progress=progress if bar is not None else None,
            checkpoint=checkpoint,
        )
    except ValueError as e:
        raise InputError(
            folder / "recipe.yaml", f"feedback distill: {e}; try more starts or samples"
        ) from None
    if bar is not None:
        bar.close()
    policy.save(folder / POLICY_FILE)
    entry = {
        "complete": True,
        "method": "distill",
        "chosen": "distilled",
        "config": {**setup.to_dict(), "distill": cfg.to_dict()},
        "provenance": {
            "terrain_runner": __version__,
            "mujoco": mujoco.__version__,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": f"terrain-runner feedback {skill}",
            "distill": stats,
        },
        "compute": {
            "core_seconds": stats["core_seconds"],
            "wall_seconds": time.perf_counter() - t_wall,
            "sim_steps": stats["sim_steps"],
            "machine": f"{platform.machine()} {os.cpu_count()} cpus",
        },
    }
    artifact.write_stage(folder, "feedback", entry)
    if stats["resumed_rounds"] is not None:
        print(
            f"resumed from {checkpoint}: its first pass and {stats['resumed_rounds']} "
            f"DAgger round(s) were reused"
        )
    print(
        f"{skill}: distilled feedback ({ref.K} fragment laws) from sampling control that "
        f"succeeded from {stats['sampled_control_success']:.0%} of {cfg.starts} noisy starts; "
        f"wrote {folder / POLICY_FILE}"
    )
    return 0


def run_guided(folder: Path, skill: str, model, ref, setup: FeedbackSetup, args) -> int:
    """``feedback`` with method "guided": rounds of look-ahead labels around the law, refitted.

    Checkpoints after every round (``guided_checkpoint.npz``) and resumes from
    it; the law is the one the foresight controller runs around.
    """
    from terrain_runner.feedback.guided_law import CHECKPOINT, GuidedLaw, GuidedLawConfig

    cfg = GuidedLawConfig.from_dict(setup.guided)
    loop = make_loop(skill, model, ref, setup, nthread=args.threads)
    learner = GuidedLaw(loop, ref.start_state, cfg)
    checkpoint = folder / CHECKPOINT
    if args.fresh:
        checkpoint.unlink(missing_ok=True)
    resumed = learner.load(checkpoint)
    stop_at = (
        cfg.rounds
        if args.generations is None
        else min(cfg.rounds, learner.round + args.generations)
    )
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(
            total=cfg.rounds * cfg.fragments,
            initial=learner.round * cfg.fragments,
            desc=f"guided {skill}",
            unit="fragment",
            dynamic_ncols=True,
        )
        if resumed:
            bar.write(f"resumed from {checkpoint} at round {learner.round}")
    t_wall = time.perf_counter()
    while learner.round < stop_at:
        r = learner.round
        rec = learner.step(tick=(lambda: bar.update(1)) if bar is not None else None)
        learner.save(checkpoint)
        if bar is not None:
            bar.n = (r + 1) * cfg.fragments
            bar.set_postfix(law_cycles=f"{rec['law_alone_median_cycles']:.2f}")
            bar.refresh()
        else:
            print(
                f"round {rec['round']}: {rec['labels']} labels, the law alone runs a median "
                f"{rec['law_alone_median_cycles']:.2f} cycles, {rec['core_seconds']:.0f} core-s",
                flush=True,
            )
    if bar is not None:
        bar.close()
    learner.policy.save(folder / POLICY_FILE)
    entry = {
        "complete": learner.done,
        "method": "guided",
        "config": {**setup.to_dict(), "guided": cfg.to_dict()},
        "provenance": {
            "terrain_runner": __version__,
            "mujoco": mujoco.__version__,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": f"terrain-runner feedback {skill}",
            "history": learner.history,
        },
        "compute": {
            "core_seconds": learner.core_seconds,
            "wall_seconds_this_run": time.perf_counter() - t_wall,
            "sim_steps": learner.sim_steps,
            "machine": f"{platform.machine()} {os.cpu_count()} cpus",
        },
    }
    artifact.write_stage(folder, "feedback", entry)
    state = "complete" if learner.done else f"partial, round {learner.round}/{cfg.rounds}"
    print(
        f"{skill}: guided law {state} ({learner.round} rounds, {learner.core_seconds:.0f} core-s); "
        f"wrote {folder / POLICY_FILE}"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    folder = skill_folder(args.skill)
    skill, track, model, ref, setup = load_setup(folder)
    if setup.method == "distill":
        return run_distill(folder, skill, model, ref, setup, args)
    if setup.method == "guided":
        return run_guided(folder, skill, model, ref, setup, args)
    loop, targets, learner = make_learner(folder, skill, model, ref, setup, nthread=args.threads)
    resumed = False
    if args.fresh:
        (folder / CHECKPOINT).unlink(missing_ok=True)
    else:
        resumed = learner.load_checkpoint()
    total = setup.learn.total_generations
    stop_at = (
        total if args.generations is None else min(total, learner.generation + args.generations)
    )
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=learner.generation, desc=f"feedback {skill}", unit="gen")
        if resumed:
            bar.write(f"resumed from {folder / CHECKPOINT} at generation {learner.generation}")
    while learner.generation < stop_at:
        rec = learner.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(
                stage=rec["stage_cycles"],
                cycles=f"{rec['best_cycles_mean']:.1f}",
                f=f"{rec['best_f']:.2f}",
            )
        else:
            print(
                f"gen {rec['generation']} stage {rec['stage_cycles']} best {rec['best_f']:.3f} "
                f"cycles {rec['best_cycles_mean']:.2f} (min {rec['best_cycles_min']:.2f}) "
                f"sigma {rec['sigma']:.3f} core-s {rec['core_seconds']:.0f}",
                flush=True,
            )
    if bar is not None:
        bar.close()
    entry = finish(folder, skill, learner, setup, targets)
    state = "complete" if entry["complete"] else f"partial, generation {learner.generation}/{total}"
    print(
        f"{skill}: feedback {state}; wrote {folder / POLICY_FILE} and the feedback stage of skill.json"
    )
    return 0


def finish(
    folder: Path, skill: str, learner: FeedbackLearner, setup: FeedbackSetup, targets
) -> dict:
    """Store the policy and the stage record (also for a partial run).

    The stored policy is the best on a validation set of noisy starts (its own
    seed) among the last generation's best, CMA's mean and no feedback at
    all: a policy that fitted its training draws is not stored over a better one.
    """
    candidates = {"generation_best": learner.policy}
    mean = learner.mean_policy()
    if mean is not None:
        candidates["cma_mean"] = mean
    candidates["open_loop"] = FeedbackPolicy.zero(setup.structure)
    chosen, scores = learner.validate(candidates)
    candidates[chosen].save(folder / POLICY_FILE)
    entry = {
        "complete": learner.done,
        "chosen": chosen,
        "validation": scores,
        "config": setup.to_dict(),
        "targets": None
        if targets is None
        else {
            "turn_rad": targets.turn,
            "speed_mps": targets.speed,
            "step_frequency_hz": targets.step_frequency,
            "cycle_s": targets.cycle_duration,
        },
        "provenance": {
            "terrain_runner": __version__,
            "mujoco": mujoco.__version__,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": f"terrain-runner feedback {skill}",
            "generation": learner.generation,
            "stage_cycles": setup.learn.stages[learner.stage],
            "history": learner.history,
        },
        "compute": {
            "core_seconds": learner.core_seconds,
            "wall_seconds": learner.wall_seconds,
            "sim_steps": int(learner.loop.steps_simulated),
            "machine": f"{platform.machine()} {os.cpu_count()} cpus",
        },
    }
    doc = artifact.read_skill_json(folder)
    old = doc["stages"].get("feedback") or {}
    if "metrics" in old and old.get("provenance", {}).get("generation") == learner.generation:
        entry["metrics"] = old["metrics"]
    artifact.write_stage(folder, "feedback", entry)
    _plot(folder / "feedback_learning.png", learner.history, skill)
    return entry


def _plot(path: Path, history: list[dict], skill: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not history:
        return
    g = [h["generation"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2), dpi=110)
    ax[0].plot(g, [h["best_f"] for h in history], label="best")
    ax[0].plot(g, [h["median_f"] for h in history], label="median", alpha=0.6)
    ax[0].set_xlabel("generation")
    ax[0].set_ylabel("Eq. 8 cost")
    ax[0].legend(fontsize=7)
    ax[1].plot(g, [h["best_cycles_mean"] for h in history], label="best candidate, mean")
    ax[1].plot(g, [h["best_cycles_min"] for h in history], label="best candidate, worst trial")
    ax[1].plot(g, [h["stage_cycles"] for h in history], "k--", lw=1, label="stage goal")
    ax[1].set_xlabel("generation")
    ax[1].set_ylabel("cycles survived (noisy starts)")
    ax[1].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f"{skill}: feedback learning (CMA-ES)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
