"""``evaluate --stage track``: re-simulate a skill's open-loop controls and measure them.

The stored controls ã are simulated from the stored start state in a fresh
model and compared with the clip: joint and root errors, drift, CoM error,
contact timing, task success, and for the run the open-loop cycles and the
cycle closure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.tracking import artifact
from terrain_runner.tracking.metrics import closure, contact_timing, fell, tracking_errors

MAX_OPEN_LOOP_CYCLES = 20


def _ref_com(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(model)
    out = np.empty((len(qpos), 3))
    for i, q in enumerate(qpos):
        d.qpos[: len(q)] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        out[i] = d.subtree_com[model.body("pelvis").id]
    return out


def track_metrics(
    skill: str,
    model: mujoco.MjModel,
    arrays: dict[str, np.ndarray],
    dt: float,
    fragment_steps: int,
    *,
    cycle_fragments: int | None = None,
) -> dict:
    """Metrics of a tracking artifact, from a fresh replay of its controls."""
    F = fragment_steps
    rep = artifact.replay(model, arrays["start_state"], arrays["ctrl"], F)
    ref_q = arrays["ref_qpos"]
    out = tracking_errors(rep.qpos, ref_q, dt=dt)
    out["replay_matches_artifact"] = bool(np.array_equal(rep.qpos, arrays["sim_qpos"]))
    com_ref = _ref_com(model, ref_q[::5])
    out["max_com_error_m"] = float(np.linalg.norm(rep.com[::5] - com_ref, axis=1).max())
    out.update(contact_timing(ref_q, dt, rep.contacts))
    fall = fell(rep.contacts, rep.qpos)
    out["fell_at_s"] = None if fall is None else fall * dt
    out["task_success"] = _task_success(skill, model, rep, fall)
    if cycle_fragments:
        out.update(_cycle_metrics(model, arrays, rep, F, cycle_fragments))
    return out


def _task_success(skill: str, model, rep: artifact.Replay, fall: int | None) -> bool:
    if skill == "run":
        return fall is None
    # clearing skills: checked by the skill's own criterion (composition issue);
    # the tracking stage asks for an upright end state at least
    return fall is None and bool(rep.qpos[-1, 2] > 0.8 * 0.9255)


def _cycle_metrics(model, arrays, rep, F: int, kc: int) -> dict:
    """Pick the simulated cycle that closes best; count its open-loop repeats."""
    states = rep.frame_states
    K = len(states) - 1
    best = None
    for i in range(0, K - kc + 1):
        full = closure(states[i], states[i + kc], model)
        half = closure(states[i], states[i + kc // 2], model, mirror=True) if kc % 2 == 0 else None
        score = (
            full["com_vel_mps"]
            + 0.02 * full["root_orientation_deg"]
            + 0.02 * full["mean_joint_deg"]
        )
        if best is None or score < best[0]:
            best = (score, i, full, half)
    _, i0, full, half = best
    cycles = open_loop_cycles(model, states[i0], arrays["ctrl"][i0 * F : (i0 + kc) * F], F)
    return {
        "cycle_start_fragment": i0,
        "cycle_fragments": kc,
        "cycle_closure_com_vel_mps": full["com_vel_mps"],
        "cycle_closure_root_orientation_deg": full["root_orientation_deg"],
        "cycle_closure_mean_joint_deg": full["mean_joint_deg"],
        "half_cycle_closure_mirrored": half,
        "open_loop_cycles": cycles,
    }


def open_loop_cycles(model, state: np.ndarray, cycle_ctrl: np.ndarray, F: int) -> float:
    """How many repeats of one cycle's open-loop controls the character survives (max 20)."""
    r = BatchRollout(model, nthread=1)
    kc = len(cycle_ctrl) // F
    for c in range(MAX_OPEN_LOOP_CYCLES):
        rep = artifact.replay(model, state, cycle_ctrl, F, rollout=r)
        f = fell(rep.contacts, rep.qpos)
        if f is not None or rep.failed:
            return c + (0 if f is None else f / (kc * F))
        state = rep.frame_states[-1]
    return float(MAX_OPEN_LOOP_CYCLES)


STAGES = ("track",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("skill", help="skill name (run, jump, vault, drop-roll) or a skill folder")
    p.add_argument("--stage", required=True, choices=STAGES, help="which stage's result to measure")
    p.add_argument("--json", metavar="FILE", help="write the metrics to this JSON file")


def run(args: argparse.Namespace) -> int:
    from terrain_runner.tracking.recipe import load_recipe
    from terrain_runner.tracking.track import scene_model

    folder = (
        Path(args.skill)
        if Path(args.skill, artifact.SKILL_FILE).is_file()
        else artifact.skill_dir(args.skill)
    )
    doc = artifact.read_skill_json(folder)
    entry = doc["stages"].get("track")
    if entry is None:
        raise InputError(
            folder / artifact.SKILL_FILE, "no track stage: run `terrain-runner track SKILL` first"
        )
    arrays = artifact.load_tracking(folder)
    cfg = entry["config"]
    model = scene_model(cfg["course"])
    F = int(round(cfg["samcon"]["fragment_duration"] / model.opt.timestep))
    recipe_path = folder / "recipe.yaml"
    skill = load_recipe(recipe_path).skill if recipe_path.is_file() else folder.name
    metrics = track_metrics(
        skill,
        model,
        arrays,
        model.opt.timestep,
        F,
        cycle_fragments=entry["provenance"].get("cycle_fragments"),
    )
    # the measured result is the skill's record of this stage
    artifact.write_stage(folder, "track", {**entry, "metrics": metrics})
    metrics = {**metrics, "core_seconds": entry["compute"]["core_seconds"], "skill": skill, "stage": "track"}
    for k in (
        "mean_joint_error_deg",
        "max_root_height_error_m",
        "max_heading_error_deg",
        "max_pelvis_yaw_error_deg",
        "max_root_drift_m",
        "max_com_error_m",
        "contacts_matched",
        "task_success",
        "open_loop_cycles",
        "cycle_closure_com_vel_mps",
        "core_seconds",
    ):
        if k in metrics:
            v = metrics[k]
            print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(metrics, f, indent=2)
        print(f"wrote {args.json}")
    return 0
