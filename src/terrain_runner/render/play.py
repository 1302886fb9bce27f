"""``terrain-runner play``: play a clip (or simulate it) to an mp4 and a PNG strip.

Kinematic playback poses the character at the clip's frames, resampled to the
video's frame rate. ``--simulate`` starts the physics at the clip's first
frame and drives the servos with PD targets taken from the clip (pose plus
the velocity lead, ``target = q̃ + (kd/kp) q̃̇``, ALGORITHMS.md "PD lag"), with
no feedback; the clip is shown beside it as a transparent ghost.

Clip formats, by extension (and content for ``.npz``):

* ``.txt``/``.json``: a DeepMimic clip (:func:`~terrain_runner.motion.deepmimic.load_deepmimic`);
* ``.npz``: a saved :class:`~terrain_runner.motion.clip.MotionClip`; a
  generated keypoint file (``keypoint_names``) or the LAAS joint positions
  (``joint_names``, one take chosen with ``--take``), read by
  :mod:`terrain_runner.motion.keypoint_files` and retargeted;
* ``.bvh``: a BVH take (:func:`terrain_runner.motion.bvh.load_bvh_track`), retargeted.

A skill folder (``skills/<skill>``, holding ``skill.json`` and the tracking
artifact ``tracking.npz``) plays the *simulated* reference ``sim_qpos`` that
``terrain-runner track`` stored, on the skill's course, with the clip it
tracked (``ref_qpos``) as the ghost. ``--replay`` re-simulates the stored
controls in a fresh model instead (:func:`terrain_runner.tracking.artifact.replay`)
and says whether the result is bit-identical to ``sim_qpos``.

Retargeting is :func:`terrain_runner.motion.retarget.retarget_track`. Each of
those modules is imported only when needed; where one is missing, the
command says so. A box obstacle that a keypoint file carries (the speed
vault's) is added to the flat scene.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import InputError, RenderError
from terrain_runner.render.argtypes import even_size, positive
from terrain_runner.render.playback import (  # noqa: F401 (re-exported: the command's helpers)
    MIN_LOOP_SECONDS,
    Scene,
    SimulatedPlayback,
    SkillPlayback,
    _track_box,
    add_clip_obstacle,
    build_scene_spec,
    frame_times,
    load_clip,
    load_skill_playback,
    playback_clip,
    simulate_clip,
)
from terrain_runner.tracking.artifact import is_skill_folder, read_skill_course

#: Frames in the strip.
STRIP_TILES = 10

# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "clip",
        help="clip file (DeepMimic .txt, MotionClip/keypoint .npz, .bvh), a shipped clip's "
        "name, or a skill folder (skills/SKILL: plays its tracked simulation)",
    )
    p.add_argument("--course", help="course name or YAML file (default: flat ground)")
    p.add_argument(
        "--simulate",
        action="store_true",
        help="simulate PD tracking of the clip from its first frame; the clip is the ghost",
    )
    p.add_argument("--video", metavar="OUT.mp4", help="write an mp4 here")
    p.add_argument(
        "--strip",
        metavar="OUT.png",
        help="film strip of every Nth frame (default: VIDEO with .png)",
    )
    p.add_argument(
        "--json", metavar="OUT.json", help="write a JSON report of the clip (and simulation)"
    )
    p.add_argument("--viewer", action="store_true", help="open the interactive MuJoCo viewer")
    p.add_argument("--fps", type=positive, default=30.0, help="video frame rate (default 30)")
    p.add_argument(
        "--seconds",
        type=positive,
        help=f"duration; looping clips repeat (default: once, or >= {MIN_LOOP_SECONDS:g} s of cycles)",
    )
    p.add_argument("--width", type=even_size, default=640, help="frame width (default 640)")
    p.add_argument("--height", type=even_size, default=360, help="frame height (default 360)")
    p.add_argument(
        "--ghost-offset",
        type=float,
        default=None,
        metavar="DY",
        help="with --simulate or a skill folder: shift the ghost sideways by DY m (default: "
        f"{FEEDBACK_GHOST_OFFSET:g} with --feedback, the two characters side by side; "
        "else 0, overlapping the clip)",
    )
    p.add_argument(
        "--replay",
        action="store_true",
        help="skill folder: re-simulate the stored controls in a fresh model instead of "
        "showing the stored simulation, and say whether they match (exit 1 if not)",
    )
    p.add_argument(
        "--feedback",
        action="store_true",
        help="skill folder: simulate its learned feedback policy (closed loop) beside the "
        "open-loop reference from the same start (the ghost)",
    )
    p.add_argument(
        "--cycles", type=int, default=5, help="with --feedback: run cycles to simulate (default 5)"
    )
    p.add_argument(
        "--noise-seed",
        type=int,
        help="with --feedback: start from the reference start with the harness's start-state "
        "noise drawn with this seed (default: the exact reference start)",
    )
    p.add_argument(
        "--push",
        type=float,
        metavar="N",
        help="with --feedback: push the pelvis horizontally with this force (N) for 0.1 s, "
        "the robustness harness's push, drawn as an arrow; both characters get it",
    )
    p.add_argument(
        "--push-at", type=float, default=1.0, metavar="S", help="push start time (s, default 1)"
    )
    p.add_argument(
        "--push-dir",
        type=float,
        default=90.0,
        metavar="DEG",
        help="push direction, degrees from the world x axis (default 90: to the left)",
    )
    p.add_argument(
        "--obstacle-height",
        type=float,
        metavar="H",
        help="with --feedback on a clearing skill: simulate its parameterized family at "
        "obstacle height H m (family.npz), beside the unparameterized controller at H (the ghost)",
    )
    p.add_argument(
        "--speed",
        type=float,
        metavar="V",
        help="with --feedback on the run: run its family (family.npz) at V m/s "
        "(default: the clip's speed when --turn is given)",
    )
    p.add_argument(
        "--turn",
        type=float,
        metavar="DEG",
        help="with --feedback on the run: turn DEG degrees every running step (left > 0)",
    )
    p.add_argument("--take", help="which clip of a multi-clip file (LAAS .npz), e.g. sv01")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _check_outputs(args: argparse.Namespace) -> str | None:
    """Check that there is something to do and where to write it; the strip's path."""
    if not args.video and not args.viewer and not args.json:
        raise InputError(
            args.clip, "nothing to do: give --video OUT.mp4, --json OUT.json or --viewer"
        )
    if args.viewer and not _has_display():
        raise RenderError(
            "--viewer needs a display, and neither $DISPLAY nor $WAYLAND_DISPLAY is set "
            "(use --video to render offscreen)"
        )
    strip_path = args.strip
    if args.video and strip_path is None:
        strip_path = os.path.splitext(args.video)[0] + ".png"
    for out in (args.video, strip_path, args.json):
        if out:
            parent = os.path.dirname(os.path.abspath(out))
            try:
                os.makedirs(parent, exist_ok=True)
            except OSError as e:
                raise InputError(out, f"cannot write here: {e.strerror}") from None
    return strip_path


#: Default sideways offset (m) of the ghost with --feedback: the open loop
#: stands beside the policy, not inside it.
FEEDBACK_GHOST_OFFSET = 1.2


def run(args: argparse.Namespace) -> int:
    if args.ghost_offset is None:
        args.ghost_offset = FEEDBACK_GHOST_OFFSET if args.feedback else 0.0
    if getattr(args, "speed", None) is not None or getattr(args, "turn", None) is not None:
        if not (is_skill_folder(args.clip) and args.feedback):
            raise InputError("--speed/--turn", "need --feedback and the run's skill folder")
        return run_speed_turn(args)
    if is_skill_folder(args.clip) and args.feedback and args.obstacle_height is not None:
        return run_family(args)
    if args.obstacle_height is not None:
        raise InputError("--obstacle-height", "needs --feedback and a clearing skill's folder")
    if is_skill_folder(args.clip) and args.feedback:
        return run_feedback(args)
    if args.feedback:
        raise InputError(args.clip, "--feedback needs a skill folder (skills/SKILL)")
    if is_skill_folder(args.clip):
        return run_skill(args)
    if args.replay:
        raise InputError(args.clip, "--replay needs a skill folder (skills/SKILL)")
    cfg = HumanoidConfig()
    # cheap checks first: input, outputs, display
    clip = load_clip(args.clip, take=args.take)
    strip_path = _check_outputs(args)

    played = playback_clip(clip, args.seconds)
    duration = args.seconds if args.seconds is not None else played.duration
    times = frame_times(min(duration, played.duration), args.fps)
    if args.seconds is not None and args.seconds > played.duration + 1e-6 and not clip.loop:
        print(
            f"note: {clip.name or args.clip} is {played.duration:.2f} s long and does not loop",
            file=sys.stderr,
        )
    scene = build_scene_spec(args.course, cfg=cfg)
    box = _track_box(clip.meta.get("obstacle")) if args.course is None else None
    if box is not None:  # the box the clip was captured (or generated) with
        add_clip_obstacle(scene.spec, box, friction=cfg.friction)
    if scene.ground_z:  # clips are recorded on flat ground: start on the start ground
        lift = np.zeros(skeleton.NQ)
        lift[2] = scene.ground_z
        played = played.replace(qpos=played.qpos + lift)
    physics = scene.spec.compile()
    qa = int(physics.joint("root").qposadr[0])

    # the poses to show
    report = {
        "clip": clip.name or str(args.clip),
        "source": clip.source,
        "course": scene.name,
        "frames": clip.n_frames,
        "duration_s": clip.duration,
        "loop": clip.loop,
        "mean_speed_mps": clip.mean_speed(),
        "played_s": float(times[-1]) if len(times) else 0.0,
        "simulated": bool(args.simulate),
    }
    if args.simulate:
        t0 = time.perf_counter()
        sim = simulate_clip(physics, played, times)
        wall = time.perf_counter() - t0
        qpos, ghost = sim.qpos, sim.reference
        err = np.linalg.norm(sim.qpos[:, :2] - sim.reference[:, :2], axis=1)
        report.update(
            {
                "controller": "open loop: clip pose as PD targets, no feedback",
                "fell": sim.fell_at is not None,
                "fell_at_s": sim.fell_at,
                "max_root_drift_m": float(err.max()),
                "sim_wall_s": wall,
                "realtime_factor": report["played_s"] / wall if wall > 0 else None,
            }
        )
        note = f"fell at {sim.fell_at:.2f} s" if sim.fell_at is not None else "did not fall"
        print(f"simulate: open loop (no feedback yet): {note}", file=sys.stderr)
    else:
        ref = played.sample(times)
        qpos = np.tile(physics.qpos0, (len(times), 1))
        qpos[:, qa : qa + skeleton.NQ] = ref
        ghost = None

    if args.video:
        _write_video(args, scene.spec, cfg, qpos, ghost, times, strip_path)
    if args.viewer:
        _run_viewer(scene.spec, cfg, qpos, ghost, args)
    if args.json:
        report["video"] = args.video
        report["strip"] = strip_path if args.video else None
        _write_report(args.json, report)
    return 0


def run_skill(args: argparse.Namespace) -> int:
    """Play a skill folder's simulated reference, the clip beside it as the ghost."""
    cfg = HumanoidConfig()
    folder = Path(args.clip)
    # cheap checks first: the artifact is there, outputs, display
    _, course = read_skill_course(folder)
    if args.course is not None and args.course != course:
        raise InputError(args.clip, f"--course {args.course}: the skill was tracked on {course!r}")
    strip_path = _check_outputs(args)
    t0 = time.perf_counter()
    pb = load_skill_playback(folder, replay=args.replay)
    wall = time.perf_counter() - t0
    if pb.replayed:
        steps = len(pb.qpos) - 1
        if pb.replay_note:
            print(pb.replay_note, file=sys.stderr)
        if pb.replay_matches and pb.replay_note:
            verdict = (
                f"within tolerance of the stored sim_qpos (max |dq| = {pb.replay_max_diff:.3g}), "
                "same contacts"
            )
        elif pb.replay_matches:
            verdict = "bit-identical to the stored sim_qpos and sim_contacts"
        else:
            verdict = f"DIFFERS from the stored sim_qpos (max |dq| = {pb.replay_max_diff:.3g})"
        print(
            f"replay: re-simulated {steps} steps in a fresh model ({wall:.1f} s): {verdict}",
            file=sys.stderr,
        )
    duration = pb.duration if args.seconds is None else min(args.seconds, pb.duration)
    if args.seconds is not None and args.seconds > pb.duration + 1e-6:
        print(f"note: the {pb.skill} artifact is {pb.duration:.2f} s long", file=sys.stderr)
    times = frame_times(duration, args.fps)
    played_s = float(times[-1])
    qpos, ghost = pb.frames(times)
    fell_at = pb.fell_at(played_s)
    drift = pb.root_drift(played_s)
    note = f"fell at {fell_at:.2f} s" if fell_at is not None else "did not fall"
    print(
        f"{pb.skill} on {pb.course}: {played_s:.2f} s simulated "
        f"({'replayed' if pb.replayed else 'stored'}), {note}, "
        f"root drift <= {drift.max():.2f} m",
        file=sys.stderr,
    )

    scene = build_scene_spec(pb.course, cfg=cfg)
    if args.video:
        _write_video(args, scene.spec, cfg, qpos, ghost, times, strip_path)
    if args.viewer:
        _run_viewer(scene.spec, cfg, qpos, ghost, args)
    if args.json:
        report = {
            "skill": pb.skill,
            "folder": str(folder),
            "course": pb.course,
            "duration_s": pb.duration,
            "played_s": played_s,
            "fps": args.fps,
            "frames": len(times),
            "simulated": True,
            "replayed": pb.replayed,
            "replay_matches": pb.replay_matches,
            "replay_exact": None if not pb.replayed else pb.replay_note is None,
            "replay_max_diff": pb.replay_max_diff,
            "fell": fell_at is not None,
            "fell_at_s": fell_at,
            "max_root_drift_m": float(drift.max()),
            "final_root_drift_m": float(drift[-1]),
            "video": args.video,
            "strip": strip_path if args.video else None,
        }
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
        print(f"wrote {args.json}", file=sys.stderr)
    return 1 if pb.replay_matches is False else 0


def _held(q: np.ndarray) -> np.ndarray:
    """Per-step qpos with NaN rows (after a fall) replaced by the last finite one."""
    q = np.array(q)
    ok = ~np.isnan(q).any(axis=1)
    last = np.maximum.accumulate(np.where(ok, np.arange(len(q)), 0))
    return q[last]


def run_feedback(args: argparse.Namespace) -> int:
    """Simulate a skill's feedback policy (closed loop) and its open loop from one start."""
    from terrain_runner.feedback.closedloop import Push, perturb_states
    from terrain_runner.feedback.policy import FeedbackPolicy
    from terrain_runner.feedback.setup import POLICY_FILE, load_setup, make_loop, require_policy

    folder = Path(args.clip)
    require_policy(folder)
    if args.cycles < 1:
        raise InputError("--cycles", "must be at least 1")
    strip_path = _check_outputs(args)
    cfg = HumanoidConfig()
    skill, track, model, ref, setup = load_setup(folder)
    policy = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
    loop = make_loop(skill, model, ref, setup, nthread=1)
    start = ref.start_state[None]
    if args.noise_seed is not None:
        start = perturb_states(model, ref.start_state, 1, np.random.default_rng(args.noise_seed))
    G = ref.K * (args.cycles if ref.cyclic else 1)
    start2 = np.repeat(start, 2, axis=0)
    M = [np.stack([np.zeros_like(Mk), Mk]) for Mk in policy.M]
    a_hat = np.stack([np.zeros_like(policy.a_hat), policy.a_hat])
    push = _push(args, ref, G)
    ep = loop.simulate(start2, G, M=M, a_hat=a_hat, push=push, record_steps=True)
    q = ep.steps["qpos"]
    task = None
    if not ref.cyclic:  # a clearing skill: its task check, open and closed loop
        from terrain_runner.feedback.clearing import ClearingTask

        task = ClearingTask(skill, loop)
        success = [bool(v) for v in task.check(ep)[0]]
    fcfg = setup.foresight_config()
    if fcfg is not None:  # the skill's controller: the law under foresight
        from terrain_runner.feedback.foresight import ForesightController

        one = None if push is None else Push(push.start[1:], push.force[1:], push.steps)
        st = ForesightController(loop, policy, fcfg).run(
            start, G, push=one, record_qpos=True, record_steps=task is not None
        )
        q = np.stack([q[0], st.qpos[0]])
        ep.fall_step[1] = st.fall_step[0]
        if task is not None:
            success[1] = bool(task.check(st.episode())[0][0])
    q = np.concatenate([np.repeat(start2[:, None, 1 : 1 + model.nq], 1, axis=1), q], axis=1)
    dt = ref.dt
    closed, opened = _held(q[1]), _held(q[0])
    fell = [None if f < 0 else f * dt for f in ep.fall_step]
    duration = (
        (len(closed) - 1) * dt
        if args.seconds is None
        else min(args.seconds, (len(closed) - 1) * dt)
    )
    times = frame_times(duration, args.fps)
    idx = np.clip(np.round(times / dt).astype(int), 0, len(closed) - 1)

    def say(f, i):
        out = "did not fall" if f is None else f"fell at {f:.2f} s"
        if task is not None:
            out += ", did the task" if success[i] else ", failed the task"
        return out

    push_note = ""
    if push is not None:
        push_note = f", {args.push:g} N push at {args.push_at:g} s toward {args.push_dir:g} deg"
    print(
        f"{skill}: closed loop {say(fell[1], 1)}, open loop {say(fell[0], 0)} "
        f"({G * ref.fragment_duration:.1f} s simulated"
        + (f", noisy start seed {args.noise_seed}" if args.noise_seed is not None else "")
        + push_note
        + ")",
        file=sys.stderr,
    )
    scene = build_scene_spec(track["config"]["course"], cfg=cfg)
    if args.video:
        arrows = None
        if push is not None:
            arrows = _push_arrows(push, times, closed[idx], opened[idx], dt, args.ghost_offset)
        _write_video(
            args, scene.spec, cfg, closed[idx], opened[idx], times, strip_path, arrows=arrows
        )
    if args.json:
        report = {
            "skill": skill,
            "folder": str(folder),
            "simulated_s": G * ref.fragment_duration,
            "noise_seed": args.noise_seed,
            "push_n": args.push,
            "push_at_s": args.push_at if push is not None else None,
            "push_dir_deg": args.push_dir if push is not None else None,
            "controller": "law" if fcfg is None else {"law + foresight": fcfg.to_dict()},
            "closed_loop_fell_at_s": fell[1],
            "open_loop_fell_at_s": fell[0],
            "closed_loop_success": None if task is None else success[1],
            "open_loop_success": None if task is None else success[0],
            "ghost_offset_m": args.ghost_offset,
            "video": args.video,
            "strip": strip_path if args.video else None,
        }
        _write_report(args.json, report)
    return 0


def run_family(args: argparse.Namespace) -> int:
    """A clearing skill's family member at ``--obstacle-height`` (closed) beside its base controller."""
    from terrain_runner.parameterize.model import family_model, rbf_model
    from terrain_runner.parameterize.train import load_family

    folder = Path(args.clip)
    h = float(args.obstacle_height)
    family = load_family(folder, nthread=1)
    lo, hi = family.cfg.explore
    if not lo <= h <= hi:
        raise InputError("--obstacle-height", f"must be within {lo:g}-{hi:g} m, got {h:g}")
    strip_path = _check_outputs(args)
    cfg = HumanoidConfig()
    thetas, Z, _ = family_model(folder, family.dim)
    z = family.clip(rbf_model(thetas, Z, family.cfg.step)(h)[0])
    start = family.ref.start_state[None]
    if args.noise_seed is not None:
        start = family.noisy_starts(1, np.random.default_rng(args.noise_seed))
    fcfg = family.setup.foresight_config()  # the skill's controller: its law under foresight
    runs = {}
    for name, zz in (("family", z), ("base", family.zero())):
        if fcfg is not None:
            ok, st = family.run_foresight(h, zz, start, fcfg)
            qpos, fall = st.qpos, st.fall_step[0]
        else:
            ok, ep = family.episode(h, zz, start)
            qpos, fall = ep.steps["qpos"], ep.fall_step[0]
        q = np.concatenate(
            [family.starts_for(h, zz[None], start)[:, None, 1 : 1 + family.base_model.nq], qpos],
            axis=1,
        )[0]
        runs[name] = (bool(ok[0]), _held(q), fall)
    dt = family.ref.dt
    n = max(len(r[1]) for r in runs.values())
    pad = {
        k: np.concatenate([r[1], np.repeat(r[1][-1:], n - len(r[1]), 0)]) for k, r in runs.items()
    }
    duration = (n - 1) * dt if args.seconds is None else min(args.seconds, (n - 1) * dt)
    times = frame_times(duration, args.fps)
    idx = np.clip(np.round(times / dt).astype(int), 0, n - 1)
    u, v = family.uv(z)
    verdict = {k: ("succeeds" if r[0] else "fails") for k, r in runs.items()}
    print(
        f"{family.skill} at h = {h:.2f} m: family {verdict['family']} (u_h {u:.2f} m, "
        f"v_h {v:.2f} m/s, alpha {z[-4]:.3f}, beta {z[-3]:.3f}); the {family.h0:.2f} m "
        f"controller (ghost) {verdict['base']}",
        file=sys.stderr,
    )
    if args.video:
        from terrain_runner.world.build import build_scene

        scene = build_scene(family.course_at(h), humanoid_cfg=cfg)
        _write_video(args, scene, cfg, pad["family"][idx], pad["base"][idx], times, strip_path)
    if args.json:
        report = {
            "skill": family.skill,
            "obstacle_height_m": h,
            "family_success": runs["family"][0],
            "base_success": runs["base"][0],
            "controller": {"foresight": None if fcfg is None else fcfg.to_dict()},
            "z": {k: float(x) for k, x in zip(family.names, z, strict=True)},
            "u_h_m": u,
            "v_h_mps": v,
            "noise_seed": args.noise_seed,
            "ghost_offset_m": args.ghost_offset,
            "video": args.video,
        }
        _write_report(args.json, report)
    return 0


def run_speed_turn(args: argparse.Namespace) -> int:
    """The run family's controller at ``--speed`` and ``--turn`` (§4.1), under its foresight."""
    from terrain_runner.parameterize.model import family_model, plane_rbf
    from terrain_runner.parameterize.train import load_family

    folder = Path(args.clip)
    family = load_family(folder, nthread=1)
    if getattr(family, "theta0", None) is None:
        raise InputError("--speed/--turn", f"{folder} is a clearing skill: use --obstacle-height")
    cfg_f = family.cfg
    v = family.c_v if args.speed is None else float(args.speed)
    phi = 0.0 if args.turn is None else float(args.turn)
    if not cfg_f.speed[0] <= v <= cfg_f.speed[1]:
        raise InputError("--speed", f"must be within {cfg_f.speed[0]:g}-{cfg_f.speed[1]:g} m/s")
    if not cfg_f.turn[0] <= phi <= cfg_f.turn[1]:
        raise InputError("--turn", f"must be within {cfg_f.turn[0]:g}-{cfg_f.turn[1]:g} degrees")
    if args.cycles < 1:
        raise InputError("--cycles", "must be at least 1")
    strip_path = _check_outputs(args)
    thetas, Z, _ = family_model(folder, family.dim)
    theta = (phi, v)
    z = family.clip(plane_rbf(thetas, Z, (cfg_f.grid[1], cfg_f.grid[0]))(np.array(theta))[0], theta)
    start = family.ref.start_state[None]
    if args.noise_seed is not None:
        start = family.noisy_starts(1, np.random.default_rng(args.noise_seed))
    st, m = family.run(theta, z, start, args.cycles, record_qpos=True)
    q0 = family.start_states(z, start)[:, 1 : 1 + family.model.nq]
    q = _held(np.concatenate([q0, st.qpos[0]], axis=0))
    dt = family.ref.dt
    fell = None if st.fall_step[0] < 0 else st.fall_step[0] * dt
    duration = (len(q) - 1) * dt if args.seconds is None else min(args.seconds, (len(q) - 1) * dt)
    times = frame_times(duration, args.fps)
    idx = np.clip(np.round(times / dt).astype(int), 0, len(q) - 1)
    sp, tu = float(m["speed"][0]), float(m["turn"][0])
    print(
        f"run at v = {v:g} m/s, ϕ = {phi:g}° per step: "
        + ("did not fall" if fell is None else f"fell at {fell:.2f} s")
        + f"; ran {sp:.2f} m/s, turned {tu:.2f}° per step after the first cycle "
        f"(alpha {z[-2]:.3f}, beta {z[-1]:.3f}, {m['step_frequency']:.2f} steps/s)",
        file=sys.stderr,
    )
    if args.video:
        from terrain_runner.feedback.setup import load_setup

        track = load_setup(folder)[1]
        scene = build_scene_spec(track["config"]["course"], cfg=HumanoidConfig())
        _write_video(args, scene.spec, HumanoidConfig(), q[idx], None, times, strip_path)
    if args.json:
        report = {
            "skill": family.skill,
            "speed_mps": v,
            "turn_deg_per_step": phi,
            "fell_at_s": fell,
            "measured_speed_mps": sp,
            "measured_turn_deg_per_step": tu,
            "z": {k: float(x) for k, x in zip(family.names, z, strict=True)},
            "noise_seed": args.noise_seed,
            "cycles": args.cycles,
            "video": args.video,
            "strip": strip_path if args.video else None,
        }
        _write_report(args.json, report)
    return 0


def _write_report(path: str, report: dict) -> None:
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
    print(f"wrote {path}", file=sys.stderr)


#: Arrow length per newton of push (m/N): a 150 N push is drawn 0.9 m long.
PUSH_ARROW_M_PER_N = 0.006


def _push(args: argparse.Namespace, ref, G: int):
    """The harness's pelvis push asked for with ``--push``, for both rollouts, or None."""
    from terrain_runner.feedback.closedloop import Push

    if args.push is None:
        return None
    if not args.push > 0:
        raise InputError("--push", f"must be a positive force in newtons, got {args.push:g}")
    start = int(round(args.push_at / ref.dt))
    if not 0 <= start < G * ref.F:
        raise InputError(
            "--push-at",
            f"must be within the {G * ref.F * ref.dt:.1f} s simulated, got {args.push_at:g}",
        )
    a = np.radians(args.push_dir)
    force = args.push * np.array([np.cos(a), np.sin(a)])
    return Push(start=np.full(2, start), force=np.tile(force, (2, 1)))


def _push_arrows(push, times, closed, opened, dt: float, ghost_offset: float):
    """Per frame, the arrows of the push: into each pelvis while the force is on."""
    from terrain_runner.render.video import Arrow

    t0, t1 = push.start[0] * dt, (push.start[0] + push.steps) * dt
    out = []
    for i, t in enumerate(times):
        if not t0 <= t < t1:
            out.append(())
            continue
        v = np.array([*push.force[0], 0.0]) * PUSH_ARROW_M_PER_N
        main = closed[i, :3] - v
        ghost = opened[i, :3] + np.array([0.0, ghost_offset, 0.0]) - v
        out.append(
            (Arrow(tuple(main), tuple(v), width=0.04), Arrow(tuple(ghost), tuple(v), width=0.04))
        )
    return out


def _write_video(args, scene, cfg, qpos, ghost, times, strip_path, *, arrows=None) -> None:
    from tqdm import tqdm

    from terrain_runner.render.video import (
        SceneRenderer,
        VideoWriter,
        compose_strip,
        strip_indices,
        write_png,
    )

    keep = set(strip_indices(len(times), STRIP_TILES).tolist())
    tiles = []
    dt = 1.0 / args.fps
    with SceneRenderer(
        scene,
        width=args.width,
        height=args.height,
        ghost=ghost is not None,
        humanoid_cfg=cfg,
        ghost_offset=(0.0, args.ghost_offset, 0.0),
    ) as r:
        # start the camera on the root, moving with it
        root_v = (qpos[min(1, len(qpos) - 1), :3] - qpos[0, :3]) / dt
        r.set_state(qpos[0], ghost_qpos=None if ghost is None else ghost[0])
        r.camera.reset(r.target, velocity=root_v)
        t0 = time.perf_counter()
        with VideoWriter(args.video, fps=args.fps) as video:
            for i in tqdm(
                range(len(times)),
                desc="render",
                unit="frame",
                disable=args.quiet,
                file=sys.stderr,
                dynamic_ncols=True,
            ):
                frame = r.render(
                    qpos[i],
                    ghost_qpos=None if ghost is None else ghost[i],
                    dt=dt,
                    arrows=() if arrows is None else arrows[i],
                )
                video.append(frame)
                if i in keep:
                    tiles.append(frame)
        elapsed = time.perf_counter() - t0
    if strip_path:
        write_png(strip_path, compose_strip(tiles))
    rate = len(times) / elapsed if elapsed > 0 else float("inf")
    msg = f"wrote {args.video} ({len(times)} frames, {times[-1]:.2f} s at {args.fps:g} fps, "
    msg += f"{args.width}x{args.height}; rendered at {rate:.1f} frames/s with {r.backend})"
    if strip_path:
        msg += f" and {strip_path}"
    print(msg, file=sys.stderr)


def _run_viewer(scene, cfg, qpos, ghost, args) -> None:
    """Replay the frames in real time in MuJoCo's viewer until it is closed."""
    import mujoco.viewer

    from terrain_runner.render.video import build_render_model

    model = build_render_model(scene, ghost=ghost is not None, humanoid_cfg=cfg, shadows=False)
    data = mujoco.MjData(model)
    nq = qpos.shape[1]
    dt = 1.0 / args.fps
    with mujoco.viewer.launch_passive(model, data) as v:
        i = 0
        while v.is_running():
            start = time.perf_counter()
            data.qpos[:nq] = qpos[i]
            if ghost is not None:
                data.qpos[nq : nq + skeleton.NQ] = ghost[i]
                data.qpos[nq + 1] += args.ghost_offset
            mujoco.mj_forward(model, data)
            v.sync()
            i = (i + 1) % len(qpos)
            time.sleep(max(0.0, dt - (time.perf_counter() - start)))
