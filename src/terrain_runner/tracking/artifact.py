"""The tracking stage's artifact in a skill folder, and its replay.

``skills/<skill>/``:

* ``skill.json``: format version, the skill's stages, and for each stage its
  config, provenance, metrics and compute spent (core-seconds);
* ``tracking.npz``: arrays, loaded with ``allow_pickle=False``:

  ============== ================= =====================================================
  name           shape             meaning
  ============== ================= =====================================================
  start_state    (nstate,)         full-physics state the reference starts from
  deltas         (K, nu)           SAMCON offsets Δa_k per fragment
  ctrl           (K*F, nu)         open-loop PD targets ã per physics step
  ref_qpos       (K*F+1, nq)       the (edited) clip on the physics grid
  ref_qvel       (K*F+1, nv)       its velocity
  sim_qpos       (K*F+1, nq)       the simulated reference s̃
  sim_qvel       (K*F+1, nv)
  sim_contacts   (K*F+1, nbody)    1 where a body touches the world (skeleton.BODY_NAMES)
  frame_states   (K+1, nstate)     s̃ at fragment boundaries (restart points)
  fragment_cost  (K,)              SAMCON cost of the chosen path per fragment
  ============== ================= =====================================================

The replay simulates fragment by fragment from ``frame_states[0]`` with the
solver warm-start zeroed at each fragment start, exactly as SAMCON did, so
on the MuJoCo version the stage recorded (``provenance.mujoco``) it
reproduces ``sim_qpos`` bit for bit. On another version the floating-point
order differs; :func:`replay_rule` says how a replay is compared there.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner.errors import SkillError
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.sim.simulation import split_state

FORMAT_VERSION = 1
TRACK_FILE = "tracking.npz"
SKILL_FILE = "skill.json"

#: Tolerance of a replay on a MuJoCo version other than the one the artifact
#: records: ``|replayed - stored| <= REPLAY_RTOL * (1 + |stored|)`` for every
#: state element (relative, with an absolute floor of the same size near 0).
#: Across 4.0.1 -> 4.1.0 the committed skills differ by at most ~4e-12.
REPLAY_RTOL = 1e-9


@dataclass(frozen=True)
class ReplayRule:
    """How a replay of a stored artifact is compared with what it stored.

    On the engine version the artifact records (or when it records none) the
    comparison is exact, bit for bit. On any other version it is within
    :data:`REPLAY_RTOL` relative (see there), and :attr:`note` says so in one line.
    Integer records such as contacts are compared exactly in both cases.
    """

    recorded: str | None  # provenance.mujoco of the stage, None if absent
    running: str  # mujoco.__version__

    @property
    def exact(self) -> bool:
        return self.recorded is None or self.recorded == self.running

    @property
    def rtol(self) -> float:
        return 0.0 if self.exact else REPLAY_RTOL

    @property
    def note(self) -> str | None:
        if self.exact:
            return None
        return (
            f"note: recorded with mujoco {self.recorded}, replayed on {self.running}: "
            f"compared within {REPLAY_RTOL:g} relative, not bit for bit"
        )

    def close(self, actual, stored) -> bool:
        """Whether ``actual`` reproduces ``stored`` under this rule (same shapes, NaNs equal)."""
        a, b = np.asarray(actual), np.asarray(stored)
        if a.shape != b.shape:
            return False
        if self.exact:
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.allclose(a, b, rtol=REPLAY_RTOL, atol=REPLAY_RTOL, equal_nan=True))

    def assert_close(self, actual, stored, err_msg: str = "") -> None:
        """:func:`numpy.testing` assertion of :meth:`close` (for tests)."""
        if self.exact:
            np.testing.assert_array_equal(actual, stored, err_msg=err_msg)
        else:
            np.testing.assert_allclose(
                actual, stored, rtol=REPLAY_RTOL, atol=REPLAY_RTOL, err_msg=err_msg
            )


def replay_rule(entry: dict | None) -> ReplayRule:
    """The :class:`ReplayRule` for a ``skill.json`` stage entry (its ``provenance.mujoco``)."""
    prov = entry.get("provenance") if isinstance(entry, dict) else None
    recorded = prov.get("mujoco") if isinstance(prov, dict) else None
    return ReplayRule(
        recorded=None if recorded is None else str(recorded), running=mujoco.__version__
    )


@dataclass(frozen=True)
class Replay:
    """A simulated open-loop run: per-step records, as in the artifact."""

    qpos: np.ndarray  # (S, nq), S = nstep + 1, row 0 is the start
    qvel: np.ndarray
    contacts: np.ndarray  # (S, nbody) uint8
    com: np.ndarray  # (S, 3)
    com_vel: np.ndarray  # (S, 3)
    sites: np.ndarray  # (S, nsite, 3)
    frame_states: np.ndarray  # (K+1, nstate)
    failed: bool


def replay(
    model: mujoco.MjModel,
    start_state: np.ndarray,
    ctrl: np.ndarray,
    fragment_steps: int,
    *,
    rollout: BatchRollout | None = None,
) -> Replay:
    """Simulate ``ctrl`` ``(K*F, nu)`` from ``start_state`` fragment by fragment."""
    r = rollout or BatchRollout(model, nthread=1)
    F = fragment_steps
    K = len(ctrl) // F
    cs = contact_sensor_slice(model)
    t, q0, v0 = split_state(model, start_state)
    state = np.asarray(start_state)[None]
    qpos, qvel, con, com, comv, sites, frames = [q0[None]], [v0[None]], [], [], [], [], [state[0]]
    failed = False
    for k in range(K):
        res = r.rollout(state, ctrl[None, k * F : (k + 1) * F])
        qpos.append(res.qpos[0])
        qvel.append(res.qvel[0])
        # sensors lag one step: sensordata[i] describes qpos[i - 1]
        con.append(res.sensordata[0, :, cs])
        com.append(res.sensordata[0, :, 0:3])
        comv.append(res.sensordata[0, :, 3:6])
        sites.append(res.sites[0])
        state = res.end_state
        frames.append(state[0])
        failed |= bool(res.failed[0])
    # the records after the last step: sense the final state once more
    d = mujoco.MjData(model)
    mujoco.mj_setState(model, d, state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, d)
    from terrain_runner.sim.features import SENSOR_SITES, site_ids

    con.append(d.sensordata[cs][None])
    com.append(np.array(d.sensor("com").data)[None])
    comv.append(np.array(d.sensor("com_vel").data)[None])
    sites.append(d.site_xpos[site_ids(model, SENSOR_SITES)][None])
    return Replay(
        qpos=np.concatenate(qpos),
        qvel=np.concatenate(qvel),
        contacts=(np.concatenate(con) > 0).astype(np.uint8),
        com=np.concatenate(com),
        com_vel=np.concatenate(comv),
        sites=np.concatenate(sites),
        frame_states=np.stack(frames),
        failed=failed,
    )


def skill_dir(skill: str, root: str | os.PathLike | None = None) -> Path:
    """``skills/<skill>`` under ``root`` (default: the repository's, else the cwd's)."""
    if root is not None:
        return Path(root) / skill
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "skills").is_dir() and (parent / "pyproject.toml").is_file():
            return parent / "skills" / skill
    return Path.cwd() / "skills" / skill


def skill_folder(name: str | os.PathLike, *, marker: str = SKILL_FILE) -> Path:
    """The skill folder of a name or a path: ``name`` itself if it holds ``marker``
    (``skill.json``; ``recipe.yaml`` for a folder yet to be tracked), else ``skills/<name>``."""
    if os.path.isfile(os.path.join(name, marker)):
        return Path(name)
    return skill_dir(os.fspath(name))


def is_skill_folder(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory, so to be played as a skill folder."""
    return os.path.isdir(path)


def read_skill_course(folder: str | os.PathLike) -> tuple[dict, str]:
    """A skill folder's ``skill.json`` and the course its track stage ran on.

    Raises:
      SkillError: the folder has no ``tracking.npz``, or ``skill.json`` no
        track stage naming its course; both say to run ``terrain-runner track``.
    """
    folder = Path(folder)
    if not (folder / TRACK_FILE).is_file():
        raise SkillError(
            folder,
            f"no tracking artifact ({TRACK_FILE}) in this folder: "
            "run `terrain-runner track SKILL` first",
        )
    doc = read_skill_json(folder)
    stages = doc.get("stages")
    entry = stages.get("track") if isinstance(stages, dict) else None
    config = entry.get("config") if isinstance(entry, dict) else None
    course = config.get("course") if isinstance(config, dict) else None
    if not isinstance(course, str):
        raise SkillError(
            folder / SKILL_FILE,
            "no track stage with config.course: run `terrain-runner track SKILL` first",
        )
    return doc, course


def read_skill_json(folder: str | os.PathLike) -> dict:
    p = Path(folder) / SKILL_FILE
    if not p.is_file():
        return {"format_version": FORMAT_VERSION, "skill": Path(folder).name, "stages": {}}
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise SkillError(p, f"not valid JSON ({e.msg})", line=e.lineno) from None
    if doc.get("format_version") != FORMAT_VERSION:
        raise SkillError(p, f"skill format {doc.get('format_version')} is not {FORMAT_VERSION}")
    return doc


def write_stage(
    folder: str | os.PathLike, stage: str, entry: dict, *, skill: str | None = None
) -> None:
    """Record one stage's config, provenance, metrics and compute in ``skill.json``.

    ``skill`` names the skill (the recipe's, so that a folder copied or renamed
    for an experiment keeps it); by default the existing name, or the folder's.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    doc = read_skill_json(folder)
    if skill is not None:
        doc["skill"] = skill
    doc["stages"][stage] = entry
    tmp = folder / (SKILL_FILE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, folder / SKILL_FILE)


def save_tracking(folder: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "tracking.tmp.npz"
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, folder / TRACK_FILE)


def load_tracking(folder: str | os.PathLike) -> dict[str, np.ndarray]:
    p = Path(folder) / TRACK_FILE
    if not p.is_file():
        raise SkillError(p, "no tracking artifact: run `terrain-runner track SKILL` first")
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError) as e:
        raise SkillError(p, f"unreadable tracking artifact ({e})") from None
