"""BVH motion files: a parser for any skeleton, forward kinematics, and a
reader that turns a clip into a :class:`~terrain_runner.motion.keypoints.KeypointTrack`.

Two levels:

* :func:`read_bvh` parses a file into a :class:`BvhClip` (the skeleton, its
  channels and the raw frame values) and :meth:`BvhClip.forward_kinematics`
  gives world positions and rotations of every joint and end site, in the
  file's own units and axes (vectorized over frames).
* :func:`load_bvh_track` maps the skeleton onto our site names (a built-in
  joint map is detected from the joint names, or pass ``joint_map``), turns it
  Y-up -> Z-up facing +x, infers the length unit and scales the source to our
  1.70 m character.

BVH conventions used (those of the format's authors, Biovision, and of
MotionBuilder/Blender):

* A joint's ``OFFSET`` is its position in its parent's frame. Its rotation
  channels, in the order listed, compose as ``R = R1 @ R2 @ R3`` (so
  ``Zrotation Xrotation Yrotation`` is ``Rz @ Rx @ Ry``, intrinsic) and rotate
  the joint's children: ``p_child = p_joint + R_world(joint) @ offset_child``.
  Angles are in degrees.
* Position channels give the joint's translation in its parent frame; they
  replace the ``OFFSET`` on the axes they cover (the root's offset is
  normally zero anyway).
* ``End Site`` blocks become nodes named ``<parent>_End`` (with a numeric
  suffix if that name is taken). They have no channels.
* The file states no length unit and is Y-up by convention.

Errors that bad input can cause are :class:`~terrain_runner.errors.ClipError`
(or :class:`~terrain_runner.errors.InputError` for a missing file) naming the
file and, where it is known, the line.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import ClipError, require_file
from terrain_runner.motion import keypoint_files as kf
from terrain_runner.motion.keypoints import SITE_NAMES, KeypointTrack

__all__ = [
    "BvhClip",
    "JOINT_MAPS",
    "JOINT_MAP_SKELETONS",
    "detect_joint_map",
    "load_bvh_track",
    "read_bvh",
]

_AXES = {"x": 0, "y": 1, "z": 2}
_CHANNEL_RE = re.compile(r"^([xyz])(position|rotation)$", re.IGNORECASE)
_TOKEN_RE = re.compile(r"\{|\}|[^\s{}]+")


# ---------------------------------------------------------------------------
# The parsed clip
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file: skeleton, channels and frames, in the file's units and axes.

    Nodes are the joints and end sites, in the file's depth-first order (a
    parent always comes before its children).

    Attributes:
      names: ``J`` node names; end sites are named ``<parent>_End``.
      parents: ``(J,)`` parent index of each node, ``-1`` for a root.
      offsets: ``(J, 3)`` ``OFFSET`` of each node in its parent's frame (source units).
      channels: per node, its channel names as ``Xposition``..``Zrotation``,
        in file order (empty for end sites).
      end_site: ``(J,)`` True for end sites.
      frames: ``(T, C)`` raw channel values, one row per frame, columns in
        file order (positions in source units, rotations in degrees).
      frame_time: seconds per frame, as written in the file.
      source: the file it came from.
      lines: ``(J,)`` 1-based line of each node's declaration, for messages.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site: np.ndarray
    frames: np.ndarray
    frame_time: float
    source: str = ""
    lines: tuple[int, ...] = field(default=(), repr=False)

    # -- basic properties ---------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.frames.shape[1])

    @property
    def fps(self) -> float:
        """Frames per second; ``1 / frame_time`` rounded to an integer rate when
        the file's frame time is a rounded decimal of one (0.008333 -> 120)."""
        f = 1.0 / self.frame_time
        r = round(f)
        return float(r) if r > 0 and abs(f - r) <= 1e-4 * f else f

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the joints (end sites excluded)."""
        return tuple(n for n, e in zip(self.names, self.end_site, strict=True) if not e)

    def index(self, name: str) -> int:
        """Index of a node by name (a ``KeyError`` names the skeleton's nodes)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in {self.source or 'this skeleton'}") from None

    def channel_columns(self) -> list[np.ndarray]:
        """Per node, the ``frames`` columns that hold its channels."""
        out, col = [], 0
        for ch in self.channels:
            out.append(np.arange(col, col + len(ch)))
            col += len(ch)
        return out

    def children(self, i: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == i)]

    # -- kinematics -----------------------------------------------------------
    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local translations ``(T, J, 3)`` (source units) and
        rotations ``(T, J, 3, 3)`` of every node in its parent's frame."""
        T, J = self.n_frames, len(self.names)
        trans = np.broadcast_to(self.offsets, (T, J, 3)).copy()
        rots = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
        for j, (chans, cols) in enumerate(zip(self.channels, self.channel_columns(), strict=True)):
            R = None
            for name, c in zip(chans, cols, strict=True):
                axis, kind = _AXES[name[0].lower()], name[1:].lower()
                v = self.frames[:, c]
                if kind == "position":
                    trans[:, j, axis] = v
                else:
                    r = _axis_rotation(axis, np.deg2rad(v))
                    R = r if R is None else R @ r
            if R is not None:
                rots[:, j] = R
        return trans, rots

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions ``(T, J, 3)`` (source units) and world rotations
        ``(T, J, 3, 3)`` of every node, in the file's axes (Y-up)."""
        trans, rots = self.local_transforms()
        pos = np.empty_like(trans)
        rot = np.empty_like(rots)
        for j, p in enumerate(self.parents):
            if p < 0:
                pos[:, j] = trans[:, j]
                rot[:, j] = rots[:, j]
            else:
                pos[:, j] = pos[:, p] + np.einsum("tab,tb->ta", rot[:, p], trans[:, j])
                rot[:, j] = rot[:, p] @ rots[:, j]
        return pos, rot

    def world_positions(self) -> np.ndarray:
        """``(T, J, 3)`` world positions of every joint and end site (source units, Y-up)."""
        return self.forward_kinematics()[0]

    def world_rotations(self) -> np.ndarray:
        """``(T, J, 3, 3)`` world rotation of every node (end sites: their parent's)."""
        return self.forward_kinematics()[1]

    def rest_positions(self) -> np.ndarray:
        """``(J, 3)`` positions in the rest pose (all rotations zero, offsets only)."""
        pos = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations by ``angle`` (rad, ``(T,)``) about coordinate axis ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((len(angle), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i] = c
    R[:, j, j] = c
    R[:, i, j] = -s
    R[:, j, i] = s
    return R


# ---------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------


class _Tokens:
    """Tokens of the HIERARCHY section with their 1-based line numbers."""

    def __init__(self, path: str, lines: Sequence[str]):
        self.path = path
        self.toks: list[tuple[str, int]] = []
        for n, line in enumerate(lines, start=1):
            self.toks.extend((t, n) for t in _TOKEN_RE.findall(line))
        self.i = 0
        self.last_line = len(lines)

    def peek(self) -> tuple[str, int] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def next(self, what: str, inside: str | None = None) -> tuple[str, int]:
        if self.i >= len(self.toks):
            where = f" inside {inside}" if inside else ""
            raise ClipError(
                self.path,
                f"file ends{where} while expecting {what} (truncated?)",
                line=self.last_line,
            )
        t = self.toks[self.i]
        self.i += 1
        return t

    def rest_of_line(self, line: int) -> list[str]:
        out = []
        while self.i < len(self.toks) and self.toks[self.i][1] == line:
            if self.toks[self.i][0] in "{}":
                break
            out.append(self.toks[self.i][0])
            self.i += 1
        return out


def read_bvh(path: str | os.PathLike) -> BvhClip:
    """Parse a BVH file (any skeleton, any channel order).

    Raises:
      InputError: the file does not exist.
      ClipError: the file is malformed: a truncated HIERARCHY or MOTION
        section, an unknown keyword or channel, a frame whose value count is
        not the channel count, a value that is not a finite number. The
        message names the file and the line, and says what was expected.
    """
    p = require_file(path)
    try:
        with open(p, encoding="utf-8-sig", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise ClipError(p, f"cannot read the file ({e.strerror or e})") from None

    # HIERARCHY is tokenized up to the MOTION line (frames are read line by line).
    motion_at = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    head = lines if motion_at is None else lines[: motion_at + 1]
    toks = _Tokens(p, head)
    sk = _Skeleton()
    t, n = toks.next("HIERARCHY")
    if t.upper() != "HIERARCHY":
        raise ClipError(p, f"expected 'HIERARCHY' at the start of a BVH file, found {t!r}", line=n)
    while True:
        t, n = toks.next("ROOT or MOTION")
        if t.upper() == "ROOT":
            _parse_joint(toks, sk, parent=-1, line=n)
        elif t.upper() == "MOTION":
            if not sk.names:
                raise ClipError(p, "the HIERARCHY declares no ROOT joint", line=n)
            break
        else:
            raise ClipError(p, f"expected ROOT or MOTION, found {t!r}", line=n)
    if motion_at is None:  # pragma: no cover - the loop above raises first
        raise ClipError(p, "no MOTION section", line=len(lines))

    frames, frame_time = _parse_motion(p, lines, motion_at + 1, sum(len(c) for c in sk.channels))
    return BvhClip(
        names=tuple(sk.names),
        parents=np.asarray(sk.parents, int),
        offsets=np.asarray(sk.offsets, float).reshape(-1, 3),
        channels=tuple(tuple(c) for c in sk.channels),
        end_site=np.asarray(sk.end_site, bool),
        frames=frames,
        frame_time=frame_time,
        source=p,
        lines=tuple(sk.lines),
    )


class _Skeleton:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[list[str]] = []
        self.end_site: list[bool] = []
        self.lines: list[int] = []

    def add(self, name: str, parent: int, line: int, end: bool) -> int:
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append([])
        self.channels.append([])
        self.end_site.append(end)
        self.lines.append(line)
        return len(self.names) - 1


def _parse_offset(toks: _Tokens, sk: _Skeleton, j: int, line: int, what: str) -> None:
    p = toks.path
    if sk.offsets[j]:
        raise ClipError(p, f"{what} has a second OFFSET", line=line)
    vals = []
    for _ in range(3):
        t, n = toks.next("3 numbers after OFFSET", inside=what)
        try:
            v = float(t)
        except ValueError:
            raise ClipError(p, f"OFFSET of {what} needs 3 numbers, found {t!r}", line=n) from None
        if not np.isfinite(v):
            raise ClipError(p, f"OFFSET of {what} holds {t!r}, expected a finite number", line=n)
        vals.append(v)
    sk.offsets[j] = vals


def _parse_joint(toks: _Tokens, sk: _Skeleton, parent: int, line: int) -> None:
    p = toks.path
    kw = "ROOT" if parent < 0 else "JOINT"
    name = " ".join(toks.rest_of_line(line))
    if not name:
        raise ClipError(p, f"expected a joint name after {kw}", line=line)
    if name in sk.names:
        first = sk.lines[sk.names.index(name)]
        raise ClipError(p, f"joint name {name!r} is used twice (first on line {first})", line=line)
    j = sk.add(name, parent, line, end=False)
    what = f"joint {name!r} (line {line})"
    t, n = toks.next("'{'", inside=what)
    if t != "{":
        raise ClipError(p, f"expected '{{' after {kw} {name}, found {t!r}", line=n)
    while True:
        t, n = toks.next("OFFSET, CHANNELS, JOINT, End Site or '}'", inside=what)
        key = t.upper()
        if key == "OFFSET":
            _parse_offset(toks, sk, j, n, what)
        elif key == "CHANNELS":
            if sk.channels[j]:
                raise ClipError(p, f"{what} has a second CHANNELS line", line=n)
            tc, nc = toks.next("a channel count after CHANNELS", inside=what)
            try:
                count = int(tc)
            except ValueError:
                raise ClipError(
                    p, f"CHANNELS of {what} needs a channel count, found {tc!r}", line=nc
                ) from None
            if not 0 <= count <= 6:
                raise ClipError(p, f"CHANNELS of {what} declares {count}, expected 0 to 6", line=nc)
            chans: list[str] = []
            for k in range(count):
                tn, nn = toks.next(f"channel {k + 1} of {count}", inside=what)
                m = _CHANNEL_RE.match(tn)
                if m is None:
                    raise ClipError(
                        p,
                        f"{what}: unknown channel {tn!r} (channel {k + 1} of {count}); expected "
                        "Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation",
                        line=nn,
                    )
                c = m.group(1).upper() + m.group(2).lower()
                if c in chans:
                    raise ClipError(p, f"{what}: channel {c} is listed twice", line=nn)
                chans.append(c)
            sk.channels[j] = chans
            if count == 0:
                sk.channels[j] = []
        elif key == "JOINT":
            _require_offset(p, sk, j, what, n)
            _parse_joint(toks, sk, parent=j, line=n)
        elif key == "END":
            ts, ns = toks.next("'Site' after End", inside=what)
            if ts.upper() != "SITE":
                raise ClipError(p, f"expected 'End Site', found 'End {ts}'", line=ns)
            _require_offset(p, sk, j, what, n)
            base = f"{name}_End"
            ename, k = base, 2
            while ename in sk.names:
                ename, k = f"{base}{k}", k + 1
            e = sk.add(ename, j, n, end=True)
            ewhat = f"the End Site of {name!r} (line {n})"
            tb, nb = toks.next("'{'", inside=ewhat)
            if tb != "{":
                raise ClipError(p, f"expected '{{' after End Site, found {tb!r}", line=nb)
            while True:
                te, ne = toks.next("OFFSET or '}'", inside=ewhat)
                if te.upper() == "OFFSET":
                    _parse_offset(toks, sk, e, ne, ewhat)
                elif te == "}":
                    _require_offset(p, sk, e, ewhat, ne)
                    break
                else:
                    raise ClipError(p, f"expected OFFSET or '}}' in {ewhat}, found {te!r}", line=ne)
        elif t == "}":
            _require_offset(p, sk, j, what, n)
            return
        else:
            raise ClipError(
                p,
                f"expected OFFSET, CHANNELS, JOINT, End Site or '}}' in {what}, found {t!r}",
                line=n,
            )


def _require_offset(path: str, sk: _Skeleton, j: int, what: str, line: int) -> None:
    if not sk.offsets[j]:
        raise ClipError(path, f"{what} has no OFFSET", line=line)


def _parse_motion(
    p: str, lines: Sequence[str], start: int, n_channels: int
) -> tuple[np.ndarray, float]:
    """Read ``Frames:``, ``Frame Time:`` and the frame lines after the MOTION line."""
    i = start

    def next_line(what: str) -> tuple[str, int]:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise ClipError(p, f"file ends while expecting {what} (truncated?)", line=len(lines))
        i += 1
        return lines[i - 1], i

    text, n = next_line("'Frames: N' after MOTION")
    m = re.match(r"^\s*Frames\s*:\s*(\S+)\s*$", text, re.IGNORECASE)
    if m is None:
        raise ClipError(p, f"expected 'Frames: N' after MOTION, found {text.strip()!r}", line=n)
    try:
        n_frames = int(m.group(1))
    except ValueError:
        raise ClipError(
            p, f"'Frames:' needs a whole number, found {m.group(1)!r}", line=n
        ) from None
    if n_frames < 1:
        raise ClipError(p, f"'Frames: {n_frames}': a clip needs at least 1 frame", line=n)
    frames_line = n
    text, n = next_line("'Frame Time: seconds'")
    m = re.match(r"^\s*Frame\s*Time\s*:\s*(\S+)\s*$", text, re.IGNORECASE)
    if m is None:
        raise ClipError(p, f"expected 'Frame Time: seconds', found {text.strip()!r}", line=n)
    try:
        frame_time = float(m.group(1))
    except ValueError:
        raise ClipError(p, f"'Frame Time:' needs a number, found {m.group(1)!r}", line=n) from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise ClipError(p, f"'Frame Time: {m.group(1)}' must be a positive number", line=n)

    rows: list[list[str]] = []
    row_lines: list[int] = []
    last = len(lines)
    for k in range(i, len(lines)):
        s = lines[k].split()
        if not s:
            continue
        if len(rows) == n_frames:
            raise ClipError(
                p,
                f"more frame lines than the {n_frames} declared by 'Frames:' on line {frames_line}",
                line=k + 1,
            )
        if len(s) != n_channels:
            hint = (
                " (truncated?)"
                if k == last - 1 or not any(x.strip() for x in lines[k + 1 :])
                else ""
            )
            raise ClipError(
                p,
                f"frame {len(rows)} has {len(s)} values, expected {n_channels} "
                f"(the channels that the HIERARCHY declares){hint}",
                line=k + 1,
            )
        rows.append(s)
        row_lines.append(k + 1)
    if len(rows) < n_frames:
        raise ClipError(
            p,
            f"'Frames: {n_frames}' but the file ends after {len(rows)} frame lines "
            f"(line {last}): truncated?",
            line=frames_line,
        )
    try:
        frames = np.array(rows, dtype=float).reshape(n_frames, n_channels)
    except ValueError:
        for k, (row, ln) in enumerate(zip(rows, row_lines, strict=True)):
            for c, v in enumerate(row):
                try:
                    float(v)
                except ValueError:
                    raise ClipError(
                        p,
                        f"frame {k} value {c + 1} of {n_channels} ({v!r}) is not a number",
                        line=ln,
                    ) from None
        raise  # pragma: no cover - some value above fails to parse
    bad = ~np.isfinite(frames)
    if bad.any():
        k, c = (int(x) for x in np.argwhere(bad)[0])
        raise ClipError(
            p,
            f"frame {k} value {c + 1} of {n_channels} is {rows[k][c]!r}, expected a finite number",
            line=row_lines[k],
        )
    return frames, frame_time


# ---------------------------------------------------------------------------
# Joint maps: our site -> source joint (or end site) name, or a tuple of names
# whose mean is the site. "heel" is synthesized when a map has none.
# ---------------------------------------------------------------------------


def _sided(left: dict[str, str], right: dict[str, str]) -> dict[str, str]:
    out = {f"left_{k}": v for k, v in left.items()}
    out.update({f"right_{k}": v for k, v in right.items()})
    return out


def _motionbuilder_limbs(prefix: str) -> dict[str, str]:
    return {
        "hip": f"{prefix}UpLeg",
        "knee": f"{prefix}Leg",
        "ankle": f"{prefix}Foot",
        "toe": f"{prefix}ToeBase",
        "shoulder": f"{prefix}Arm",
        "elbow": f"{prefix}ForeArm",
        "wrist": f"{prefix}Hand",
    }


def _cmu_asf_limbs(prefix: str) -> dict[str, str]:
    return {
        "hip": f"{prefix}Hip",
        "knee": f"{prefix}Knee",
        "ankle": f"{prefix}Ankle",
        "toe": f"{prefix}Toe",
        "shoulder": f"{prefix}Shoulder",
        "elbow": f"{prefix}Elbow",
        "wrist": f"{prefix}Wrist",
    }


#: Built-in joint maps, tried in this order (the most specific first).
#:
#: Choices, checked against our character's site heights at 1.70 m:
#: ``toe`` is the toe joint (ball of the foot), which the foot segment carries
#: rigidly like our box foot carries its toe site; it is 0.14-0.15 m ahead of
#: the ankle in these skeletons, where our toe site (the box's front edge)
#: is, and the foot pivots about it at push-off. The toe *tips* (end sites)
#: ride on the toe segment, which bends through the floor in the CMU clips.
#: ``chest`` is the joint at our chest site's height (~0.25 m above the hips):
#: SFU ``Spine1``, CMU ``Chest`` (upperback). ``neck`` is the base of the
#: neck at shoulder height; ``head`` the skull joint; ``head_top`` its end site.
JOINT_MAPS: dict[str, dict[str, str | tuple[str, ...]]] = {
    # CMU, ASF-named conversion (these files): Hips, LHipJoint, LeftHip,
    # LeftKnee, LeftAnkle, LeftToe, lowerback, Chest, Chest2, lowerneck, Neck,
    # Head, LeftCollar, LeftShoulder, LeftElbow, LeftWrist, lhand, ...
    "cmu": {
        "root": ("LeftHip", "RightHip"),
        "chest": "Chest",
        "neck": "Neck",
        "head": "Head",
        "head_top": "Head_End",
        **_sided(_cmu_asf_limbs("Left"), _cmu_asf_limbs("Right")),
    },
    # CMU, the MotionBuilder-named conversion: Hips, LHipJoint, LeftUpLeg,
    # LeftLeg, LeftFoot, LeftToeBase, LowerBack, Spine, Spine1, Neck, Neck1,
    # Head, LeftShoulder (clavicle), LeftArm, LeftForeArm, LeftHand, ...
    "cmu_mb": {
        "root": ("LeftUpLeg", "RightUpLeg"),
        "chest": "Spine",
        "neck": "Neck1",
        "head": "Head",
        "head_top": "Head_End",
        **_sided(_motionbuilder_limbs("Left"), _motionbuilder_limbs("Right")),
    },
    # SFU: the 25-joint MotionBuilder skeleton: Hips, LeftUpLeg, LeftLeg,
    # LeftFoot, LeftToeBase, Spine, Spine1, Neck, Head, LeftShoulder, LeftArm,
    # LeftForeArm, LeftHand, LeftHandThumb, L_Wrist_End, ...
    "sfu": {
        "root": ("LeftUpLeg", "RightUpLeg"),
        "chest": "Spine1",
        "neck": "Neck",
        "head": "Head",
        "head_top": "Head_End",
        **_sided(_motionbuilder_limbs("Left"), _motionbuilder_limbs("Right")),
    },
}
#: Joints a built-in map also needs, to tell apart skeletons that share names.
_MAP_SIGNATURES: dict[str, tuple[str, ...]] = {
    "cmu": ("LHipJoint", "lowerneck"),
    "cmu_mb": ("LHipJoint", "Neck1"),
    "sfu": (),
}
#: Words for each built-in map's skeleton, for messages.
JOINT_MAP_SKELETONS: dict[str, str] = {
    "cmu": "CMU 31-joint ASF conversion (LeftHip, LeftKnee, ..., lowerback, Chest2, ...)",
    "cmu_mb": "CMU 31-joint ASF conversion, MotionBuilder names (LHipJoint, LeftUpLeg, ...)",
    "sfu": "SFU 25-joint MotionBuilder skeleton (Hips, LeftUpLeg, LeftLeg, ...)",
}
#: Sites any joint map must provide (facing, scale and the legs need them).
REQUIRED_SITES = tuple(f"{s}_{p}" for s in ("left", "right") for p in ("hip", "knee", "ankle"))

# BVH (Y-up) -> our Z-up: (x, y, z) -> (x, -z, y); the facing turn comes later.
_YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _lookup(names: Sequence[str]) -> dict[str, str]:
    """Name -> node name, also under the name without a ``namespace:`` prefix."""
    out = {n: n for n in names}
    stripped: dict[str, list[str]] = {}
    for n in names:
        if ":" in n:
            stripped.setdefault(n.rsplit(":", 1)[1], []).append(n)
    for k, v in stripped.items():
        if k not in out and len(v) == 1:
            out[k] = v[0]
    return out


def _spec_names(spec: str | Sequence[str]) -> tuple[str, ...]:
    return (spec,) if isinstance(spec, str) else tuple(spec)


def _first_missing(
    jmap: Mapping[str, str | Sequence[str]], lookup: Mapping[str, str]
) -> tuple[str, str] | None:
    for site, spec in jmap.items():
        for n in _spec_names(spec):
            if n not in lookup:
                return site, n
    return None


def detect_joint_map(
    names: Sequence[str], *, source: str | None = None
) -> tuple[str, dict[str, str | tuple[str, ...]]]:
    """The first built-in map of :data:`JOINT_MAPS` whose joints all exist.

    Raises:
      ClipError: none fits; one short line: a few of the skeleton's joints and
        how many more, the closest built-in map and a joint it lacks, and what
        to do (rename the joints, or map them from Python with ``joint_map``).
    """
    lookup = _lookup(names)
    closest = None  # (missing count, key, first missing joint)
    for key, jmap in JOINT_MAPS.items():
        need = [*_MAP_SIGNATURES[key], *(n for spec in jmap.values() for n in _spec_names(spec))]
        missing = [n for n in dict.fromkeys(need) if n not in lookup]
        if not missing:
            return key, dict(jmap)
        if closest is None or len(missing) < closest[0]:
            closest = (len(missing), key, missing[0])
    shown = ", ".join(names[:SHOWN_JOINTS])
    more = f", ... and {len(names) - SHOWN_JOINTS} more" if len(names) > SHOWN_JOINTS else ""
    n_missing, key, first = closest
    raise ClipError(
        source,
        f"no built-in joint map fits its {len(names)} joints ({shown}{more}); the closest, "
        f"{key!r}, lacks {first!r} and {n_missing - 1} more. Rename the joints as in an SFU "
        "(Hips, LeftUpLeg, ...) or CMU (LHipJoint, LeftHip, ...) file, or in Python: "
        "retarget_track(load_bvh_track(FILE, joint_map={site: joint})).save('clip.npz') "
        "(terrain_runner.motion.bvh, .retarget)",
    )


#: How many of a skeleton's joint names an error message lists.
SHOWN_JOINTS = 5


def _check_user_map(
    jmap: Mapping[str, str | Sequence[str]], clip: BvhClip
) -> dict[str, tuple[str, ...]]:
    lookup = _lookup(clip.names)
    out: dict[str, tuple[str, ...]] = {}
    for site, spec in jmap.items():
        if site not in SITE_NAMES:
            raise ClipError(
                clip.source,
                f"joint_map has site {site!r}, which is not one of our sites: {', '.join(SITE_NAMES)}",
            )
        names = _spec_names(spec)
        if not names or not all(isinstance(n, str) for n in names):
            raise ClipError(
                clip.source, f"joint_map[{site!r}] must be a joint name or a list of names"
            )
        for n in names:
            if n not in lookup:
                joints = ", ".join(clip.names)
                raise ClipError(
                    clip.source,
                    f"joint_map maps site {site!r} to joint {n!r}, which is not in the skeleton "
                    f"of this file ({len(clip.names)} joints and end sites: {joints})",
                )
        out[site] = tuple(lookup[n] for n in names)
    miss = [s for s in REQUIRED_SITES if s not in out]
    if miss:
        raise ClipError(clip.source, f"joint_map must map {miss} (needed for facing and scale)")
    return out


def _common_ancestor(clip: BvhClip, idx: Sequence[int]) -> int:
    def chain(i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(i)
            i = int(clip.parents[i])
        return out

    chains = [chain(i) for i in idx]
    common = set(chains[0]).intersection(*map(set, chains[1:]))
    return next(i for i in chains[0] if i in common)


def load_bvh_track(
    path: str | os.PathLike,
    *,
    joint_map: Mapping[str, str | Sequence[str]] | None = None,
    fps: float | None = None,
    unit: float | None = None,
    target_height: float | None = None,
    scale_by: str = "height",
    ground: bool = False,
) -> KeypointTrack:
    """Read a BVH clip as a :class:`KeypointTrack` on our site names.

    Args:
      path: the ``.bvh`` file.
      joint_map: site -> source joint name (end sites: ``<joint>_End``), or a
        list of names whose mean is the site. By default a built-in map of
        :data:`JOINT_MAPS` is detected from the joint names. Any map must
        give both hips, knees and ankles. ``root`` defaults to the midpoint
        of the hips; ``*_heel`` is synthesized when the map has a toe but
        no heel.
      fps: resample to this frame rate (e.g. 60); ``None`` keeps the file's.
      unit: metres per source unit; by default inferred from the skeleton's
        height (:func:`~terrain_runner.motion.keypoint_files.infer_unit`).
      target_height: our character's height (default ``HumanoidConfig().height``).
      scale_by: ``"height"`` (default) matches the source's standing height
        to ``target_height``; ``"legs"`` matches its leg instead (hip height
        to our character's standing hip height), which suits skeletons whose
        head end site is low (the CMU conversion's neck starts at the thorax,
        so its height is short and its legs come out ~7 % long).
      ground: shift heights so that the floor under the feet (5th percentile
        of the lowest toe/heel point) is z = 0; by default heights are kept
        and that estimate is only recorded in ``meta["floor_estimate_m"]``.

    Returns:
      A track in our world: Z-up, the first frame facing +x with its root at
      x = y = 0, the source floor at z = 0, scaled so that the source's
      standing height is ``target_height``. ``rotations`` holds each site's
      source segment rotation in our body convention (see
      :mod:`terrain_runner.motion.keypoint_files`). ``meta`` records the map,
      the unit (``metric_scale``, m per unit), ``source_height_m``,
      ``retarget_scale`` and what was synthesized.

    Standing height: in the rest pose, the rise from the hips' midpoint to
    ``head_top`` plus the leg (thigh + shin lengths + the ankle's height over
    the lowest toe/heel point), averaged over both sides. Without a
    ``head_top`` it is estimated from the legs alone.

    Heel (when synthesized): a point fixed to the ankle's segment, at the
    height of the toe in the rest pose, behind the ankle by a third of the
    ankle-to-toe horizontal distance (our character's foot proportions:
    heel 0.046 m behind, toe 0.140 m ahead of the ankle). With the built-in
    maps the toe is the ball of the foot, so toe, heel and ankle are all
    rigid on the foot segment, as on our character.

    Raises:
      InputError: no such file.
      ClipError: a malformed file (see :func:`read_bvh`), or a skeleton with
        no fitting joint map (the message names the missing joint and the
        skeleton), or a height that no length unit makes human.
    """
    if scale_by not in ("height", "legs"):
        raise ValueError(f"scale_by must be 'height' or 'legs', got {scale_by!r}")
    if unit is not None and not (np.isfinite(unit) and unit > 0):
        raise ValueError(f"unit must be positive metres per unit, got {unit}")
    clip = read_bvh(path)
    src = clip.source
    if joint_map is None:
        map_name, raw_map = detect_joint_map(clip.names, source=src)
        lookup = _lookup(clip.names)
        jmap = {s: tuple(lookup[n] for n in _spec_names(v)) for s, v in raw_map.items()}
    else:
        map_name = "custom"
        jmap = _check_user_map(joint_map, clip)

    W = _YUP_TO_ZUP
    P, R = clip.forward_kinematics()
    P = P @ W.T
    R = np.einsum("ab,tjbc,dc->tjad", W, R, W)
    rest = clip.rest_positions() @ W.T

    def seg_of(names: tuple[str, ...]) -> int:
        idx = [clip.index(n) for n in names]
        if len(idx) > 1:
            return _common_ancestor(clip, idx)
        i = idx[0]
        return int(clip.parents[i]) if clip.end_site[i] else i

    points: dict[str, np.ndarray] = {}
    rest_pts: dict[str, np.ndarray] = {}
    seg: dict[str, int] = {}
    for site in SITE_NAMES:
        if site in jmap:
            idx = [clip.index(n) for n in jmap[site]]
            points[site] = P[:, idx].mean(axis=1)
            rest_pts[site] = rest[idx].mean(axis=0)
            seg[site] = seg_of(jmap[site])
    synthesized: dict[str, str] = {}
    if "root" not in points:
        pair = jmap["left_hip"] + jmap["right_hip"]
        idx = [clip.index(n) for n in pair]
        points["root"] = P[:, idx].mean(axis=1)
        rest_pts["root"] = rest[idx].mean(axis=0)
        seg["root"] = _common_ancestor(clip, idx)
        synthesized["root"] = "midpoint of the hips"
    for s in ("left", "right"):
        heel, toe, ankle = f"{s}_heel", f"{s}_toe", f"{s}_ankle"
        if heel in points or toe not in points:
            continue
        f = rest_pts[toe] - rest_pts[ankle]
        horiz = f.copy()
        horiz[2] = 0.0
        off = -horiz / 3.0 + np.array([0.0, 0.0, f[2]])
        a = seg[ankle]
        points[heel] = points[ankle] + np.einsum("tab,b->ta", R[:, a], off)
        rest_pts[heel] = rest_pts[ankle] + off
        seg[heel] = a
        synthesized[heel] = (
            "on the ankle segment at the rest-pose toe height, a third of the ankle-to-toe "
            "horizontal distance behind the ankle"
        )

    # Rotations: each site gets its body's segment rotation, in our body convention.
    frame = kf.frame_from_left_up(
        rest_pts["left_hip"] - rest_pts["right_hip"], np.array([0.0, 0.0, 1.0])
    )
    rest_vec = {
        body: rest_pts[b] - rest_pts[a]
        for body, (_, a, b) in kf.BODY_BONES.items()
        if a in rest_pts and b in rest_pts
    }
    for s in ("left", "right"):
        if f"{s}_foot" not in rest_vec and f"{s}_toe" in rest_pts:
            rest_vec[f"{s}_foot"] = rest_pts[f"{s}_toe"] - rest_pts[f"{s}_ankle"]
    corr = kf.body_rotation_corrections(rest_vec, frame)
    body_seg: dict[str, int] = {}
    for body, origins in kf.BODY_ORIGIN_SITES.items():
        o = next((x for x in origins if x in seg), None)
        if o is None:
            o = next((x for x in seg if kf.BODY_OF_SITE[x] == body), None)
        if o is not None:
            body_seg[body] = seg[o]
    rotations = {
        site: R[:, body_seg[kf.BODY_OF_SITE[site]]] @ corr[kf.BODY_OF_SITE[site]] for site in points
    }

    # Standing height (source units), from the rest pose.
    legs = []
    for s in ("left", "right"):
        hip, knee, ankle = (rest_pts[f"{s}_{p}"] for p in ("hip", "knee", "ankle"))
        feet = [rest_pts[k][2] for k in (f"{s}_toe", f"{s}_heel") if k in rest_pts]
        ankle_h = ankle[2] - min(feet) if feet else 0.0
        legs.append(
            (float(np.linalg.norm(knee - hip)), float(np.linalg.norm(ankle - knee)), ankle_h)
        )
    thigh, shin, ankle_h = (float(np.mean(v)) for v in zip(*legs, strict=True))
    leg_height = kf.leg_based_height(thigh, shin, ankle_h)
    if "head_top" in rest_pts and scale_by == "height":
        height_units = rest_pts["head_top"][2] - rest_pts["root"][2] + thigh + shin + ankle_h
        height_method = "rest pose: hips midpoint -> head_top rise + thigh + shin + ankle height"
    else:
        height_units = leg_height
        height_method = "legs: (thigh + shin + ankle height) x 1.84" + (
            "" if scale_by == "legs" else " (no head_top)"
        )
    if unit is None:
        unit_name, metric = kf.infer_unit(height_units, where=src)
    else:
        unit_name, metric = "given", float(unit)

    heel_note = (
        "heels synthesized (the skeleton has none)"
        if any(k.endswith("heel") for k in synthesized)
        else (
            "heels from the joint map" if "left_heel" in jmap else "no heels (no toe to place them)"
        )
    )
    return kf.finish_track(
        points,
        fps=clip.fps,
        source=src,
        metric_scale=metric,
        source_height=height_units * metric,
        rotations=rotations,
        target_height=target_height,
        resample_fps=fps,
        ground=ground,
        meta={
            "format": "bvh",
            "scale_by": scale_by,
            "joint_map_name": map_name,
            "joint_map": {k: list(v) if len(v) > 1 else v[0] for k, v in jmap.items()},
            "skeleton": JOINT_MAP_SKELETONS.get(map_name, "given by joint_map"),
            "n_joints": len(clip.joint_names),
            "unit": unit_name,
            "source_height_units": float(height_units),
            "height_method": height_method,
            "leg_based_height_m": float(leg_height * metric),
            "leg_retarget_scale": float(
                (target_height or HumanoidConfig().height) / (leg_height * metric)
            ),
            "frame_time": clip.frame_time,
            "synthesized": synthesized,
            "heel": heel_note,
        },
    )
