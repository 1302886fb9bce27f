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

Retargeting is :func:`terrain_runner.motion.retarget.retarget_track`. Each of
those modules is imported only when needed; where one is missing, the
command says so. A box obstacle that a keypoint file carries (the speed
vault's) is added to the flat scene.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig, add_floor, build_humanoid_spec
from terrain_runner.errors import InputError, RenderError, SimulationError, require_file
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip

#: A looping clip plays for whole cycles lasting at least this long (s) unless --seconds.
MIN_LOOP_SECONDS = 3.0
#: Frames in the strip.
STRIP_TILES = 10

_FORMATS = "expected .txt/.json (DeepMimic), .npz (MotionClip or keypoints) or .bvh"


# ---------------------------------------------------------------------------
# optional modules of other pipeline stages
# ---------------------------------------------------------------------------


def _optional(module: str):
    """Import ``module`` if it exists, else None (the stage has not landed)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and module.startswith(e.name):
            return None
        raise


# ---------------------------------------------------------------------------
# clips
# ---------------------------------------------------------------------------


def load_clip(
    path: str | os.PathLike, *, cfg: HumanoidConfig | None = None, take: str | None = None
) -> MotionClip:
    """Read a clip of any supported format onto our skeleton.

    Uses :func:`terrain_runner.motion.load.load_clip` (the motion stage's one
    entry point: DeepMimic foot clean-up, retargeting, cache) when it exists
    and ``cfg`` is the default character, else reads the file here. A box
    obstacle that a keypoint file carries ends up in ``clip.meta["obstacle"]``
    (``center_xyz``, ``size_xyz``, m), for playback to show.

    Args:
      path: the clip file.
      cfg: our character (its height scales retargeted tracks).
      take: the clip's name inside a multi-clip file (LAAS ``.npz``).

    Raises:
      InputError: the file is missing, of an unknown format, or needs a loader
        that is not installed; ClipError (an InputError) when it is malformed.
    """
    p = require_file(path)
    loader = _optional("terrain_runner.motion.load")
    if loader is not None and hasattr(loader, "load_clip") and cfg in (None, HumanoidConfig()):
        try:
            clip = loader.load_clip(p, clip=take)
        except InputError as e:
            if take is not None or "clips" not in e.message:
                raise
            raise InputError(p, f"{e.message} (pick one with --take)") from None
    else:
        clip = _load_clip_here(p, cfg or HumanoidConfig(), take)
    if "obstacle" not in clip.meta:
        box = _keypoint_file_box(p)
        if box is not None:
            obstacle = {"center_xyz": list(box[0]), "size_xyz": list(box[1])}
            clip = clip.replace(meta={**clip.meta, "obstacle": obstacle})
    return clip


def _load_clip_here(p: str, cfg: HumanoidConfig, take: str | None) -> MotionClip:
    """Fallback of :func:`load_clip` without :mod:`terrain_runner.motion.load`."""
    ext = os.path.splitext(p)[1].lower()
    if ext in (".txt", ".json"):
        from terrain_runner.motion.deepmimic import load_deepmimic

        return load_deepmimic(p, cfg)
    if ext == ".npz":
        return _load_npz(p, cfg, take)
    if ext == ".bvh":
        bvh = _optional("terrain_runner.motion.bvh")
        if bvh is None or not hasattr(bvh, "load_bvh_track"):
            raise InputError(p, "BVH clips need terrain_runner.motion.bvh, which is not available")
        return _retarget(bvh.load_bvh_track(p, target_height=cfg.height), p)
    raise InputError(p, f"unknown clip format {ext or '(no extension)'!r}: {_FORMATS}")


def _keypoint_file_box(p: str) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The box of a generated keypoint ``.npz`` in our world frame, if it has one."""
    if not p.lower().endswith(".npz"):
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            if "keypoint_names" not in z.files or "obstacle_center_xyz" not in z.files:
                return None
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
    kp = _optional("terrain_runner.motion.keypoint_files")
    if kp is None or not hasattr(kp, "load_keypoint_npz"):
        return None
    return _track_box(kp.load_keypoint_npz(p).meta.get("obstacle"))


def _load_npz(p: str, cfg: HumanoidConfig, take: str | None) -> MotionClip:
    try:
        with np.load(p, allow_pickle=False) as z:
            keys = set(z.files)
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise InputError(p, f"not a readable .npz file ({e})") from None
    if {"qpos", "header"} <= keys:
        return MotionClip.load(p)
    kp = _optional("terrain_runner.motion.keypoint_files")
    if "joint_names" in keys and kp is not None and hasattr(kp, "load_laas_npz"):
        try:
            track = kp.load_laas_npz(p, take, target_height=cfg.height)
        except InputError as e:
            if take is not None:
                raise
            raise InputError(p, f"{e.message} (pick one with --take)") from None
        return _retarget(track, p)
    if "keypoint_names" in keys and kp is not None and hasattr(kp, "load_keypoint_npz"):
        return _retarget(kp.load_keypoint_npz(p, target_height=cfg.height), p)
    if kp is None:
        why = (
            "keypoint .npz files need terrain_runner.motion.keypoint_files, which is not available"
        )
    else:
        why = "expected 'qpos'/'header' (MotionClip), 'keypoint_names' or 'joint_names' arrays"
    raise InputError(p, f"not a clip file: {why}")


def _retarget(track, p: str) -> MotionClip:
    """A KeypointTrack -> MotionClip by :func:`terrain_runner.motion.retarget.retarget_track`.

    The track is already scaled to our character. A box in the track's
    ``meta["obstacle"]`` supports the contacts.
    """
    rt = _optional("terrain_runner.motion.retarget")
    fn = getattr(rt, "retarget_track", None) if rt is not None else None
    if not callable(fn):
        raise InputError(
            p, "this clip needs terrain_runner.motion.retarget, which is not available"
        )
    box = _track_box(track.meta.get("obstacle"))
    print(f"retargeting {p} ({track.n_frames} frames) ...", file=sys.stderr)
    if box is None:
        return fn(track)
    from terrain_runner.motion.contacts import SurfaceBox

    return fn(track, obstacles=[SurfaceBox(center=box[0], size=box[1])])


def _track_box(obstacle) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """(centre, full size) of an axis-aligned box described in a track's meta, if any."""
    if not isinstance(obstacle, dict) or abs(float(obstacle.get("yaw_rad", 0.0))) > 1e-6:
        return None
    try:
        c = tuple(float(v) for v in obstacle["center_xyz"])
        s = tuple(float(v) for v in obstacle["size_xyz"])
    except (KeyError, TypeError, ValueError):
        return None
    return (c, s) if len(c) == 3 and len(s) == 3 else None


def playback_clip(clip: MotionClip, seconds: float | None) -> MotionClip:
    """The clip to play: a looping clip is repeated to cover ``seconds``.

    Without ``seconds``, a looping clip plays whole cycles for at least
    :data:`MIN_LOOP_SECONDS` and a one-shot clip plays once.
    """
    want = seconds if seconds is not None else (MIN_LOOP_SECONDS if clip.loop else clip.duration)
    if clip.loop and want > clip.duration + 1e-9:
        return clip.looped(int(math.ceil(want / clip.duration - 1e-9)))
    return clip


def frame_times(duration: float, fps: float) -> np.ndarray:
    """``(n,)`` video frame times (s): ``0, 1/fps, ...`` up to ``duration``."""
    n = int(math.floor(duration * fps + 1e-6)) + 1
    return np.arange(n) / fps


# ---------------------------------------------------------------------------
# scene
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """The world a clip is played in.

    Attributes:
      spec: the scene's ``MjSpec`` (humanoid first, then the world).
      ground_z: ground height (m) at the start, x = 0: clips, recorded on
        flat ground, are lifted by it.
      name: the course's name, or ``"flat"``.
    """

    spec: mujoco.MjSpec
    ground_z: float = 0.0
    name: str = "flat"


def build_scene_spec(course: str | None, *, cfg: HumanoidConfig | None = None) -> Scene:
    """The scene: ``course`` (a shipped course's name or a YAML file) or flat ground.

    Courses come from :mod:`terrain_runner.world`; without it, flat ground is
    the humanoid and :func:`~terrain_runner.character.humanoid.add_floor`.

    Raises:
      InputError: the course cannot be read (CourseError), or ``course`` is
        given and the world module is not available.
    """
    build = _optional("terrain_runner.world.build")
    courses = _optional("terrain_runner.world.course")
    if build is None or courses is None or not hasattr(build, "build_scene"):
        if course is not None:
            raise InputError(course, "courses need terrain_runner.world, which is not available")
        spec = build_humanoid_spec(cfg)
        add_floor(spec, friction=(cfg or HumanoidConfig()).friction)
        return Scene(spec)
    c = courses.flat_course() if course is None else courses.get_course(course)
    spec = build.build_scene(c, humanoid_cfg=cfg)
    # build_scene lifts the humanoid's standing pose; the clip sets the root itself
    return Scene(spec, ground_z=float(c.ground_height(0.0)), name=c.name)


def add_clip_obstacle(
    spec: mujoco.MjSpec,
    box: tuple[tuple[float, ...], tuple[float, ...]],
    *,
    friction: float = 0.8,
) -> None:
    """Add a clip's box obstacle (centre, full size; m) to a scene as a static world geom."""
    centre, size = box
    g = spec.worldbody.add_geom(
        name="clip_obstacle",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=np.asarray(centre, float),
        size=np.asarray(size, float) / 2,
        contype=0,
        conaffinity=1,
        condim=3,
    )
    g.friction = np.array([friction, 0.005, 0.0001])
    g.rgba = np.array([0.22, 0.47, 0.82, 1.0])


# ---------------------------------------------------------------------------
# simulation
# ---------------------------------------------------------------------------


def clip_pd_targets(
    qpos: np.ndarray, qvel: np.ndarray, *, kd_ratio: float | np.ndarray = 0.1
) -> np.ndarray:
    """PD targets ``(T, nu)`` that track a clip: ``q̃ + (kd/kp) q̃̇`` per servo.

    Local fallback of ``terrain_runner.sim.simulation.pd_targets``: a ball
    joint's target is the rotation vector of its quaternion, a hinge's its
    angle, each plus ``kd_ratio`` times the clip's joint angular velocity.

    Args:
      qpos: ``(T, 43)`` clip poses.
      qvel: ``(T, 34)`` clip velocities (``MotionClip.qvel``).
      kd_ratio: kd/kp, a scalar or ``(nu,)`` per servo.
    """
    qpos = np.atleast_2d(qpos)
    u = np.empty((len(qpos), skeleton.NU))
    for j in skeleton.JOINTS:
        if j.kind == skeleton.BALL:
            u[:, j.ctrl_adr : j.ctrl_adr + 3] = quat.to_rotvec(qpos[:, j.qpos_adr : j.qpos_adr + 4])
        else:
            u[:, j.ctrl_adr] = qpos[:, j.qpos_adr]
    return u + np.asarray(kd_ratio) * np.atleast_2d(qvel)[:, 6:]


def _pd_target_fn() -> tuple[Callable[..., np.ndarray], str]:
    """The PD-target function to use: the sim stage's if it exists, else ours."""
    sim = _optional("terrain_runner.sim.simulation")
    fn = getattr(sim, "pd_targets", None) if sim is not None else None
    if callable(fn):
        return fn, "terrain_runner.sim.simulation.pd_targets"
    return clip_pd_targets, "terrain_runner.render.play.clip_pd_targets"


def servo_kd_ratio(model: mujoco.MjModel) -> np.ndarray:
    """``(nu,)`` kd/kp of each position servo of ``model``."""
    kp = model.actuator_gainprm[:, 0]
    kv = -model.actuator_biasprm[:, 2]
    return kv / kp


@dataclass(frozen=True)
class SimulatedPlayback:
    """The outcome of :func:`simulate_clip` at the video frame times.

    Attributes:
      qpos: ``(n, nq)`` simulated scene poses.
      reference: ``(n, 43)`` clip poses at the same times.
      fell_at: the first time (s) the root dropped below half its clip height, or None.
      targets_from: which function made the PD targets.
    """

    qpos: np.ndarray
    reference: np.ndarray
    fell_at: float | None
    targets_from: str


def simulate_clip(model: mujoco.MjModel, clip: MotionClip, times: np.ndarray) -> SimulatedPlayback:
    """Simulate open-loop PD tracking of ``clip`` and sample it at ``times`` (s).

    The character starts at the clip's first pose and velocity; at every
    physics step the servo targets are the clip's pose and velocity there
    (interpolated), turned into targets by the sim stage's ``pd_targets``
    (or :func:`clip_pd_targets`). There is no balance feedback, so a long
    clip usually ends with a fall: that is what this shows.

    Raises:
      SimulationError: the state became NaN or exploded.
    """
    root = model.joint("root")
    qa, va = int(root.qposadr[0]), int(root.dofadr[0])
    if model.nu != skeleton.NU:
        raise SimulationError(f"the scene has {model.nu} servos, expected {skeleton.NU}")
    dt = model.opt.timestep
    n_steps = int(round(times[-1] / dt)) if len(times) else 0
    step_t = np.arange(n_steps + 1) * dt

    # the clip's pose and velocity at every physics step
    ref_q = clip.sample(step_t)
    clip_v = clip.qvel()
    ref_v = np.stack([np.interp(step_t, clip.times, clip_v[:, i]) for i in range(skeleton.NV)], 1)
    fn, source = _pd_target_fn()
    kd = servo_kd_ratio(model)
    if source.startswith("terrain_runner.sim") and np.allclose(kd, kd[0]):
        ctrl = fn(ref_q, ref_v, kd_ratio=float(kd[0]))
    elif source.startswith("terrain_runner.sim"):  # per-servo ratios: add the lead ourselves
        ctrl = fn(ref_q) + kd * ref_v[:, 6:]
    else:
        ctrl = fn(ref_q, ref_v, kd_ratio=kd)

    data = mujoco.MjData(model)
    data.qpos[qa : qa + skeleton.NQ] = clip.qpos[0]
    data.qvel[va : va + skeleton.NV] = clip_v[0]
    mujoco.mj_forward(model, data)
    frame_step = np.round(times / dt).astype(int)
    out = np.empty((len(times), model.nq))
    fell_at = None
    k = 0
    for i in range(n_steps + 1):
        while k < len(times) and frame_step[k] == i:
            out[k] = data.qpos
            k += 1
        if fell_at is None and data.qpos[qa + 2] < 0.5 * ref_q[i, 2]:
            fell_at = float(data.time)
        if i == n_steps:
            break
        data.ctrl[:] = ctrl[i]
        mujoco.mj_step(model, data)
        if not (np.isfinite(data.qpos).all() and np.abs(data.qvel).max() < 1e3):
            raise SimulationError(f"the simulation blew up at t = {data.time:.3f} s")
    out[k:] = data.qpos  # rounding at the very end
    return SimulatedPlayback(
        qpos=out, reference=clip.sample(times), fell_at=fell_at, targets_from=source
    )


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def _even_size(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 16 or v % 2:
        raise argparse.ArgumentTypeError(f"must be an even number >= 16 (h264), got {v}")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("clip", help="clip file: DeepMimic .txt, MotionClip/keypoint .npz, or .bvh")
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
    p.add_argument("--viewer", action="store_true", help="open the interactive MuJoCo viewer")
    p.add_argument("--fps", type=_positive, default=30.0, help="video frame rate (default 30)")
    p.add_argument(
        "--seconds",
        type=_positive,
        help=f"duration; looping clips repeat (default: once, or >= {MIN_LOOP_SECONDS:g} s of cycles)",
    )
    p.add_argument("--width", type=_even_size, default=640, help="frame width (default 640)")
    p.add_argument("--height", type=_even_size, default=360, help="frame height (default 360)")
    p.add_argument(
        "--ghost-offset",
        type=float,
        default=0.0,
        metavar="DY",
        help="with --simulate: shift the ghost sideways by DY m (default 0: overlapping)",
    )
    p.add_argument("--take", help="which clip of a multi-clip file (LAAS .npz), e.g. sv01")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(args: argparse.Namespace) -> int:
    cfg = HumanoidConfig()
    # cheap checks first: input, outputs, display
    clip = load_clip(args.clip, cfg=cfg, take=args.take)
    if not args.video and not args.viewer:
        raise InputError(args.clip, "nothing to do: give --video OUT.mp4 and/or --viewer")
    if args.viewer and not _has_display():
        raise RenderError(
            "--viewer needs a display, and neither $DISPLAY nor $WAYLAND_DISPLAY is set "
            "(use --video to render offscreen)"
        )
    strip_path = args.strip
    if args.video and strip_path is None:
        strip_path = os.path.splitext(args.video)[0] + ".png"
    for out in (args.video, strip_path):
        if out:
            parent = os.path.dirname(os.path.abspath(out))
            if not os.path.isdir(parent):
                raise InputError(out, f"cannot write here: no directory {parent}")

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
    if args.simulate:
        sim = simulate_clip(physics, played, times)
        qpos, ghost = sim.qpos, sim.reference
        note = f"PD targets from {sim.targets_from}"
        note += f"; fell at {sim.fell_at:.2f} s" if sim.fell_at is not None else "; did not fall"
        print(f"simulate: {note}", file=sys.stderr)
    else:
        ref = played.sample(times)
        qpos = np.tile(physics.qpos0, (len(times), 1))
        qpos[:, qa : qa + skeleton.NQ] = ref
        ghost = None

    if args.video:
        _write_video(args, scene.spec, cfg, qpos, ghost, times, strip_path)
    if args.viewer:
        _run_viewer(scene.spec, cfg, qpos, ghost, args)
    return 0


def _write_video(args, scene, cfg, qpos, ghost, times, strip_path) -> None:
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
                frame = r.render(qpos[i], ghost_qpos=None if ghost is None else ghost[i], dt=dt)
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
