"""Loader for DeepMimic motion files (``humanoid3d_*.txt``).

A DeepMimic file is JSON: ``{"Loop": "wrap"|"none", "Frames": [[dt, ...], ...]}``
with 44 values a frame (see ``../shared/mocap/README.md``)::

    dt, root xyz, root quat wxyz, chest quat, neck quat,
    r-hip quat, r-knee angle, r-ankle quat, r-shoulder quat, r-elbow angle,
    l-hip quat, l-knee angle, l-ankle quat, l-shoulder quat, l-elbow angle

It is Y-up, in metres for the DeepMimic humanoid loaded at ``globalScaling =
0.25``. Our character is that humanoid Z-up at 1.70 m, so positions are
scaled by ``HumanoidConfig.scale / 0.25``; rotations are conjugated by the
+90° rotation about x that takes Y-up to Z-up (every body frame of both models
is world-aligned in the zero pose).
"""

from __future__ import annotations

import json
import os

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import ClipError, require_file
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip

#: DeepMimic joint order after the root, with the number of values of each.
DEEPMIMIC_JOINTS = (
    ("chest", 4),
    ("neck", 4),
    ("right_hip", 4),
    ("right_knee", 1),
    ("right_ankle", 4),
    ("right_shoulder", 4),
    ("right_elbow", 1),
    ("left_hip", 4),
    ("left_knee", 1),
    ("left_ankle", 4),
    ("left_shoulder", 4),
    ("left_elbow", 1),
)
FRAME_SIZE = 1 + 3 + 4 + sum(n for _, n in DEEPMIMIC_JOINTS)  # 44
DEEPMIMIC_SCALE = 0.25

# Y-up -> Z-up: +90 degrees about x.
_R = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
# Hinge sign: DeepMimic's knee flexes negative about its z (= our -y), ours
# flexes positive about +y; its elbow flexes positive about z, ours about -y.
_HINGE_SIGN = {"right_knee": -1.0, "left_knee": -1.0, "right_elbow": 1.0, "left_elbow": 1.0}


def _yup_quat_to_zup(q: np.ndarray) -> np.ndarray:
    return quat.mul(quat.mul(_R[None], q), quat.inv(_R)[None])


def load_deepmimic(path: str | os.PathLike, cfg: HumanoidConfig | None = None) -> MotionClip:
    """Read a DeepMimic ``.txt`` clip onto our skeleton.

    Raises:
      InputError: the file is missing.
      ClipError: the file is not JSON, a frame has the wrong number of values,
        or values are not finite; the message names the file and line.
    """
    cfg = cfg or HumanoidConfig()
    p = require_file(path)
    with open(p, encoding="utf-8", errors="replace") as f:
        text = f.read()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ClipError(p, f"not valid JSON ({e.msg})", line=e.lineno) from None
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or len(frames) < 2:
        raise ClipError(p, 'expected a JSON object with a "Frames" list of at least 2 frames')
    lines = _frame_lines(text, len(frames))
    for i, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != FRAME_SIZE:
            n = len(fr) if isinstance(fr, list) else type(fr).__name__
            raise ClipError(p, f"frame {i} has {n} values, expected {FRAME_SIZE}", line=lines[i])
        if not all(isinstance(v, (int, float)) and np.isfinite(v) for v in fr):
            raise ClipError(p, f"frame {i} holds a non-finite or non-numeric value", line=lines[i])
    raw = np.asarray(frames, float)

    # Every DeepMimic frame stores the duration to the next one; they are equal here.
    dt = raw[0, 0]
    if not dt > 0:
        raise ClipError(p, f"frame 0 has duration {dt}, expected > 0", line=lines[0])
    qpos = np.zeros((len(raw), skeleton.NQ))
    s = cfg.scale / DEEPMIMIC_SCALE
    x, y, z = raw[:, 1], raw[:, 2], raw[:, 3]
    qpos[:, 0:3] = np.stack([x, -z, y], axis=1) * s
    qpos[:, 3:7] = _yup_quat_to_zup(raw[:, 4:8])
    col = 8
    for name, n in DEEPMIMIC_JOINTS:
        j = skeleton.JOINT_BY_NAME[name]
        if n == 4:
            qpos[:, j.qpos_adr : j.qpos_adr + 4] = _yup_quat_to_zup(raw[:, col : col + 4])
        else:
            qpos[:, j.qpos_adr] = _HINGE_SIGN[name] * raw[:, col]
        col += n
    loop = str(doc.get("Loop", "none")).lower() == "wrap"
    name = os.path.splitext(os.path.basename(p))[0]
    return MotionClip(
        qpos=qpos,
        fps=1.0 / dt,
        name=name,
        source=p,
        loop=loop,
        meta={"format": "deepmimic", "position_scale": s},
    )


def _frame_lines(text: str, n: int) -> list[int | None]:
    """Best-effort 1-based line number of each frame's opening bracket."""
    start = text.find('"Frames"')
    if start < 0:
        return [None] * n
    out: list[int | None] = []
    depth = 0
    line = text.count("\n", 0, start) + 1
    for ch in text[start:]:
        if ch == "\n":
            line += 1
        elif ch == "[":
            depth += 1
            if depth == 2:
                out.append(line)
                if len(out) == n:
                    break
        elif ch == "]":
            depth -= 1
    return out + [None] * (n - len(out))
