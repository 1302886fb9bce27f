"""``evaluate --stage track``: re-simulate a skill's open-loop controls and measure them.

The stored controls ã are simulated from the stored start state in a fresh
model and compared with the clip: joint and root errors, drift, CoM error,
contact timing, task success, and for the run the open-loop cycles and the
cycle closure.

Measuring changes nothing in the skill folder: ``evaluate`` prints its
metrics and writes them (and plots) only where ``--json``/``--plot`` say.
``--record`` is the one way it writes into the skill folder: the metrics
into ``skill.json`` as the stage's record (and, for parameterize,
``coverage.png``).
"""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import InputError
from terrain_runner.motion.kinematics import forward_kinematics
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.skills import SKILL_RULES, is_cyclic
from terrain_runner.tasks import TrackedClip, task_for
from terrain_runner.tracking import artifact
from terrain_runner.tracking.metrics import closure, contact_timing, fell, tracking_errors

MAX_OPEN_LOOP_CYCLES = 20


def track_metrics(
    skill: str,
    model: mujoco.MjModel,
    arrays: dict[str, np.ndarray],
    dt: float,
    fragment_steps: int,
    *,
    cycle_fragments: int | None = None,
    course: str = "flat",
    rule: artifact.ReplayRule | None = None,
) -> dict:
    """Metrics of a tracking artifact, from a fresh replay of its controls.

    ``replay_matches_artifact`` compares the replay with ``sim_qpos`` under
    ``rule`` (default: exact, as for an artifact just made on this engine).
    """
    F = fragment_steps
    rule = rule or artifact.ReplayRule(recorded=None, running=mujoco.__version__)
    rep = artifact.replay(model, arrays["start_state"], arrays["ctrl"], F)
    ref_q = arrays["ref_qpos"]
    out = tracking_errors(rep.qpos, ref_q, dt=dt)
    out["replay_matches_artifact"] = rule.close(rep.qpos, arrays["sim_qpos"])
    com_ref = forward_kinematics(ref_q[::5], fps=1.0 / (5 * dt)).com
    out["max_com_error_m"] = float(np.linalg.norm(rep.com[::5] - com_ref, axis=1).max())
    out.update(contact_timing(ref_q, dt, rep.contacts))
    fall = fell(rep.contacts, rep.qpos, allowed=ALLOWED_CONTACTS.get(skill, skeleton.FOOT_BODIES))
    out["fell_at_s"] = None if fall is None else fall * dt
    success, details = task_success(skill, model, arrays, rep, F, fall, course=course)
    out["task_success"] = success
    out["task"] = details
    if cycle_fragments:
        out.update(_cycle_metrics(model, arrays, rep, F, cycle_fragments))
    return out


#: Bodies that may touch the world during each skill without it counting as a fall.
ALLOWED_CONTACTS = {name: rules.allowed_contacts for name, rules in SKILL_RULES.items()}
STANDING_FRACTION = 0.8
#: Steps between the contact samples of :func:`body_geom_contacts`.
CONTACT_EVERY = 5


def body_geom_contacts(
    model, start_state, ctrl, F: int, *, every: int = CONTACT_EVERY
) -> list[set]:
    """Per ``every``-th step, the (body, world geom, contact height) touches of a replay.

    The same fragment-wise simulation as :func:`artifact.replay` (warm-start
    zeroed at each fragment), in a Python loop so that every contact's geom is seen.
    """
    from terrain_runner.sim.simulation import Simulation

    sim = Simulation(model)
    state = np.asarray(start_state)
    out = []
    for k in range(len(ctrl) // F):
        sim.set_state(state)
        for i in range(F):
            sim.step(ctrl[k * F + i])
            if (k * F + i + 1) % every == 0:
                out.append({(c.body, c.other, round(float(c.pos[2]), 3)) for c in sim.contacts()})
        state = sim.get_state()
    return out


def task_success(
    skill: str,
    model,
    arrays,
    rep: artifact.Replay,
    F: int,
    fall: int | None,
    *,
    course: str = "flat",
) -> tuple[bool, dict]:
    """Whether the tracked skill did its job on its course (issue criteria, §3).

    The run's task is not to fall; a clearing skill's criteria are its
    :mod:`terrain_runner.tasks` class's ``track``.
    """
    standing = STANDING_FRACTION * HumanoidConfig().standing_root_height
    if is_cyclic(skill):
        return fall is None, {"fell": fall is not None}
    touches = body_geom_contacts(model, arrays["start_state"], arrays["ctrl"], F)
    ground_end = _ground_below(course, rep.qpos[-1, :2])
    end_height = float(rep.qpos[-1, 2] - ground_end)
    details: dict = {"fell": fall is not None, "final_root_height_above_ground_m": end_height}
    task = task_for(skill)
    box = [g for g in _obstacle_geoms(model) if SKILL_RULES[skill].obstacle in g]
    clip = TrackedClip(
        touches=touches,
        obstacle_geoms=box,
        top=max(model.geom(g).pos[2] + model.geom(g).size[2] for g in box) if box else None,
        far=max(model.geom(g).pos[0] + model.geom(g).size[0] for g in box) if box else 0.0,
        end_x=float(rep.qpos[-1, 0]),
        end_height=end_height,
        standing=standing,
        fell=fall is not None,
        sample_dt=CONTACT_EVERY * model.opt.timestep,
    )
    ok, more = task.track(clip)
    details.update(more)
    return ok, details


def _obstacle_geoms(model) -> list[str]:
    names = [model.geom(i).name for i in range(model.ngeom)]
    return [n for n in names if n.startswith("obstacle_")]


def _ground_below(course: str, xy: np.ndarray) -> float:
    """Height of the course's surface (floor, step or box top) under a point."""
    from terrain_runner.world.course import get_course

    return float(get_course(course).surface_height(float(xy[0])))


def _cycle_metrics(model, arrays, rep, F: int, kc: int) -> dict:
    """Pick the simulated cycle that closes best; count its open-loop repeats.

    The cycle starts on one of the clip's cycle boundaries (a multiple of ``kc``
    fragments), where SAMCON's closure term made it repeatable, so that runs
    tracked from one clip (the run family's stride bases) share their phase."""
    states = rep.frame_states
    K = len(states) - 1
    best = None
    for i in range(0, K - kc + 1, kc):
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


def _write_json(path: str | None, metrics: dict) -> int:
    if path:
        with open(path, "w") as f:
            json.dump(metrics, f, indent=2)
        print(f"wrote {path}")
    return 0


def run_track(args: argparse.Namespace) -> int:
    """``evaluate --stage track``: replay the skill's stored controls and print their metrics."""
    from terrain_runner.tracking.recipe import load_recipe
    from terrain_runner.world.build import scene_model

    folder = artifact.skill_folder(args.skill)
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
    rule = artifact.replay_rule(entry)
    if rule.note:
        print(rule.note)
    metrics = track_metrics(
        skill,
        model,
        arrays,
        model.opt.timestep,
        F,
        cycle_fragments=entry["provenance"].get("cycle_fragments"),
        course=cfg["course"],
        rule=rule,
    )
    if args.record:  # the measured result becomes the skill's record of this stage
        artifact.write_stage(folder, "track", {**entry, "metrics": metrics})
        print(f"recorded in {folder / artifact.SKILL_FILE}")
    metrics = {
        **metrics,
        "core_seconds": entry["compute"]["core_seconds"],
        "skill": skill,
        "stage": "track",
    }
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
    return _write_json(args.json, metrics)
