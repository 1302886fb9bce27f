"""Playback for ``terrain-runner play``: clips, scenes and skill folders, ready to render.

Loading a clip of any format and resampling it to the video's frames
(:func:`load_clip`, :func:`playback_clip`, :func:`frame_times`), the scene it
plays in (:class:`Scene`, :func:`build_scene_spec`, :func:`add_clip_obstacle`),
the PD-only simulation of a clip (:func:`simulate_clip`) and a skill folder's
tracking artifact (:class:`SkillPlayback`, :func:`load_skill_playback`). The
command itself (arguments, modes, writing the video) is :mod:`terrain_runner.render.play`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import InputError, SimulationError, SkillError
from terrain_runner.motion.clip import MotionClip
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.simulation import Simulation, pd_targets
from terrain_runner.tracking.artifact import read_skill_course

#: A looping clip plays for whole cycles lasting at least this long (s) unless --seconds.
MIN_LOOP_SECONDS = 3.0

_FORMATS = "expected .txt/.json (DeepMimic), .npz (MotionClip or keypoints) or .bvh"


# ---------------------------------------------------------------------------
# clips
# ---------------------------------------------------------------------------


def load_clip(path: str | os.PathLike, *, take: str | None = None) -> MotionClip:
    """Read a clip of any supported format (or a shipped clip's name) onto our skeleton.

    :func:`terrain_runner.motion.load.load_clip` does the work; a box obstacle
    that a keypoint file carries ends up in ``clip.meta["obstacle"]``
    (``center_xyz``, ``size_xyz``, m), for playback to show.
    """
    from terrain_runner.motion import load

    try:
        return load.load_clip(path, clip=take)
    except InputError as e:
        if take is None and "clips" in e.message and str(path).lower().endswith(".npz"):
            raise InputError(e.path, f"{e.message} (pick one with --take)") from None
        raise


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

    Raises:
      CourseError: the course cannot be read.
    """
    from terrain_runner.world.build import build_scene
    from terrain_runner.world.course import flat_course, get_course

    c = flat_course() if course is None else get_course(course)
    spec = build_scene(c, humanoid_cfg=cfg)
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


@dataclass(frozen=True)
class SimulatedPlayback:
    """The outcome of :func:`simulate_clip` at the video frame times.

    Attributes:
      qpos: ``(n, nq)`` simulated scene poses.
      reference: ``(n, 43)`` clip poses at the same times.
      fell_at: the first time (s) a body other than the feet touched the world, or None.
    """

    qpos: np.ndarray
    reference: np.ndarray
    fell_at: float | None


def simulate_clip(model: mujoco.MjModel, clip: MotionClip, times: np.ndarray) -> SimulatedPlayback:
    """Simulate open-loop PD tracking of ``clip`` and sample it at ``times`` (s).

    The character starts at the clip's first pose and velocity; at every
    physics step the servo targets are the clip's pose and velocity there
    (interpolated) as :func:`~terrain_runner.sim.simulation.pd_targets`
    makes them. There is no balance feedback, so a long clip usually ends
    with a fall: that is what this shows.

    Raises:
      SimulationError: the state became NaN or exploded.
    """
    if model.nu != skeleton.NU or model.joint("root").qposadr[0] != 0:
        raise SimulationError(f"the scene has {model.nu} servos, expected {skeleton.NU}")
    dt = model.opt.timestep
    n_steps = int(round(times[-1] / dt)) if len(times) else 0
    step_t = np.arange(n_steps + 1) * dt

    # the clip's pose and velocity at every physics step
    ref_q = clip.sample(step_t)
    clip_v = clip.qvel()
    ref_v = np.stack([np.interp(step_t, clip.times, clip_v[:, i]) for i in range(skeleton.NV)], 1)
    kd = -model.actuator_biasprm[:, 2] / model.actuator_gainprm[:, 0]
    ctrl = pd_targets(ref_q, ref_v, kd_ratio=float(kd[0]))

    sim = Simulation(model)
    # a fall: any body but the feet touches the world
    body_contact = contact_sensor_slice(model)
    not_feet = np.array([b not in skeleton.FOOT_BODIES for b in skeleton.BODY_NAMES])
    qpos0 = model.qpos0.copy()
    qpos0[: skeleton.NQ] = clip.qpos[0]
    qvel0 = np.zeros(model.nv)
    qvel0[: skeleton.NV] = clip_v[0]
    sim.reset(qpos0, qvel0)
    frame_step = np.round(times / dt).astype(int)
    out = np.empty((len(times), model.nq))
    fell_at = None
    k = 0
    for i in range(n_steps + 1):
        while k < len(times) and frame_step[k] == i:
            out[k] = sim.data.qpos
            k += 1
        if fell_at is None and sim.data.sensordata[body_contact][not_feet].any():
            fell_at = sim.time
        if i == n_steps:
            break
        sim.step(ctrl[i])
    out[k:] = sim.data.qpos  # rounding at the very end
    return SimulatedPlayback(qpos=out, reference=clip.sample(times), fell_at=fell_at)


# ---------------------------------------------------------------------------
# skill folders: the tracking artifact
# ---------------------------------------------------------------------------

#: Arrays of ``tracking.npz`` that playback needs.
_SKILL_ARRAYS = ("start_state", "ctrl", "ref_qpos", "sim_qpos", "sim_contacts", "frame_states")


@dataclass(frozen=True)
class SkillPlayback:
    """A skill's tracking artifact, ready to play.

    Attributes:
      skill: the skill's name (``skill.json``, else the folder's).
      folder: the skill folder.
      course: the course it was tracked on (``stages.track.config.course``).
      dt: physics timestep (s) of the grid the arrays are on.
      qpos: ``(S, nq)`` simulated reference: the stored ``sim_qpos``, or the replay's.
      contacts: ``(S, nbody)`` 1 where a body touches the world, for ``qpos``.
      ref_qpos: ``(S, nq)`` the clip on the same grid.
      replayed: whether ``qpos`` comes from a fresh replay of the controls.
      replay_matches: with a replay, whether it reproduces ``sim_qpos`` (and
        ``sim_contacts``): bit for bit on the MuJoCo version the skill records,
        within :data:`~terrain_runner.tracking.artifact.REPLAY_RTOL` on another
        (:func:`~terrain_runner.tracking.artifact.replay_rule`); else None.
      replay_max_diff: with a replay, ``max |qpos - sim_qpos|``; else None.
      replay_note: with a replay on another engine version, the one-line note
        saying so; else None.
    """

    skill: str
    folder: Path
    course: str
    dt: float
    qpos: np.ndarray
    contacts: np.ndarray
    ref_qpos: np.ndarray
    replayed: bool = False
    replay_matches: bool | None = None
    replay_max_diff: float | None = None
    replay_note: str | None = None

    @property
    def duration(self) -> float:
        return (len(self.qpos) - 1) * self.dt

    def frames(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(scene qpos, ghost qpos)`` at ``times`` (s): the nearest steps of the grid."""
        idx = np.clip(np.round(np.asarray(times) / self.dt).astype(int), 0, len(self.qpos) - 1)
        return self.qpos[idx], self.ref_qpos[idx, : skeleton.NQ]

    def fell_at(self, until: float | None = None) -> float | None:
        """First time (s) a body other than the feet touches the world, or None."""
        not_feet = np.array([b not in skeleton.FOOT_BODIES for b in skeleton.BODY_NAMES])
        n = len(self.contacts) if until is None else int(round(until / self.dt)) + 1
        hit = np.nonzero(self.contacts[:n, not_feet].any(axis=1))[0]
        return float(hit[0] * self.dt) if len(hit) else None

    def root_drift(self, until: float | None = None) -> np.ndarray:
        """``(n,)`` horizontal distance (m) of the simulated root from the clip's, per step."""
        n = len(self.qpos) if until is None else int(round(until / self.dt)) + 1
        return np.linalg.norm(self.qpos[:n, :2] - self.ref_qpos[:n, :2], axis=1)


def load_skill_playback(folder: str | os.PathLike, *, replay: bool = False) -> SkillPlayback:
    """Read a skill folder's tracking artifact (and with ``replay``, re-simulate it).

    The replay simulates the stored controls from the stored start state in a
    freshly compiled scene of the skill's course, fragment by fragment, as
    ``terrain-runner track`` did.

    Raises:
      SkillError: no ``tracking.npz`` (run ``terrain-runner track`` first), no
        track stage in ``skill.json``, or arrays that do not fit together or
        the course.
      CourseError: the skill's course cannot be read.
    """
    from terrain_runner.tracking import artifact
    from terrain_runner.world.build import scene_model

    folder = Path(folder)
    doc, course = read_skill_course(folder)
    npz = folder / artifact.TRACK_FILE
    arrays = artifact.load_tracking(folder)
    missing = [k for k in _SKILL_ARRAYS if k not in arrays]
    if missing:
        raise SkillError(npz, f"missing arrays {', '.join(missing)}")
    model = scene_model(course)
    sim_q, ref_q, ctrl = arrays["sim_qpos"], arrays["ref_qpos"], arrays["ctrl"]
    contacts, frame_states = arrays["sim_contacts"], arrays["frame_states"]
    S = len(sim_q)
    if model.joint("root").qposadr[0] != 0 or model.nu != skeleton.NU:
        raise SkillError(npz, f"course {course!r}: the character is not the scene's first body")
    if sim_q.ndim != 2 or sim_q.shape[1] != model.nq or S < 2:
        raise SkillError(
            npz, f"sim_qpos is {sim_q.shape}, expected (steps, {model.nq}) for course {course!r}"
        )
    if ref_q.ndim != 2 or ref_q.shape[0] != S or ref_q.shape[1] < skeleton.NQ:
        raise SkillError(npz, f"ref_qpos is {ref_q.shape}, expected ({S}, {model.nq})")
    if contacts.shape != (S, len(skeleton.BODY_NAMES)):
        raise SkillError(
            npz, f"sim_contacts is {contacts.shape}, expected ({S}, {len(skeleton.BODY_NAMES)})"
        )
    if ctrl.shape != (S - 1, model.nu):
        raise SkillError(npz, f"ctrl is {ctrl.shape}, expected ({S - 1}, {model.nu})")
    K = len(frame_states) - 1
    if K < 1 or (S - 1) % K:
        raise SkillError(npz, f"{K + 1} frame_states do not split {S - 1} steps into fragments")
    pb = SkillPlayback(
        skill=str(doc.get("skill") or folder.name),
        folder=folder,
        course=course,
        dt=float(model.opt.timestep),
        qpos=sim_q,
        contacts=contacts,
        ref_qpos=ref_q,
    )
    if not replay:
        return pb
    rep = artifact.replay(model, arrays["start_state"], ctrl, (S - 1) // K)
    if rep.qpos.shape != sim_q.shape:
        raise SkillError(npz, f"the replay has {len(rep.qpos)} steps, sim_qpos {S}")
    with np.errstate(invalid="ignore"):
        diff = float(np.nanmax(np.abs(rep.qpos - sim_q)))
    rule = artifact.replay_rule(doc["stages"]["track"])
    matches = rule.close(rep.qpos, sim_q) and bool(np.array_equal(rep.contacts, contacts))
    return SkillPlayback(
        skill=pb.skill,
        folder=folder,
        course=course,
        dt=pb.dt,
        qpos=rep.qpos,
        contacts=rep.contacts,
        ref_qpos=ref_q,
        replayed=True,
        replay_matches=matches,
        replay_max_diff=diff,
        replay_note=rule.note,
    )
