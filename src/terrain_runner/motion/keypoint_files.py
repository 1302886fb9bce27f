"""Keypoint ``.npz`` files -> :class:`~terrain_runner.motion.keypoints.KeypointTrack`,
and the steps that every reader (this one and :mod:`terrain_runner.motion.bvh`)
shares to put a source motion into our world.

Readers:

* :func:`load_keypoint_npz`: the generated speed vault
  (``generated/speed_vault_0.7m_keypoints.npz``: 18 keypoints with world
  positions and rotation matrices, foot contacts and the vaulted box; Z-up,
  30 fps).
* :func:`load_laas_npz`: the LAAS Parkour joint positions
  (``laas/parkour_vaults_joint_positions.npz`` + ``clips.json``: 16 joints,
  one array per clip, Z-up, 25 fps).

Shared steps (:func:`finish_track`), applied to source points already in a
Z-up world (source units):

1. **Facing.** The left-right vector at the start of the clip (left hip
   minus right hip, plus left shoulder minus right shoulder when both exist,
   made horizontal and averaged over the first 0.25 s, which cancels the
   pelvis/shoulder counter-rotation of a stride) gives the character's left;
   its forward is ``left x up``. The whole clip is turned about z so that
   this forward is +x (and left is +y).
2. **Origin.** The root (pelvis centre, between the hips) of the first frame
   is moved to x = y = 0; heights are kept, so the source floor stays z = 0.
3. **Floor.** The floor under the feet (5th percentile over frames of the
   lowest toe/heel point) is recorded in ``meta["floor_estimate_m"]``;
   ``ground=True`` shifts heights to put it at z = 0.
4. **Scale.** Positions are converted to metres with the inferred unit
   (``metric_scale``, m per source unit) and then scaled uniformly by
   ``retarget_scale = target height / source standing height (m)`` so the
   source body matches our 1.70 m character. Speeds scale with body size.
5. **Rotations** (when the source has segment rotations) are turned into our
   body convention: ``rotations[t, k] @ v`` is, in our world, the direction
   of the source segment that holds keypoint ``k`` for a vector ``v`` given
   in our body frame in the zero pose (x forward, y left, z up, arms hanging
   down). Identity means "aligned with our body in the zero pose".
6. Optional **resampling** to another frame rate (positions linearly,
   rotations by slerp).

Every track lists, in ``meta``, the scales, the facing turn and origin shift
(``world_transform``), which sites were synthesized and which are missing.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import ClipError, require_file
from terrain_runner.motion.keypoints import SITE_NAMES, KeypointTrack

__all__ = [
    "BODY_OF_SITE",
    "LENGTH_UNITS",
    "finish_track",
    "infer_unit",
    "leg_based_height",
    "load_keypoint_npz",
    "load_laas_npz",
    "min_rotation",
    "body_rotation_corrections",
    "facing_yaw",
    "frame_from_left_up",
    "laas_clip_names",
]

SIDES = ("right", "left")

#: Our body that carries each site (see terrain_runner.character.humanoid).
BODY_OF_SITE: dict[str, str] = {
    "root": "pelvis",
    "chest": "torso",
    "neck": "head",
    "head": "head",
    "head_top": "head",
    **{
        f"{s}_{part}": f"{s}_{body}"
        for s in SIDES
        for part, body in (
            ("hip", "thigh"),
            ("knee", "shin"),
            ("ankle", "foot"),
            ("toe", "foot"),
            ("heel", "foot"),
            ("shoulder", "upper_arm"),
            ("elbow", "forearm"),
            ("wrist", "hand"),
        )
    },
}

#: The site at a body's origin, whose source joint's rotation is the body's
#: (for the head, the skull: the ``head`` site, falling back on the others).
BODY_ORIGIN_SITES: dict[str, tuple[str, ...]] = {
    "pelvis": ("root",),
    "torso": ("chest",),
    "head": ("head", "head_top", "neck"),
    **{
        f"{s}_{body}": (f"{s}_{part}",)
        for s in SIDES
        for part, body in (
            ("hip", "thigh"),
            ("knee", "shin"),
            ("ankle", "foot"),
            ("shoulder", "upper_arm"),
            ("elbow", "forearm"),
            ("wrist", "hand"),
        )
    },
}

#: Bone of each limb body: (our zero-pose direction, from-site, to-site). The
#: source's rest-pose direction of the same bone sets the rest correction.
#: Feet use heel->toe made horizontal (or ankle->toe when there is no heel).
_DOWN = np.array([0.0, 0.0, -1.0])
BODY_BONES: dict[str, tuple[np.ndarray, str, str]] = {
    **{
        f"{s}_{body}": (_DOWN, f"{s}_{a}", f"{s}_{b}")
        for s in SIDES
        for body, a, b in (
            ("thigh", "hip", "knee"),
            ("shin", "knee", "ankle"),
            ("upper_arm", "shoulder", "elbow"),
            ("forearm", "elbow", "wrist"),
        )
    },
    **{f"{s}_foot": (np.array([1.0, 0.0, 0.0]), f"{s}_heel", f"{s}_toe") for s in SIDES},
}

#: Length units a source may be in (metres per unit). ``cmu`` is the CMU
#: ASF unit (``:units length 0.45``: 1/0.45 inch).
LENGTH_UNITS: dict[str, float] = {
    "metre": 1.0,
    "centimetre": 0.01,
    "millimetre": 0.001,
    "inch": 0.0254,
    "foot": 0.3048,
    "cmu": 0.0254 / 0.45,
}
#: A nominal adult standing height (m) used only to pick the unit.
NOMINAL_HEIGHT = 1.65
PLAUSIBLE_HEIGHT = (1.0, 2.4)

# Our character, at 1.70 m: ratio of standing height to standing hip height.
_CFG = HumanoidConfig()
HEIGHT_PER_LEG = _CFG.height / _CFG.standing_root_height


# ---------------------------------------------------------------------------
# Small geometry helpers
# ---------------------------------------------------------------------------


def min_rotation(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(3, 3)`` the smallest rotation that takes direction ``u`` to direction ``v``."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    v = np.asarray(v, float) / np.linalg.norm(v)
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: turn by pi about any axis perpendicular to u
        perp = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(u, [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def infer_unit(height_units: float, *, where: str | None = None) -> tuple[str, float]:
    """The length unit that makes a skeleton ``height_units`` tall a human.

    Picks, from :data:`LENGTH_UNITS`, the unit whose implied height is
    closest (in ratio) to a nominal adult's :data:`NOMINAL_HEIGHT`; the
    candidate units differ by a factor 2.2 or more, so this is unambiguous
    for anyone between about 1.1 and 2.4 m.

    Returns:
      ``(unit name, metres per unit)``.

    Raises:
      ClipError: no unit gives a height in :data:`PLAUSIBLE_HEIGHT`.
    """
    if not (np.isfinite(height_units) and height_units > 0):
        raise ClipError(where, f"cannot infer the length unit: skeleton height is {height_units}")
    name, unit = min(
        LENGTH_UNITS.items(), key=lambda kv: abs(np.log(height_units * kv[1] / NOMINAL_HEIGHT))
    )
    h = height_units * unit
    lo, hi = PLAUSIBLE_HEIGHT
    if not lo <= h <= hi:
        raise ClipError(
            where,
            f"cannot infer the length unit: the skeleton is {height_units:.4g} units tall and "
            f"no unit in {sorted(LENGTH_UNITS)} makes that {lo}-{hi} m; pass unit= (m per unit)",
        )
    return name, unit


def leg_based_height(thigh: float, shin: float, ankle_height: float) -> float:
    """Standing height estimated from the leg: (thigh + shin + ankle height)
    times our character's ratio of height to standing hip height (1.84)."""
    return (thigh + shin + ankle_height) * HEIGHT_PER_LEG


def body_rotation_corrections(
    rest_vectors: Mapping[str, np.ndarray], frame: np.ndarray
) -> dict[str, np.ndarray]:
    """Per body, the constant ``(3, 3)`` ``B @ C`` that turns a source segment
    rotation into our body convention (``R_ours = R_src @ B @ C``).

    Args:
      rest_vectors: per limb body (keys of :data:`BODY_BONES`), its bone
        vector in the source segment's own frame in the source's rest pose.
        Bodies that are absent (pelvis, torso, head, hands) get ``C = I``
        (hands: the forearm's ``C``; trunk: the rest pose is upright).
      frame: ``(3, 3)`` columns = our forward, left and up axes written in
        the source segments' rest frame (the same for every segment).
    """
    B = np.asarray(frame, float)
    out: dict[str, np.ndarray] = {}
    for body in ("pelvis", "torso", "head"):
        out[body] = B.copy()
    for s in SIDES:
        for body in ("thigh", "shin", "foot", "upper_arm", "forearm"):
            key = f"{s}_{body}"
            d = rest_vectors.get(key)
            if d is None:
                out[key] = B.copy()
                continue
            u = BODY_BONES[key][0]
            d_anat = B.T @ np.asarray(d, float)
            if body == "foot":
                d_anat = d_anat - d_anat[2] * np.array([0.0, 0.0, 1.0])
            out[key] = B @ min_rotation(u, d_anat)
        out[f"{s}_hand"] = out[f"{s}_forearm"]
    return out


# ---------------------------------------------------------------------------
# The shared finishing steps
# ---------------------------------------------------------------------------


def facing_yaw(points: Mapping[str, np.ndarray], frames: int = 1) -> float | None:
    """Yaw (rad) of the character's forward direction over its first ``frames`` frames.

    Forward is ``left x up``, with left the sum of the horizontal
    left-minus-right hip vector and left-minus-right shoulder vector (each
    normalized, and averaged over the frames: the pelvis and the shoulders
    counter-rotate in a stride). ``None`` when neither pair is there.
    """
    left = np.zeros(3)
    for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder")):
        if a in points and b in points:
            v = np.asarray(points[a][:frames] - points[b][:frames], float)
            v[:, 2] = 0.0
            n = np.linalg.norm(v, axis=1, keepdims=True)
            ok = n[:, 0] > 1e-9
            if ok.any():
                left += (v[ok] / n[ok]).mean(axis=0)
    if np.linalg.norm(left) < 1e-9:
        return None
    fwd = np.cross(left, [0.0, 0.0, 1.0])
    return float(np.arctan2(fwd[1], fwd[0]))


#: Seconds at the start of a clip over which the facing direction is averaged.
FACING_WINDOW_S = 0.25


def floor_estimate(track_points: np.ndarray, names: Sequence[str]) -> float | None:
    """Height of the floor under the feet: the 5th percentile over frames of
    the lowest toe/heel point (``None`` when the track has neither)."""
    idx = [i for i, n in enumerate(names) if n.endswith(("_toe", "_heel"))]
    if not idx:
        return None
    return float(np.percentile(track_points[:, idx, 2].min(axis=1), 5))


def finish_track(
    points: Mapping[str, np.ndarray],
    *,
    fps: float,
    source: str,
    metric_scale: float,
    source_height: float,
    rotations: Mapping[str, np.ndarray] | None = None,
    target_height: float | None = None,
    resample_fps: float | None = None,
    yaw: float | None = None,
    yaw_note: str | None = None,
    ground: bool = False,
    meta: Mapping | None = None,
) -> KeypointTrack:
    """Turn, move and scale source points into a :class:`KeypointTrack`.

    Args:
      points: site -> ``(T, 3)`` positions in a Z-up source world, source units.
      fps: source frame rate.
      source: the file, for messages and ``track.source``.
      metric_scale: metres per source unit.
      source_height: the source's standing height in metres.
      rotations: site -> ``(T, 3, 3)`` segment rotations in the same Z-up
        source world, already in our body convention (see the module doc);
        used only when every site has one.
      target_height: our character's height (default ``HumanoidConfig().height``).
      resample_fps: resample to this frame rate (``None``: keep the source's).
      yaw: facing yaw of the source (rad) to turn to +x; by default
        :func:`facing_yaw` over the first :data:`FACING_WINDOW_S` seconds.
      yaw_note: how ``yaw`` was found, for ``meta`` (when it is given).
      ground: shift heights so that :func:`floor_estimate` is z = 0 (by
        default heights are kept and the estimate is only recorded).
      meta: extra provenance merged into ``track.meta``.

    The applied transform is ``p_track = s * Rz(-yaw) @ (p - o)`` with
    ``s = metric_scale * retarget_scale`` and ``o`` the first frame's root
    (z = 0); it is recorded in ``meta["world_transform"]``.
    """
    target_height = float(target_height or _CFG.height)
    names = tuple(n for n in SITE_NAMES if n in points)
    if "root" not in points:
        raise ClipError(source, "no root keypoint (pelvis centre) could be found or synthesized")
    P = np.stack([np.asarray(points[n], float) for n in names], axis=1)
    bad = ~np.isfinite(P)
    if bad.any():
        t, k = (int(x) for x in np.argwhere(bad)[0][:2])
        raise ClipError(source, f"frame {t} holds NaN or infinite values (keypoint {names[k]})")
    if not (np.isfinite(source_height) and source_height > 0):
        raise ClipError(source, f"cannot scale: source height is {source_height} m")
    auto_yaw = yaw is None
    if yaw is None:
        yaw = facing_yaw(points, max(1, int(round(FACING_WINDOW_S * fps))))
    yaw = 0.0 if yaw is None else float(yaw)
    Rz = rot_z(-yaw)
    origin = np.array([*P[0, names.index("root"), :2], 0.0])
    retarget_scale = target_height / source_height
    s = metric_scale * retarget_scale
    P = s * np.einsum("ab,tkb->tka", Rz, P - origin)
    floor = floor_estimate(P, names)
    shift = 0.0
    if ground and floor is not None:
        shift = -floor
        P[..., 2] += shift

    R = None
    if rotations is not None and all(n in rotations for n in names):
        R = np.stack([np.asarray(rotations[n], float) for n in names], axis=1)
        R = np.einsum("ab,tkbc->tkac", Rz, R)

    src_fps = float(fps)
    out_fps = src_fps
    if resample_fps is not None and abs(float(resample_fps) - src_fps) > 1e-9:
        if not (np.isfinite(resample_fps) and resample_fps > 0):
            raise ValueError(f"fps must be positive, got {resample_fps}")
        P, R = _resample(P, R, src_fps, float(resample_fps))
        out_fps = float(resample_fps)

    m = dict(meta or {})
    m.update(
        {
            "source_fps": src_fps,
            "source_frames": int(len(next(iter(points.values())))),
            "metric_scale": float(metric_scale),
            "source_height_m": float(source_height),
            "target_height_m": target_height,
            "retarget_scale": float(retarget_scale),
            "position_scale": float(s),
            "world_transform": {
                "yaw_rad": yaw,
                "yaw_from": (
                    f"hips/shoulders over the first {FACING_WINDOW_S} s"
                    if auto_yaw
                    else (yaw_note or "given")
                ),
                "origin_source_units": [float(v) for v in origin],
                "scale": float(s),
                "z_shift_m": shift,
                "formula": "p_track = scale * Rz(-yaw_rad) @ (p_source_zup - origin) + [0, 0, z_shift_m]",
            },
            "floor_estimate_m": None if floor is None else floor + shift,
            "missing_sites": [n for n in SITE_NAMES if n not in points],
        }
    )
    if R is not None:
        m["rotations"] = (
            "world rotation of the source segment holding each keypoint; identity = "
            "aligned with our body frame in the zero pose (x forward, y left, z up, arms down)"
        )
    return KeypointTrack(names=names, positions=P, fps=out_fps, rotations=R, source=source, meta=m)


def _resample(
    P: np.ndarray, R: np.ndarray | None, fps: float, new_fps: float
) -> tuple[np.ndarray, np.ndarray | None]:
    T = len(P)
    duration = (T - 1) / fps
    t_src = np.arange(T) / fps
    t_new = np.arange(int(np.floor(duration * new_fps + 1e-6)) + 1) / new_fps
    t_new = np.minimum(t_new, duration)
    flat = P.reshape(T, -1)
    Pn = np.stack([np.interp(t_new, t_src, flat[:, i]) for i in range(flat.shape[1])], axis=1)
    Pn = Pn.reshape(len(t_new), *P.shape[1:])
    if R is None or T < 2:
        return Pn, None if R is None else R[: len(t_new)]
    Rn = np.empty((len(t_new), R.shape[1], 3, 3))
    for k in range(R.shape[1]):
        Rn[:, k] = Slerp(t_src, Rotation.from_matrix(R[:, k]))(t_new).as_matrix()
    return Pn, Rn


# ---------------------------------------------------------------------------
# npz helpers
# ---------------------------------------------------------------------------


def _open_npz(path: str | os.PathLike) -> tuple[str, dict[str, np.ndarray]]:
    """All arrays of an ``.npz`` (read with ``allow_pickle=False``)."""
    p = require_file(path)
    with open(p, "rb") as f:
        magic = f.read(4)
    if magic != b"PK\x03\x04":
        raise ClipError(p, "not an .npz archive (expected a zip of .npy arrays)")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as e:
        raise ClipError(p, f"holds object arrays, which are refused (no pickle): {e}") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise ClipError(p, f"not a readable .npz archive ({e})") from None
    return p, arrays


def _need(p: str, arrays: Mapping[str, np.ndarray], name: str, what: str) -> np.ndarray:
    if name not in arrays:
        raise ClipError(p, f"missing array {name!r} ({what}); the file holds {sorted(arrays)}")
    return arrays[name]


def _numeric(p: str, a: np.ndarray, name: str, shape: str, ok: bool) -> np.ndarray:
    if not ok or not np.issubdtype(a.dtype, np.number):
        raise ClipError(p, f"array {name!r} must be {shape} numbers, got {a.dtype} {a.shape}")
    a = np.asarray(a, float)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(x) for x in np.argwhere(bad)[0])
        raise ClipError(p, f"array {name!r} holds NaN or infinite values (first at index {idx})")
    return a


def _names(p: str, a: np.ndarray, name: str, n: int | None = None) -> list[str]:
    if a.ndim != 1 or a.dtype.kind not in "US":
        raise ClipError(
            p, f"array {name!r} must be a 1-D array of strings, got {a.dtype} {a.shape}"
        )
    names = [str(x) for x in a]
    if n is not None and len(names) != n:
        raise ClipError(p, f"array {name!r} has {len(names)} names, the positions have {n}")
    return names


# ---------------------------------------------------------------------------
# Generated keypoints (ProtoMotions speed vault)
# ---------------------------------------------------------------------------

#: keypoint name in the file -> our site (the rest are not used as sites:
#: ``pelvis`` lies behind and above the hips, ``*_foot`` is a point 16 cm
#: ahead of the ankle at ankle height, ``*_aux`` are heading markers).
KEYPOINT_NPZ_MAP: dict[str, str] = {
    **{f"{s}_{part}": f"{s}_{part}" for s in SIDES for part in ("hip", "knee", "ankle")},
    **{f"{s}_{part}": f"{s}_{part}" for s in SIDES for part in ("shoulder", "elbow", "wrist")},
}
#: the file's segment that gives our pelvis its rotation
_NPZ_ROOT_SEGMENT = "pelvis"


def load_keypoint_npz(
    path: str | os.PathLike,
    *,
    fps: float | None = None,
    target_height: float | None = None,
    ground: bool = False,
) -> KeypointTrack:
    """Read a generated keypoint ``.npz`` (``speed_vault_0.7m_keypoints.npz``).

    The file holds ``keypoint_names`` (K), ``positions`` ``(T, K, 3)`` (m,
    Z-up), ``orientations`` ``(T, K, 3, 3)`` (world rotation of each
    keypoint's segment; identity is the SMPL rest pose: a T-pose facing -y,
    segment axes x left, -y forward, z up), ``fps``,
    ``left_foot_contacts``/``right_foot_contacts`` ``(T, 2)`` and the box
    ``obstacle_center_xyz``/``obstacle_size_xyz`` ``(3,)``.

    Sites: hips, knees, ankles, shoulders, elbows and wrists map by name;
    ``root`` is the midpoint of the hips; ``toe`` and ``heel`` are
    synthesized on the sole plane of each foot segment (toe below the
    file's ``*_foot`` point 16 cm ahead of the ankle, heel a third of that
    behind the ankle; the sole is the ankle height when the foot is flat on
    the ground, i.e. both contact flags set). The file has no spine, neck or
    head keypoints, so ``chest``, ``neck``, ``head`` and ``head_top`` are
    missing; the standing height is estimated from the legs
    (:func:`leg_based_height`).

    The facing turn is snapped to the box's axes when within 15 degrees, so
    the box stays axis-aligned: ``meta["obstacle"]`` holds the box in the
    track's frame (centre, size, yaw; scaled like the positions) and as in
    the file; ``meta["contacts"]`` the contact flags as lists.

    Raises:
      InputError: no such file.
      ClipError: an array is missing, has the wrong shape or dtype, or holds
        NaN; the message names the file and the array.
    """
    p, z = _open_npz(path)
    names = _names(p, _need(p, z, "keypoint_names", "K keypoint names"), "keypoint_names")
    K = len(names)
    pos_raw = _need(p, z, "positions", f"(frames, {K}, 3) world positions")
    pos = _numeric(
        p,
        pos_raw,
        "positions",
        f"(frames, {K}, 3)",
        pos_raw.ndim == 3 and pos_raw.shape[1:] == (K, 3),
    )
    T = len(pos)
    if T < 2:
        raise ClipError(p, f"array 'positions' holds {T} frames, a clip needs at least 2")
    ori_raw = _need(p, z, "orientations", f"({T}, {K}, 3, 3) world rotation matrices")
    ori = _numeric(p, ori_raw, "orientations", f"({T}, {K}, 3, 3)", ori_raw.shape == (T, K, 3, 3))
    fps_raw = _need(p, z, "fps", "frames per second")
    src_fps = float(_numeric(p, fps_raw, "fps", "a single positive", fps_raw.size == 1).reshape(()))
    if not src_fps > 0:
        raise ClipError(p, f"array 'fps' must be positive, got {src_fps}")
    det = np.linalg.det(ori)
    if np.abs(det - 1).max() > 1e-2:
        raise ClipError(p, "array 'orientations' holds matrices that are not rotations (det != 1)")

    need = [*KEYPOINT_NPZ_MAP, "pelvis", "left_foot", "right_foot"]
    missing = [n for n in need if n not in names]
    if missing:
        raise ClipError(p, f"keypoint_names lacks {missing}; the file names {names}")
    contacts = {}
    for s in SIDES:
        key = f"{s}_foot_contacts"
        c = _need(p, z, key, f"({T}, 2) foot contact flags")
        contacts[s] = _numeric(p, c, key, f"({T}, 2)", c.ndim == 2 and c.shape[0] == T)
    ctr_raw = _need(p, z, "obstacle_center_xyz", "box centre (3,)")
    size_raw = _need(p, z, "obstacle_size_xyz", "box size (3,)")
    ctr = _numeric(p, ctr_raw, "obstacle_center_xyz", "(3,)", ctr_raw.shape == (3,))
    size = _numeric(p, size_raw, "obstacle_size_xyz", "(3,)", size_raw.shape == (3,))

    idx = {n: i for i, n in enumerate(names)}
    pt = {n: pos[:, idx[n]] for n in names}
    R = {n: ori[:, idx[n]] for n in names}

    def local(seg: str, point: str) -> np.ndarray:
        """Mean offset of ``point`` in ``seg``'s frame (rigid for a child joint)."""
        return np.einsum("tba,tb->ta", R[seg], pt[point] - pt[seg]).mean(axis=0)

    # Our anatomical axes in the segments' rest frame: left from the hips,
    # up opposite to the (rest) thighs, forward = left x up.
    left = local("pelvis", "left_hip") - local("pelvis", "right_hip")
    up = -(local("left_hip", "left_knee") + local("right_hip", "right_knee"))
    frame = frame_from_left_up(left, up)

    points: dict[str, np.ndarray] = {site: pt[k] for k, site in KEYPOINT_NPZ_MAP.items()}
    points["root"] = 0.5 * (pt["left_hip"] + pt["right_hip"])
    seg_of_site = {site: k for k, site in KEYPOINT_NPZ_MAP.items()}
    seg_of_site["root"] = _NPZ_ROOT_SEGMENT
    sole_meta = {}
    for s in SIDES:
        ank, foot = f"{s}_ankle", f"{s}_foot"
        ahead = local(ank, foot)  # ankle -> foot point, in the ankle segment's frame
        flat = (contacts[s] > 0.5).all(axis=1)
        h = (
            float(np.median(pt[ank][flat, 2]))
            if flat.any()
            else float(np.percentile(pt[ank][:, 2], 2))
        )
        down = -h * frame[:, 2]
        for site, off in ((f"{s}_toe", ahead + down), (f"{s}_heel", -ahead / 3.0 + down)):
            points[site] = pt[ank] + np.einsum("tab,b->ta", R[ank], off)
            seg_of_site[site] = ank
        sole_meta[s] = {"ankle_height_m": h, "flat_frames": int(flat.sum())}

    rest = {
        f"{s}_{body}": local(f"{s}_{a}", f"{s}_{b}")
        for s in SIDES
        for body, a, b in (
            ("thigh", "hip", "knee"),
            ("shin", "knee", "ankle"),
            ("upper_arm", "shoulder", "elbow"),
            ("forearm", "elbow", "wrist"),
        )
    }
    for s in SIDES:
        rest[f"{s}_foot"] = local(f"{s}_ankle", f"{s}_foot")
    corr = body_rotation_corrections(rest, frame)
    rotations = {site: R[seg_of_site[site]] @ corr[BODY_OF_SITE[site]] for site in points}

    thigh = np.mean([np.linalg.norm(rest[f"{s}_thigh"]) for s in SIDES])
    shin = np.mean([np.linalg.norm(rest[f"{s}_shin"]) for s in SIDES])
    ankle_h = float(np.mean([sole_meta[s]["ankle_height_m"] for s in SIDES]))
    height = leg_based_height(thigh, shin, ankle_h)

    # Facing: the start of the clip, snapped to the box's axes when close.
    yaw = facing_yaw(points, max(1, int(round(FACING_WINDOW_S * src_fps))))
    yaw = 0.0 if yaw is None else yaw
    raw_yaw = yaw
    snapped = round(yaw / (np.pi / 2)) * (np.pi / 2)
    snap = abs(yaw - snapped) < np.deg2rad(15)
    if snap:
        yaw = float(snapped)

    track = finish_track(
        points,
        fps=src_fps,
        source=p,
        metric_scale=1.0,
        source_height=height,
        rotations=rotations,
        target_height=target_height,
        resample_fps=fps,
        yaw=yaw,
        yaw_note=(
            f"hips/shoulders over the first {FACING_WINDOW_S} s ({np.rad2deg(raw_yaw):.1f} deg)"
            + (", snapped to the box's axes" if snap else "")
        ),
        ground=ground,
        meta={
            "format": "keypoint_npz",
            "generated": "motion-model output (text prompt), not motion capture",
            "unit": "metre",
            "height_method": "legs: (thigh + shin + flat-foot ankle height) x 1.84",
            "keypoint_map": dict(KEYPOINT_NPZ_MAP),
            "synthesized": {
                "root": "midpoint of left_hip and right_hip",
                "toe": "on the sole plane of the ankle segment, below the file's *_foot point",
                "heel": "on the sole plane, a third of the ankle->foot distance behind the ankle",
            },
            "unused_keypoints": [n for n in names if n not in KEYPOINT_NPZ_MAP],
            "sole": sole_meta,
            "facing_snapped_to_obstacle_axes": bool(snap),
        },
    )
    s_all = track.meta["position_scale"]
    Rz = rot_z(-yaw)
    origin = np.asarray(track.meta["world_transform"]["origin_source_units"])
    box_c = s_all * Rz @ (ctr - origin)
    quarter = int(round(yaw / (np.pi / 2))) % 2
    box_size = s_all * (size[[1, 0, 2]] if (snap and quarter) else size)
    track.meta["obstacle"] = {
        "center_xyz": [float(v) for v in box_c],
        "size_xyz": [float(v) for v in box_size],
        "yaw_rad": 0.0 if snap else float(-yaw),
        "source_center_xyz": [float(v) for v in ctr],
        "source_size_xyz": [float(v) for v in size],
        "note": "box in the track frame (scaled like the positions); size is full extents",
    }
    track.meta["contacts"] = {f"{s}_foot": contacts[s].astype(int).tolist() for s in SIDES}
    track.meta["contacts_note"] = (
        "per frame, the file's two flags per foot (column 0 lifts before column 1 at "
        "toe-off: likely heel, toe)"
    )
    if fps is not None and abs(fps - src_fps) > 1e-9:
        track.meta["contacts_note"] += f"; at the source rate {src_fps} fps, not resampled"
    return track


def frame_from_left_up(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``(3, 3)`` columns forward, left, up (orthonormal, right-handed)."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    left = np.asarray(left, float) - np.dot(left, up) * up
    left /= np.linalg.norm(left)
    fwd = np.cross(left, up)
    return np.stack([fwd, left, up], axis=1)


# ---------------------------------------------------------------------------
# LAAS Parkour joint positions
# ---------------------------------------------------------------------------

LAAS_MAP: dict[str, str] = {
    "l_hip": "left_hip",
    "l_knee": "left_knee",
    "l_ankle": "left_ankle",
    "l_toes": "left_toe",
    "r_hip": "right_hip",
    "r_knee": "right_knee",
    "r_ankle": "right_ankle",
    "r_toes": "right_toe",
    "l_shoulder": "left_shoulder",
    "l_elbow": "left_elbow",
    "l_wrist": "left_wrist",
    "r_shoulder": "right_shoulder",
    "r_elbow": "right_elbow",
    "r_wrist": "right_wrist",
}
LAAS_FPS = 25.0


def laas_clip_names(path: str | os.PathLike) -> list[str]:
    """Names of the clips in a LAAS joint-position ``.npz``."""
    p, z = _open_npz(path)
    return sorted(k for k in z if k != "joint_names")


def load_laas_npz(
    path: str | os.PathLike,
    clip: str | None = None,
    *,
    fps: float | None = None,
    target_height: float | None = None,
    ground: bool = False,
) -> KeypointTrack:
    """Read one clip of the LAAS Parkour joint positions (``parkour_vaults_joint_positions.npz``).

    The file holds ``joint_names`` (16) and one ``(T, 16, 3)`` array per clip
    (m, Z-up); ``clips.json`` beside it gives each clip's fps (25) and shape.
    ``clip`` is a clip's full name (``"sv01_PKFC"``) or a prefix that names
    one clip only (``"sv01"``); it may be omitted when the file has one clip.

    Positions only: ``rotations`` is None. Sites: hips, knees, ankles, toes
    (``*_toes``), shoulders, elbows, wrists; ``root`` is the midpoint of the
    hips. There are no spine, neck, head or heel points (``*_fingers`` is not
    used), so those sites are missing. The standing height is estimated from
    the legs (median bone lengths, and the ankle's 2nd-percentile height as
    the flat-foot ankle height). Frames whose bone lengths are more than 25 %
    off their median are listed in ``meta["suspect_frames"]``.

    Raises:
      InputError: no such file.
      ClipError: unknown clip (the message lists the available ones), missing
        arrays, wrong shapes, NaN, or a ``clips.json`` that disagrees.
    """
    p, z = _open_npz(path)
    names = _names(p, _need(p, z, "joint_names", "the 16 joint names"), "joint_names")
    clips = sorted(k for k in z if k != "joint_names")
    if not clips:
        raise ClipError(p, "the file holds no clip arrays besides 'joint_names'")
    if clip is None:
        if len(clips) > 1:
            raise ClipError(p, f"the file holds {len(clips)} clips; choose one of {clips}")
        key = clips[0]
    elif clip in clips:
        key = clip
    else:
        hits = [c for c in clips if c.startswith(clip)]
        if len(hits) != 1:
            what = "is ambiguous" if hits else "is not in the file"
            raise ClipError(p, f"clip {clip!r} {what}; available clips: {hits or clips}")
        key = hits[0]
    raw = z[key]
    J = len(names)
    P = _numeric(p, raw, key, f"(frames, {J}, 3)", raw.ndim == 3 and raw.shape[1:] == (J, 3))
    if len(P) < 2:
        raise ClipError(p, f"clip {key!r} holds {len(P)} frames, a clip needs at least 2")
    missing = [n for n in LAAS_MAP if n not in names]
    if missing:
        raise ClipError(p, f"joint_names lacks {missing}; the file names {names}")

    src_fps = LAAS_FPS
    info_path = os.path.join(os.path.dirname(p), "clips.json")
    info_used = False
    if os.path.isfile(info_path):
        try:
            with open(info_path, encoding="utf-8") as f:
                info = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            raise ClipError(info_path, f"not valid JSON ({e})") from None
        entry = info.get(key) if isinstance(info, dict) else None
        if entry is not None:
            try:
                src_fps = float(entry["fps"])
                shape = tuple(int(v) for v in entry.get("shape", P.shape))
            except (KeyError, TypeError, ValueError):
                raise ClipError(info_path, f"entry {key!r} needs a numeric 'fps'") from None
            if not (np.isfinite(src_fps) and src_fps > 0):
                raise ClipError(info_path, f"entry {key!r} has fps {src_fps}, expected > 0")
            if shape != P.shape:
                raise ClipError(
                    info_path,
                    f"entry {key!r} says shape {list(shape)}, the array is {list(P.shape)}",
                )
            info_used = True

    idx = {n: i for i, n in enumerate(names)}
    points = {site: P[:, idx[k]] for k, site in LAAS_MAP.items()}
    points["root"] = 0.5 * (points["left_hip"] + points["right_hip"])

    bones = {
        f"{s}_{b}": np.linalg.norm(points[f"{s}_{c}"] - points[f"{s}_{a}"], axis=1)
        for s in SIDES
        for b, a, c in (
            ("thigh", "hip", "knee"),
            ("shin", "knee", "ankle"),
            ("foot", "ankle", "toe"),
            ("upper_arm", "shoulder", "elbow"),
            ("forearm", "elbow", "wrist"),
        )
    }
    med = {k: float(np.median(v)) for k, v in bones.items()}
    off = np.stack([np.abs(v / med[k] - 1) for k, v in bones.items()], axis=1)
    suspect = [int(t) for t in np.flatnonzero((off > 0.25).any(axis=1))]
    thigh = np.mean([med[f"{s}_thigh"] for s in SIDES])
    shin = np.mean([med[f"{s}_shin"] for s in SIDES])
    ankle_h = float(np.mean([np.percentile(points[f"{s}_ankle"][:, 2], 2) for s in SIDES]))
    height = leg_based_height(thigh, shin, ankle_h)

    return finish_track(
        points,
        fps=src_fps,
        source=f"{p}:{key}",
        metric_scale=1.0,
        source_height=height,
        target_height=target_height,
        resample_fps=fps,
        ground=ground,
        meta={
            "format": "laas_npz",
            "clip": key,
            "fps_from": "clips.json" if info_used else f"default {LAAS_FPS}",
            "unit": "metre",
            "height_method": "legs: (median thigh + shin + 2nd-percentile ankle height) x 1.84",
            "joint_map": dict(LAAS_MAP),
            "synthesized": {"root": "midpoint of left_hip and right_hip"},
            "unused_joints": [n for n in names if n not in LAAS_MAP],
            "bone_lengths_m": med,
            "suspect_frames": suspect,
        },
    )
