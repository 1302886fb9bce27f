"""Retargeting by inverse kinematics with ``mink``, and foot pinning.

Two entry points:

* :func:`retarget_track` puts our character on a source
  :class:`~terrain_runner.motion.keypoints.KeypointTrack` (BVH joints, keypoint
  files), frame by frame, each frame warm-started from the previous one;
* :func:`cleanup_clip` fixes the feet of a clip that already has joint
  rotations (the DeepMimic clips, whose soles sink up to 7 cm into the floor).

Both end in the same *foot pinning* (:func:`pin_contacts`): contacts are
detected on the **source** (:mod:`terrain_runner.motion.contacts`), and in each
contact segment the foot is held with a high IK weight so that

* its lowest point is exactly on the segment's surface (no floating, no
  sinking), and
* that point does not slide: its horizontal drift in the segment is removed
  (skating 0, at most the source's).

The body is first moved up or down by a smooth offset (the mean correction
the planted feet need, interpolated across flight phases and Gaussian-filtered
over ``body_shift_sigma``), so the legs only absorb what is left; the
correction of every effector is blended in and out over ``blend_time`` outside
its contacts, so nothing pops. Planted hands (on the floor, or on a given
obstacle such as the vault box) are pinned the same way.

The fit to a source uses the track's rotations for the pelvis, torso, head,
feet and (weakly) thighs and upper arms, when it has them and they agree
with its positions; otherwise the pelvis frame comes from the hips and spine
and, for tracks without heels, the foot's roll from the knee-ankle-toe plane.
Keypoints whose bone lengths jump by more than 25 % (swapped markers) are
left out of the fit in those frames (:func:`keypoint_outliers`).

IK (per frame): ``mink.FrameTask`` on our sites (position and orientation
costs), a ``mink.PostureTask`` as regularizer, ``mink.ConfigurationLimit``
(knees and elbows in ``[0, 160°]``) and ``mink.solve_ik(..., solver="daqp")``,
iterated until the step is below ``tolerance``.

Source proportions differ from ours (the track is scaled to 1.70 m, but limb
ratios are the source's), so positions are not matched exactly: costs favour
the feet (toe, heel, ankle), then hands and the pelvis, then the rest.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

from terrain_runner.character import skeleton
from terrain_runner.errors import ClipError
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip, cycle_transform
from terrain_runner.motion.contacts import (
    FEET,
    HANDS,
    ContactConfig,
    Contacts,
    ContactSegment,
    SurfaceBox,
    _runs,
    clip_contacts,
    contact_errors,
    kinematics_points,
    obstacles_from_meta,
    track_contacts,
    track_points,
)
from terrain_runner.motion.keypoints import KeypointTrack
from terrain_runner.motion.kinematics import (
    Kinematics,
    forward_kinematics,
    humanoid_model,
    lowest_point,
)

#: Position / orientation costs of each track keypoint in the fit to a source
#: (mink FrameTask costs: residual weights per metre and per radian).
DEFAULT_POSITION_COSTS: dict[str, float] = {
    "root": 2.0,
    "chest": 0.5,
    "neck": 0.5,
    "head": 0.5,
    "head_top": 0.3,
    "hip": 1.0,
    "knee": 0.5,
    "ankle": 5.0,
    "toe": 5.0,
    "heel": 5.0,
    "shoulder": 0.5,
    "elbow": 0.5,
    "wrist": 3.0,
}
DEFAULT_ORIENTATION_COSTS: dict[str, float] = {
    "root": 1.0,  # pelvis
    "chest": 0.5,  # torso
    "head": 0.3,  # head (its sites all lie on its z axis: positions leave its twist free)
    "ankle": 0.5,  # foot
    "hip": 0.1,  # thigh: its twist, free when the knee is straight
    "shoulder": 0.1,  # upper arm: its twist, free when the elbow is straight
}


@dataclass(frozen=True)
class RetargetConfig:
    """Settings of :func:`retarget_track` and :func:`cleanup_clip`.

    Attributes:
      max_fps: sources above this rate are resampled to ``fps / k`` (120 -> 60).
      position_costs, orientation_costs: per keypoint kind (``"root"``,
        ``"hip"``, ``"toe"``, ...), for the fit to a source track.
      posture_cost: regularization towards the zero pose in the fit (per rad).
      damping: Levenberg-Marquardt damping of every IK step.
      max_iterations: IK iterations per frame (the first frame gets at least 50).
      tolerance: stop a frame when the step norm falls below this.
      pin_position_cost, pin_orientation_cost: foot pose costs in contact.
      free_position_cost, free_orientation_cost: foot pose costs out of contact.
      pin_hand_cost: hand (wrist) position cost in contact; out of contact the
        hands get ``free_hand_cost``.
      keep_root_cost, keep_root_orientation_cost: root pose costs when pinning.
      keep_posture_cost: cost (per rad) that keeps the pinned clip's joints
        near the unpinned clip's.
      pin_hands: also pin hands that the contacts hold.
      body_shift_sigma: Gaussian filter width (s) of the body's vertical shift.
      blend_time: time (s) over which a correction fades in/out of a contact.
      pin_passes: at most this many pinning passes; each re-targets what the
        last left, until every planted effector is within ``pin_tolerance`` (m).
      contact: contact-detection thresholds.
    """

    max_fps: float = 60.0
    position_costs: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_POSITION_COSTS))
    orientation_costs: dict[str, float] = field(
        default_factory=lambda: dict(DEFAULT_ORIENTATION_COSTS)
    )
    posture_cost: float = 0.02
    damping: float = 1e-4
    max_iterations: int = 8
    tolerance: float = 1e-4
    pin_position_cost: float = 30.0
    pin_orientation_cost: float = 3.0
    free_position_cost: float = 5.0
    free_orientation_cost: float = 1.0
    pin_hand_cost: float = 20.0
    free_hand_cost: float = 3.0
    keep_root_cost: float = 1.0
    keep_root_orientation_cost: float = 2.0
    keep_posture_cost: float = 0.3
    pin_hands: bool = True
    body_shift_sigma: float = 0.08
    blend_time: float = 0.2
    pin_passes: int = 3
    pin_tolerance: float = 0.005
    contact: ContactConfig = field(default_factory=ContactConfig)

    def __post_init__(self) -> None:
        for name in (
            "max_fps",
            "damping",
            "tolerance",
            "pin_position_cost",
            "free_position_cost",
            "pin_hand_cost",
            "free_hand_cost",
            "keep_root_cost",
            "pin_tolerance",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"RetargetConfig.{name} must be positive, got {v}")
        for name in (
            "posture_cost",
            "pin_orientation_cost",
            "free_orientation_cost",
            "keep_root_orientation_cost",
            "keep_posture_cost",
            "body_shift_sigma",
            "blend_time",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"RetargetConfig.{name} must be >= 0, got {v}")
        if self.max_iterations < 1 or self.pin_passes < 0:
            raise ValueError("RetargetConfig.max_iterations must be >= 1, pin_passes >= 0")
        for d in (self.position_costs, self.orientation_costs):
            for k, v in d.items():
                if not (np.isfinite(v) and v >= 0):
                    raise ValueError(f"RetargetConfig cost {k!r} must be >= 0, got {v}")


@dataclass(frozen=True)
class RetargetResult:
    """A retargeted clip with what it was measured against.

    Attributes:
      clip: the result on our skeleton.
      contacts: contacts detected on the source (at ``clip.fps``).
      source_points: per effector of ``contacts.bodies``, the source's
        ``(T, n, 3)`` contact points (keypoints, or the box corners of the
        unpinned clip).
      seconds: wall-clock time of the whole retargeting.
      ik_frames: number of IK frame solves (all passes, padding included).
    """

    clip: MotionClip
    contacts: Contacts
    source_points: list[np.ndarray]
    seconds: float = 0.0
    ik_frames: int = 0

    def errors(self, *, which: str = "retargeted", bodies: Sequence[str] = FEET):
        """:class:`~terrain_runner.motion.contacts.ContactErrors` of the source or the result."""
        if which == "source":
            pts = [self.source_points[self.contacts.bodies.index(b)] for b in bodies]
        elif which == "retargeted":
            pts = kinematics_points(forward_kinematics(self.clip), bodies)
        else:
            raise ValueError(f"which must be 'source' or 'retargeted', got {which!r}")
        return contact_errors(self.contacts, pts, bodies=bodies)


# ---------------------------------------------------------------------------
# the IK solver
# ---------------------------------------------------------------------------


class _IK:
    """Frame-by-frame IK on a fixed set of site tasks (mink, daqp)."""

    def __init__(
        self,
        sites: Sequence[str],
        *,
        damping: float,
        max_iterations: int,
        tolerance: float,
        model: mujoco.MjModel | None = None,
    ) -> None:
        self.model = model if model is not None else humanoid_model()
        self.conf = mink.Configuration(self.model)
        self.sites = tuple(sites)
        self.tasks = [
            mink.FrameTask(s, "site", position_cost=1.0, orientation_cost=0.0) for s in sites
        ]
        self.posture = mink.PostureTask(self.model, cost=1.0)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.damping = damping
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.n_iterations = 0

    def solve(
        self,
        q0: np.ndarray,
        pos: np.ndarray,
        quat_wxyz: np.ndarray,
        pos_cost: np.ndarray,
        ori_cost: np.ndarray,
        *,
        posture_q: np.ndarray,
        posture_cost: float,
        max_iterations: int | None = None,
    ) -> np.ndarray:
        """Solve one frame.

        Args:
          q0: ``(nq,)`` start configuration.
          pos: ``(K, 3)`` target positions of the sites.
          quat_wxyz: ``(K, 4)`` target orientations (used where ``ori_cost > 0``).
          pos_cost, ori_cost: ``(K,)`` costs for this frame (0 drops a term);
            ``pos_cost`` may be ``(K, 3)``, a cost per axis of each site's own frame.
          posture_q: ``(nq,)`` posture target; ``posture_cost`` its cost.

        Returns:
          ``(nq,)`` the solution.
        """
        active = []
        for task, p, qw, pc, oc in zip(self.tasks, pos, quat_wxyz, pos_cost, ori_cost, strict=True):
            if np.all(np.asarray(pc) <= 0) and oc <= 0:
                continue
            task.set_position_cost(pc)
            task.set_orientation_cost(oc)
            task.set_target(mink.SE3(wxyz_xyz=np.concatenate([qw, p])))
            active.append(task)
        if posture_cost > 0:
            self.posture.set_cost(posture_cost)
            self.posture.set_target(posture_q)
            active.append(self.posture)
        q = np.array(q0, float)
        # stay inside the hinge limits (mink refuses to start outside them)
        for j in skeleton.JOINTS:
            if j.kind == skeleton.HINGE:
                lo, hi = self.model.jnt_range[self.model.joint(j.name).id]
                q[j.qpos_adr] = np.clip(q[j.qpos_adr], lo, hi)
        self.conf.update(q)
        n = max_iterations or self.max_iterations
        for _ in range(n):
            v = mink.solve_ik(
                self.conf,
                active,
                dt=1.0,
                solver="daqp",
                damping=self.damping,
                limits=self.limits,
            )
            self.conf.integrate_inplace(v, 1.0)
            self.n_iterations += 1
            if np.linalg.norm(v) < self.tolerance:
                break
        return np.array(self.conf.q)


# ---------------------------------------------------------------------------
# tracks: resampling and IK targets
# ---------------------------------------------------------------------------


def resample_track(track: KeypointTrack, fps: float) -> KeypointTrack:
    """The track at another frame rate over the same duration.

    Positions are interpolated linearly, rotations by slerp.
    """
    T = track.n_frames
    duration = (T - 1) / track.fps
    n = int(round(duration * fps)) + 1
    if n == T:
        return track
    src = np.arange(T) / track.fps
    t = np.linspace(0.0, duration, n)
    P = track.positions
    flat = P.reshape(T, -1)
    pos = np.stack([np.interp(t, src, flat[:, i]) for i in range(flat.shape[1])], axis=1)
    rot = None
    if track.rotations is not None:
        R = np.asarray(track.rotations, float)
        rot = np.empty((n, len(track.names), 3, 3))
        for k in range(len(track.names)):
            qk = quat.from_matrix(R[:, k])
            rot[:, k] = quat.to_matrix(quat.slerp_series(src, qk, t))
    return KeypointTrack(
        names=track.names,
        positions=pos.reshape(n, len(track.names), 3),
        fps=(n - 1) / duration,
        rotations=rot,
        source=track.source,
        meta={**track.meta, "resampled_from_fps": track.fps},
    )


def _kind(site: str) -> str:
    return site.removeprefix("right_").removeprefix("left_")


def _frame_from_axes(y: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations whose y axis is ``y`` and z axis is nearest ``up``."""
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    x = np.cross(y, up)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _root_rotation_from_positions(track: KeypointTrack) -> np.ndarray | None:
    """Pelvis rotation from the hips (lateral axis) and the spine (up), or None."""
    names = track.names
    if "left_hip" not in names or "right_hip" not in names:
        return None
    y = track.position("left_hip") - track.position("right_hip")
    base = (
        track.position("root")
        if "root" in names
        else 0.5 * (track.position("left_hip") + track.position("right_hip"))
    )
    for top in ("chest", "neck", "head"):
        if top in names:
            up = track.position(top) - base
            break
    else:
        if "left_shoulder" in names and "right_shoulder" in names:
            up = 0.5 * (track.position("left_shoulder") + track.position("right_shoulder")) - base
        else:
            up = np.broadcast_to([0.0, 0.0, 1.0], y.shape)
    return _frame_from_axes(y, up)


def _foot_rotation_from_positions(track: KeypointTrack, side: str) -> np.ndarray | None:
    """Foot rotation from knee, ankle and toe, for tracks without a heel; else None.

    The lateral axis is normal to the knee-ankle-toe plane; the foot's x axis
    is the ankle->toe direction raised by the pitch of our own ankle->toe
    vector (our toe site is on the sole, below and ahead of the ankle).
    """
    names = track.names
    knee, ankle, toe = f"{side}_knee", f"{side}_ankle", f"{side}_toe"
    if f"{side}_heel" in names or not all(n in names for n in (knee, ankle, toe)):
        return None
    a = track.position(ankle)
    x = track.position(toe) - a
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(track.position(knee) - a, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    F = np.stack([x, y, np.cross(x, y)], axis=-1)
    # our ankle -> toe vector in the foot frame: (forward, 0, -down)
    m = humanoid_model()
    v = np.array(m.site(f"{side}_toe").pos) - np.array(m.site(f"{side}_ankle").pos)
    phi = np.arctan2(-v[2], v[0])
    c, sn = np.cos(phi), np.sin(phi)
    Ry = np.array([[c, 0.0, sn], [0.0, 1.0, 0.0], [-sn, 0.0, c]])
    return F @ Ry.T


def _rotation_agrees(R_track: np.ndarray, R_ref: np.ndarray, max_deg: float = 35.0) -> bool:
    """Whether two ``(T, 3, 3)`` rotation series agree (median angle below ``max_deg``)."""
    rel = np.einsum("tji,tjk->tik", R_track, R_ref)
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return bool(np.median(np.degrees(np.arccos(cos))) < max_deg)


def _track_targets(
    track: KeypointTrack, cfg: RetargetConfig
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """IK targets of a track: sites, ``(T,K,3)`` positions, ``(T,K,4)`` orientations, costs.

    Rotations are used for the pelvis, the torso and the feet when the track
    gives them and they agree with the positions; the pelvis rotation is
    otherwise derived from the hips and the spine.
    """
    notes: dict = {}
    sites = [n for n in track.names if cfg.position_costs.get(_kind(n), 0.0) > 0]
    if "root" not in track.names:
        raise ClipError(track.source or None, "track has no 'root' keypoint")
    K = len(sites)
    T = track.n_frames
    pos = np.stack([track.position(s) for s in sites], axis=1)
    ori = np.zeros((T, K, 4))
    ori[..., 0] = 1.0
    pc = np.array([cfg.position_costs[_kind(s)] for s in sites])
    oc = np.zeros(K)
    R_all = None if track.rotations is None else np.asarray(track.rotations, float)
    derived_root = _root_rotation_from_positions(track)
    for k, s in enumerate(sites):
        c = (
            cfg.orientation_costs.get(_kind(s), 0.0)
            if s in ("root", "chest", "head") or _kind(s) in ("ankle", "hip", "shoulder")
            else 0.0
        )
        if c <= 0:
            continue
        R = None if R_all is None else R_all[:, track.index(s)]
        if s == "root":
            if R is not None and derived_root is not None and not _rotation_agrees(R, derived_root):
                notes["root_rotation"] = "track rotation disagrees with the hips; derived instead"
                R = derived_root
            elif R is None:
                R = derived_root
                notes["root_rotation"] = "derived from hips and spine"
        elif R is not None and _kind(s) == "ankle":
            # the foot's x axis should point from heel (or ankle) to toe
            side = s.split("_")[0]
            if f"{side}_toe" in track.names:
                fwd = track.position(f"{side}_toe") - track.position(s)
                fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
                if np.median(np.einsum("ti,ti->t", R[:, :, 0], fwd)) < 0.5:
                    notes[f"{s}_rotation"] = "track rotation disagrees with the toe; ignored"
                    R = None
        elif R is not None and _kind(s) in ("hip", "shoulder"):
            # the segment's -z axis should point down the bone (to knee / elbow)
            side = s.split("_")[0]
            child = f"{side}_{'knee' if _kind(s) == 'hip' else 'elbow'}"
            if child in track.names:
                bone = track.position(child) - track.position(s)
                bone /= np.linalg.norm(bone, axis=1, keepdims=True)
                if np.median(np.einsum("ti,ti->t", -R[:, :, 2], bone)) < 0.8:
                    notes[f"{s}_rotation"] = "track rotation disagrees with the bone; ignored"
                    R = None
        if R is None and _kind(s) == "ankle":
            # ankle + toe leave the foot's roll free; the knee fixes it
            R = _foot_rotation_from_positions(track, s.split("_")[0])
            if R is not None:
                notes[f"{s}_rotation"] = "derived from knee, ankle and toe"
        if R is None:
            continue
        ori[:, k] = quat.from_matrix(R)
        oc[k] = c
    return sites, pos, ori, pc, oc, notes


def _initial_pose(root_pos: np.ndarray, root_quat: np.ndarray) -> np.ndarray:
    q = np.array(humanoid_model().qpos0)
    q[0:3] = root_pos
    q[3:7] = root_quat
    return q


def fit_track(
    track: KeypointTrack,
    *,
    config: RetargetConfig | None = None,
    progress=None,
) -> tuple[MotionClip, int]:
    """Plain IK fit of our character to a track (no contact handling).

    Returns:
      ``(clip, n_iterations)``: the clip at the track's rate and the total
      number of IK iterations.
    """
    cfg = config or RetargetConfig()
    sites, pos, ori, pc, oc, notes = _track_targets(track, cfg)
    ik = _IK(sites, damping=cfg.damping, max_iterations=cfg.max_iterations, tolerance=cfg.tolerance)
    T = track.n_frames
    # keypoints whose bones change length by more than a quarter are dropped
    # from the fit in those frames (marker swaps, e.g. the LAAS knees)
    good = keypoint_outliers(track, sites) == 0
    if not good.all():
        notes["outliers"] = {
            s: np.flatnonzero(~good[:, k]).tolist()
            for k, s in enumerate(sites)
            if not good[:, k].all()
        }
    qpos = np.empty((T, skeleton.NQ))
    ri = sites.index("root")
    q0 = _initial_pose(pos[0, ri], ori[0, ri] if oc[ri] > 0 else np.array([1.0, 0, 0, 0]))
    zero = np.array(ik.model.qpos0)
    for t in range(T):
        q0 = ik.solve(
            q0,
            pos[t],
            ori[t],
            pc * good[t],
            oc * good[t],
            posture_q=zero,
            posture_cost=cfg.posture_cost,
            max_iterations=max(50, cfg.max_iterations) if t == 0 else cfg.max_iterations,
        )
        qpos[t] = q0
        if progress is not None:
            progress(1)
    name = track.meta.get("name") or _stem(track.source)
    clip = MotionClip(
        qpos=qpos,
        fps=track.fps,
        name=name,
        source=track.source,
        meta={"format": track.meta.get("format", "keypoints"), "fit_notes": notes},
    )
    return clip, ik.n_iterations


def _stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0] if path else "track"


#: Bones whose lengths are checked for outliers (pairs of site kinds, per side).
_BONES = (
    ("hip", "knee"),
    ("knee", "ankle"),
    ("ankle", "toe"),
    ("ankle", "heel"),
    ("shoulder", "elbow"),
    ("elbow", "wrist"),
)


def keypoint_outliers(
    track: KeypointTrack, sites: Sequence[str] | None = None, *, tolerance: float = 0.25
) -> np.ndarray:
    """``(T, K)`` int: 1 where a keypoint is an outlier in a frame.

    A bone (hip-knee, knee-ankle, ankle-toe, ankle-heel, shoulder-elbow,
    elbow-wrist) is bad in a frame when its length is more than
    ``tolerance`` off its median. Each bad bone is blamed on the endpoint with
    more bad bones in that frame, then with the larger share of bad bones
    (both on a tie): a swapped knee marker, which breaks both leg bones, is
    blamed on the knee alone, a stray wrist on the wrist.
    """
    sites = tuple(track.names if sites is None else sites)
    T = track.n_frames
    bad = {s: np.zeros(T) for s in sites}
    n = {s: 0 for s in sites}
    bones = []
    for side in ("right", "left"):
        for a, b in _BONES:
            sa, sb = f"{side}_{a}", f"{side}_{b}"
            if sa in sites and sb in sites:
                length = np.linalg.norm(track.position(sa) - track.position(sb), axis=1)
                med = np.median(length)
                off = np.abs(length / med - 1.0) > tolerance if med > 0 else np.zeros(T, bool)
                bones.append((sa, sb, off))
                bad[sa] += off
                bad[sb] += off
                n[sa] += 1
                n[sb] += 1
    out = np.zeros((T, len(sites)), int)
    idx = {s: k for k, s in enumerate(sites)}
    for sa, sb, off in bones:
        # more bad bones first, then the larger share of bad bones
        fa = bad[sa] + 0.5 * bad[sa] / n[sa]
        fb = bad[sb] + 0.5 * bad[sb] / n[sb]
        out[:, idx[sa]] |= off & (fa >= fb)
        out[:, idx[sb]] |= off & (fb >= fa)
    return out


# ---------------------------------------------------------------------------
# foot pinning
# ---------------------------------------------------------------------------


def _blend_corrections(values: np.ndarray, mask: np.ndarray, blend: int) -> np.ndarray:
    """Fill ``(T, d)`` corrections outside ``mask`` so that they fade smoothly.

    Inside contact frames the values are kept. Between two contacts closer
    than ``2 * blend`` frames the correction moves from one to the other with
    a smoothstep; otherwise it fades to 0 over ``blend`` frames after a contact
    and in from 0 over ``blend`` frames before the next one.
    """
    T = len(values)
    out = np.zeros_like(values)
    out[mask] = values[mask]
    runs = _runs(mask)
    if not runs:
        return out

    def ss(w):
        w = np.clip(w, 0.0, 1.0)
        return w * w * (3 - 2 * w)

    # gaps between contacts, and the two open ends
    edges = [(None, runs[0][0])] + [(runs[i][1], runs[i + 1][0]) for i in range(len(runs) - 1)]
    edges.append((runs[-1][1], None))
    for a, b in edges:
        if a is None and b is None:
            continue
        if a is not None and b is not None and b - a <= 2 * blend:
            va, vb = values[a - 1], values[b]
            t = np.arange(a, b)
            w = ss((t - (a - 1)) / (b - a + 1))[:, None]
            out[a:b] = va + w * (vb - va)
            continue
        if a is not None:  # fade out after a contact
            stop = T if b is None else b
            t = np.arange(a, min(a + blend, stop))
            w = ss((t - (a - 1)) / (blend + 1))[:, None]
            out[t] = (1 - w) * values[a - 1]
        if b is not None:  # fade in before a contact
            start = 0 if a is None else a
            t = np.arange(max(b - blend, start), b)
            w = ss((b - t) / (blend + 1))[:, None]
            out[t] = (1 - w) * values[b]
    return out


def _effector_corrections(
    kin: Kinematics, contacts: Contacts, body: str, shift: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(T, 3)`` translation that puts ``body``'s contact point on its surface, at rest.

    Computed for the clip ``kin`` after the body shift ``shift`` (T,): in each
    contact segment the lowest point is moved to the surface height and its
    horizontal drift over the segment is removed (about the segment's mean,
    so the foot moves as little as possible). Zero out of contact.

    Returns:
      ``(corr, mask)``: ``(T, 3)`` corrections and the ``(T,)`` contact mask.
    """
    pts = kinematics_points(kin, [body])[0]
    T = len(pts)
    r = np.arange(T)
    lowest = np.argmin(pts[..., 2], axis=1)
    low = pts[r, lowest]
    corr = np.zeros((T, 3))
    mask = np.zeros(T, bool)
    for seg in contacts.of(body):
        a, b = seg.start, seg.end
        corr[a:b, 2] = seg.surface - (low[a:b, 2] + shift[a:b])
        # horizontal: hold the lowest material point still from each frame to
        # the next (forward differences of the point that is lowest at t)
        c = lowest[a : b - 1]
        step = pts[r[a + 1 : b], c, :2] - pts[r[a : b - 1], c, :2]
        drift = np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])
        corr[a:b, :2] = -(drift - drift.mean(axis=0))
        mask[a:b] = True
    return corr, mask


def _finish_corrections(
    corr: np.ndarray, mask: np.ndarray, low_z: np.ndarray, blend: int
) -> np.ndarray:
    """Blend contact corrections out of contact; never push a free point below the floor.

    ``low_z`` (T,) is the height the lowest point would have with no correction.
    """
    corr = _blend_corrections(corr, mask, blend)
    z = low_z + corr[:, 2]
    below = ~mask & (z < 0.0)
    corr[below, 2] -= z[below]
    return corr


def _body_shift(kin: Kinematics, contacts: Contacts, cfg: RetargetConfig) -> np.ndarray:
    """``(T,)`` smooth vertical shift of the whole body that best seats the planted feet."""
    T = kin.n_frames
    need = np.zeros(T)
    count = np.zeros(T)
    for body, pts in zip(FEET, kinematics_points(kin, FEET), strict=True):
        if body not in contacts.bodies:
            continue
        low, _ = lowest_point(pts, kin.fps)
        for seg in contacts.of(body):
            need[seg.start : seg.end] += seg.surface - low[seg.start : seg.end, 2]
            count[seg.start : seg.end] += 1
    have = count > 0
    if not have.any():
        return np.zeros(T)
    idx = np.flatnonzero(have)
    shift = np.interp(np.arange(T), idx, need[idx] / count[idx])
    sigma = cfg.body_shift_sigma * kin.fps
    if sigma > 0:
        shift = gaussian_filter1d(shift, sigma, mode="nearest")
    return shift


#: Sites that carry the pose when pinning: pelvis, head, feet, hands.
_PIN_SITES = ("root", "chest", "head", "right_ankle", "left_ankle", "right_wrist", "left_wrist")


def pin_contacts(
    clip: MotionClip,
    contacts: Contacts,
    *,
    config: RetargetConfig | None = None,
    progress=None,
) -> tuple[MotionClip, int]:
    """Pin the effectors of ``clip`` to their surfaces during ``contacts``.

    IK towards the clip's own poses (root pose, head, posture) shifted by a
    smooth vertical body offset, with the feet (and hands) moved by their
    contact corrections and weighted high in contact.

    Args:
      clip: the clip to fix.
      contacts: contact segments on ``clip``'s frames (e.g. from the source).
      config: costs and timing.

    Returns:
      ``(pinned clip, n_iterations)``.
    """
    cfg = config or RetargetConfig()
    if contacts.n_frames != clip.n_frames:
        raise ValueError(f"contacts have {contacts.n_frames} frames, clip {clip.n_frames}")
    total = 0
    out = clip
    for passes in range(1, max(1, cfg.pin_passes) + 1):
        out, n = _pin_once(clip, out, contacts, cfg, progress)
        out = out.replace(meta={**out.meta, "pin_passes": passes})
        total += n
        # another pass only while a planted effector is still off its surface
        kin = forward_kinematics(out)
        bodies = [b for b in contacts.bodies if contacts.of(b)]
        err = contact_errors(contacts, kinematics_points(kin, bodies), bodies=bodies)
        if err.height_max <= cfg.pin_tolerance:
            break
    return out, total


def _pin_once(
    reference: MotionClip,
    current: MotionClip,
    contacts: Contacts,
    cfg: RetargetConfig,
    progress,
) -> tuple[MotionClip, int]:
    """One pinning pass: targets from ``reference`` with corrections measured on ``current``.

    The first pass has ``current is reference``. A later pass measures what is
    left of the contact errors on ``current`` and adds it to the targets.
    """
    kin_ref = forward_kinematics(reference)
    kin_cur = kin_ref if current is reference else forward_kinematics(current)
    T = reference.n_frames
    blend = max(1, int(round(cfg.blend_time * reference.fps)))
    # -- smooth whole-body vertical shift, from the planted feet --------------
    shift = _body_shift(kin_ref, contacts, cfg)
    # -- per-effector corrections (measured on the current result) ------------
    pinned = [b for b in FEET if b in contacts.bodies]
    if cfg.pin_hands:
        pinned += [b for b in HANDS if b in contacts.bodies and contacts.of(b)]
    site_of = {
        "right_foot": "right_ankle",
        "left_foot": "left_ankle",
        "right_hand": "right_wrist",
        "left_hand": "left_wrist",
    }
    K = len(_PIN_SITES)
    pos = np.empty((T, K, 3))
    ori = np.empty((T, K, 4))
    pc = np.zeros((T, K))
    oc = np.zeros((T, K))
    for k, s in enumerate(_PIN_SITES):
        pos[:, k] = kin_ref.site(s)
        pos[:, k, 2] += shift
    # orientations of the sites' bodies (site frames are their bodies' frames)
    body_of = {"root": "pelvis", "chest": "torso", "head": "head"}
    body_of.update({"right_ankle": "right_foot", "left_ankle": "left_foot"})
    body_of.update({"right_wrist": "right_hand", "left_wrist": "left_hand"})
    for k, s in enumerate(_PIN_SITES):
        ori[:, k] = quat.from_matrix(kin_ref.body_rotation(body_of[s]))
    i = {s: k for k, s in enumerate(_PIN_SITES)}
    pc[:, i["root"]] = cfg.keep_root_cost
    oc[:, i["root"]] = cfg.keep_root_orientation_cost
    oc[:, i["chest"]] = 0.5 * cfg.keep_root_orientation_cost
    pc[:, i["head"]] = 0.2 * cfg.keep_root_cost
    for side in ("right", "left"):
        pc[:, i[f"{side}_ankle"]] = cfg.free_position_cost
        oc[:, i[f"{side}_ankle"]] = cfg.free_orientation_cost
        pc[:, i[f"{side}_wrist"]] = cfg.free_hand_cost
    for body in pinned:
        k = i[site_of[body]]
        # what the reference needs, plus what the current result still misses
        corr, m = _effector_corrections(kin_ref, contacts, body, shift)
        if current is not reference:
            left, _ = _effector_corrections(kin_cur, contacts, body, np.zeros(T))
            corr[m] += left[m]
        low_z = lowest_point(kinematics_points(kin_ref, [body])[0], reference.fps)[0][:, 2]
        corr = _finish_corrections(corr, m, low_z + shift, blend)
        pos[:, k] += corr
        if body in FEET:
            pc[m, k] = cfg.pin_position_cost
            oc[m, k] = cfg.pin_orientation_cost
        else:
            pc[m, k] = cfg.pin_hand_cost
    ik = _IK(
        _PIN_SITES, damping=cfg.damping, max_iterations=cfg.max_iterations, tolerance=cfg.tolerance
    )
    qref = np.array(reference.qpos)
    qcur = np.array(current.qpos)
    out = np.empty_like(qref)
    for t in range(T):
        q0 = qcur[t].copy()
        if current is reference:
            q0[2] += shift[t]
        out[t] = ik.solve(
            q0,
            pos[t],
            ori[t],
            pc[t],
            oc[t],
            posture_q=qref[t],
            posture_cost=cfg.keep_posture_cost,
        )
        if progress is not None:
            progress(1)
    meta = {
        **reference.meta,
        "pinned": True,
        "body_shift_m": [round(float(shift.min()), 4), round(float(shift.max()), 4)],
    }
    return reference.replace(qpos=out, meta=meta), ik.n_iterations


# ---------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------


def _rate_divisor(fps: float, max_fps: float) -> int:
    return max(1, int(np.ceil(fps / max_fps - 0.01)))


def retarget_track_result(
    track: KeypointTrack,
    *,
    config: RetargetConfig | None = None,
    obstacles: Sequence[SurfaceBox] | None = None,
    name: str | None = None,
    progress=None,
) -> RetargetResult:
    """:func:`retarget_track`, also returning the source contacts and points."""
    cfg = config or RetargetConfig()
    t0 = time.perf_counter()
    k = _rate_divisor(track.fps, cfg.max_fps)
    src = resample_track(track, track.fps / k) if k > 1 else track
    # -- contacts on the source ------------------------------------------------
    if obstacles is None:
        obstacles = obstacles_from_meta(track.meta)
    contacts = track_contacts(src, config=cfg.contact, obstacles=obstacles)
    src_points = track_points(src, contacts.bodies)
    # -- plain fit, then pin the feet ------------------------------------------
    fit, n1 = fit_track(src, config=cfg, progress=progress)
    pinned, n2 = pin_contacts(fit, contacts, config=cfg, progress=progress)
    dt = time.perf_counter() - t0
    meta = {
        **pinned.meta,
        "format": track.meta.get("format", "keypoints"),
        "source_fps": track.fps,
        "contacts": contacts.to_list(),
        "retarget": {"seconds": round(dt, 3), "ik_iterations": n1 + n2},
    }
    clip = pinned.replace(meta=meta, name=name or pinned.name)
    n_solves = src.n_frames * (1 + pinned.meta["pin_passes"])
    return RetargetResult(clip, contacts, src_points, seconds=dt, ik_frames=n_solves)


def retarget_track(
    track: KeypointTrack,
    *,
    config: RetargetConfig | None = None,
    obstacles: Sequence[SurfaceBox] | None = None,
    name: str | None = None,
) -> MotionClip:
    """Retarget a source keypoint track onto our character.

    Steps: resample to at most ``config.max_fps``; detect foot/hand contacts
    on the source; fit our character by IK frame by frame (warm-started);
    pin the effectors during the source's contacts (:func:`pin_contacts`).

    Args:
      track: world positions (and optional rotations) of our site names,
        Z-up, scaled to 1.70 m.
      config: costs, thresholds, timing.
      obstacles: boxes whose tops support contacts (e.g. the vault box);
        by default those in ``track.meta`` (:func:`obstacles_from_meta`).
      name: the clip's name (default: from the track).

    Returns:
      The clip, with ``meta["contacts"]`` holding the source's contact segments.
    """
    return retarget_track_result(track, config=config, obstacles=obstacles, name=name).clip


def _pad_cycle(qpos: np.ndarray, n: int) -> np.ndarray:
    """A cycle with ``n`` frames of the previous and next cycles around it."""
    step = cycle_transform(qpos)
    n = min(n, len(qpos) - 1)
    prev = step(qpos[-1 - n : -1], inverse=True)
    nxt = step(qpos[1 : 1 + n])
    return np.concatenate([prev, qpos, nxt])


def cleanup_clip_result(
    clip: MotionClip,
    *,
    config: RetargetConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
    progress=None,
) -> RetargetResult:
    """:func:`cleanup_clip`, also returning its contacts and the unpinned contact points."""
    cfg = config or RetargetConfig()
    t0 = time.perf_counter()
    k = _rate_divisor(clip.fps, cfg.max_fps)
    src = clip.resample(clip.fps / k) if k > 1 else clip
    T = src.n_frames
    # a loop is padded with its neighbouring cycles, so that contacts and
    # corrections near its ends see the frames around the seam
    pad = T - 1 if src.loop else 0
    work = src.replace(qpos=_pad_cycle(src.qpos, pad)) if pad else src
    kin = forward_kinematics(work)
    bodies = FEET + HANDS
    contacts = clip_contacts(kin, bodies=bodies, config=cfg.contact, obstacles=obstacles)
    pinned, n = pin_contacts(work, contacts, config=cfg, progress=progress)
    if pad:
        qp = pinned.qpos[pad : pad + T]
        contacts = _cut_contacts(contacts, pad, pad + T)
    else:
        qp = pinned.qpos
    # the source, as measured: the clip as given
    src_points = kinematics_points(forward_kinematics(src), bodies)
    dt = time.perf_counter() - t0
    meta = {
        **pinned.meta,
        "contacts": contacts.to_list(),
        "retarget": {"seconds": round(dt, 3), "ik_iterations": n},
    }
    out = src.replace(qpos=qp, meta=meta, source=f"{clip.source} [feet pinned]")
    n_solves = len(work.qpos) * pinned.meta["pin_passes"]
    return RetargetResult(out, contacts, src_points, seconds=dt, ik_frames=n_solves)


def _cut_contacts(c: Contacts, a: int, b: int) -> Contacts:
    segs = []
    for s in c.segments:
        lo, hi = max(s.start, a), min(s.end, b)
        if hi > lo:
            segs.append(ContactSegment(s.body, lo - a, hi - a, s.surface))
    return Contacts(c.bodies, b - a, c.fps, tuple(segs))


def cleanup_clip(
    clip: MotionClip,
    *,
    config: RetargetConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
) -> MotionClip:
    """Pin the feet (and hands) of a clip that already has joint rotations.

    Contacts are detected on the clip's own forward kinematics; IK then
    follows the clip's own poses with the planted effectors on their surfaces
    and without sliding, after a smooth vertical shift of the whole body.
    A loop is processed with its neighbouring cycles (moved by the cycle's
    displacement), so contacts across the seam are seen whole. Its seam is
    kept as given: closing it is :meth:`MotionClip.looped`'s job, and since
    spreading a seam mismatch moves the feet (up to 25 cm for DeepMimic's
    run), clean a looped clip again: ``cleanup_clip(clip.looped(n))``. Clips above ``config.max_fps`` are resampled.

    Returns:
      The fixed clip, with ``meta["contacts"]``.
    """
    return cleanup_clip_result(clip, config=config, obstacles=obstacles).clip
