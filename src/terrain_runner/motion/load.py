"""One entry point for every clip format: :func:`load_clip`.

=========================================  ==========================================
file                                        what happens
=========================================  ==========================================
DeepMimic ``.txt`` (JSON frames)            ``load_deepmimic`` + :func:`cleanup_clip`
``.bvh`` (SFU, CMU)                         ``load_bvh_track`` + :func:`retarget_track`
generated keypoint ``.npz``                 ``load_keypoint_npz`` + :func:`retarget_track`
  (``keypoint_names``, ``positions``)
LAAS joint-position ``.npz``                ``load_laas_npz`` + :func:`retarget_track`;
  (``joint_names`` + one array per clip)    the clip is named ``"file.npz:sv01"`` or ``clip=``
saved :class:`MotionClip` ``.npz``          :meth:`MotionClip.load`, unchanged
  (``qpos``, ``header``)
=========================================  ==========================================

An ``.npz`` is recognized by the arrays it holds, not by its name. The BVH and
keypoint readers are imported only when such a file is loaded.

Retargeted clips can be cached (``cache=True``, or the environment variable
``TERRAIN_RUNNER_CACHE=1``) under ``~/.cache/terrain_runner/clips`` (or
``$TERRAIN_RUNNER_CACHE_DIR``), keyed by the file's SHA-256, the clip name,
the settings and a hash of the code that produced it; any change to one of
them misses the cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terrain_runner import __version__
from terrain_runner.errors import ClipError, InputError, require_file
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.keypoints import KeypointTrack

#: What :func:`load_clip` accepts, for messages.
ACCEPTED_FORMATS = (
    "DeepMimic .txt",
    ".bvh (SFU/CMU)",
    "generated keypoint .npz",
    "LAAS joint-position .npz (name the clip: file.npz:sv01)",
    "saved Terrain Runner clip .npz",
)

# kinds of source
DEEPMIMIC = "deepmimic"
BVH = "bvh"
KEYPOINT_NPZ = "keypoint_npz"
LAAS_NPZ = "laas_npz"
CLIP_NPZ = "clip_npz"


@dataclass(frozen=True)
class Source:
    """A file resolved to its format, before any retargeting.

    Attributes:
      path: the file.
      kind: one of ``deepmimic``, ``bvh``, ``keypoint_npz``, ``laas_npz``, ``clip_npz``.
      clip: the clip inside a multi-clip file (LAAS), else None.
    """

    path: str
    kind: str
    clip: str | None = None

    @property
    def label(self) -> str:
        base = os.path.basename(self.path)
        return f"{base}:{self.clip}" if self.clip else base


def split_clip_name(spec: str | os.PathLike) -> tuple[str, str | None]:
    """``"dir/file.npz:sv01"`` -> ``("dir/file.npz", "sv01")``; other paths -> ``(path, None)``."""
    s = os.fspath(spec)
    head, sep, tail = s.rpartition(":")
    if sep and head.lower().endswith(".npz") and tail and os.sep not in tail and "/" not in tail:
        return head, tail
    return s, None


def _npz_kind(path: str) -> str:
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
    except (OSError, ValueError, EOFError) as e:
        raise InputError(path, f"not a readable .npz archive ({e})") from None
    if {"qpos", "header"} <= keys:
        return CLIP_NPZ
    if "keypoint_names" in keys:
        return KEYPOINT_NPZ
    if "joint_names" in keys:
        return LAAS_NPZ
    raise InputError(
        path,
        f"unknown .npz content (arrays {sorted(keys)[:8]}); accepted formats: "
        + ", ".join(ACCEPTED_FORMATS),
    )


def shipped_clips() -> dict[str, str]:
    """Reference clips shipped with the package: name -> file.

    They are computed from public clips (retargeted onto our character, feet
    pinned) by ``python -m terrain_runner.motion.shipped``; see its docstring.
    """
    folder = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "clips")
    if not os.path.isdir(folder):
        return {}
    return {
        os.path.splitext(f)[0]: os.path.join(folder, f)
        for f in sorted(os.listdir(folder))
        if f.endswith(".npz")
    }


def shipped_clip_path(spec: str | os.PathLike) -> str | None:
    """The file of a shipped clip named ``spec`` (a bare name such as ``run``), else None."""
    s = os.fspath(spec)
    if os.sep in s or "." in s or os.path.exists(s):
        return None
    return shipped_clips().get(s)


def resolve(spec: str | os.PathLike, *, clip: str | None = None) -> Source:
    """Find the format of a file (``"file.npz:clip"`` names a clip inside a file).

    Raises:
      InputError: no such file, or a format :func:`load_clip` does not read
        (the message names the file and the accepted formats).
    """
    path, named = split_clip_name(spec)
    clip = clip if clip is not None else named
    shipped = shipped_clip_path(path)
    if shipped is not None:
        return Source(shipped, CLIP_NPZ, None)
    p = require_file(path)
    ext = os.path.splitext(p)[1].lower()
    if ext == ".txt":
        kind = DEEPMIMIC
    elif ext == ".bvh":
        kind = BVH
    elif ext == ".npz":
        kind = _npz_kind(p)
    else:
        raise InputError(
            p,
            f"unknown clip format {ext or '(no extension)'!r}; accepted: "
            + ", ".join(ACCEPTED_FORMATS),
        )
    if clip is not None and kind != LAAS_NPZ:
        raise InputError(p, f"a clip name ({clip!r}) is only meaningful for a LAAS .npz")
    return Source(p, kind, clip)


def _reader(module: str, name: str, path: str):
    try:
        mod = importlib.import_module(f"terrain_runner.motion.{module}")
        return getattr(mod, name)
    except (ImportError, AttributeError) as e:
        raise InputError(
            path, f"the reader terrain_runner.motion.{module}.{name} is not available ({e})"
        ) from None


def load_track(source: Source, *, fps: float | None = None) -> KeypointTrack:
    """Read a BVH / keypoint / LAAS source as a :class:`KeypointTrack`."""
    if source.kind == BVH:
        return _reader("bvh", "load_bvh_track", source.path)(source.path, fps=fps)
    if source.kind == KEYPOINT_NPZ:
        return _reader("keypoint_files", "load_keypoint_npz", source.path)(source.path, fps=fps)
    if source.kind == LAAS_NPZ:
        read = _reader("keypoint_files", "load_laas_npz", source.path)
        return read(source.path, source.clip, fps=fps)
    raise InputError(source.path, f"a {source.kind} file holds no keypoint track")


def laas_clips(path: str | os.PathLike) -> list[str]:
    """Names of the clips of a LAAS ``.npz``."""
    p = require_file(path)
    return list(_reader("keypoint_files", "laas_clip_names", p)(p))


def load_clip_result(
    spec: str | os.PathLike,
    *,
    clip: str | None = None,
    config=None,
    obstacles=None,
    progress=None,
):
    """Load and retarget/clean a clip, keeping what it was measured against.

    Returns:
      A :class:`~terrain_runner.motion.retarget.RetargetResult`, or None for a
      saved clip ``.npz`` (nothing to retarget).
    """
    from terrain_runner.motion import retarget as rt
    from terrain_runner.motion.deepmimic import load_deepmimic

    src = resolve(spec, clip=clip)
    if src.kind == CLIP_NPZ:
        return None
    if src.kind == DEEPMIMIC:
        raw = load_deepmimic(src.path)
        return rt.cleanup_clip_result(
            raw, config=config, obstacles=obstacles or (), progress=progress
        )
    track = load_track(src)
    name = os.path.splitext(os.path.basename(src.path))[0]
    if src.clip:
        name = f"{name}:{track.meta.get('clip', src.clip)}"
    return rt.retarget_track_result(
        track, config=config, obstacles=obstacles, name=name, progress=progress
    )


def load_clip(
    spec: str | os.PathLike,
    *,
    clip: str | None = None,
    config=None,
    obstacles=None,
    cache: bool | None = None,
) -> MotionClip:
    """Load any supported clip onto our skeleton, with its feet on the ground.

    Args:
      spec: the file; ``"file.npz:name"`` names a clip inside a LAAS ``.npz``.
      clip: the clip name inside a LAAS ``.npz`` (instead of ``:name``).
      config: a :class:`~terrain_runner.motion.retarget.RetargetConfig`.
      obstacles: :class:`~terrain_runner.motion.contacts.SurfaceBox` list
        (default: those recorded in the source, if any).
      cache: reuse/store the result in the clip cache (default: the
        ``TERRAIN_RUNNER_CACHE`` environment variable).

    Returns:
      The clip; ``meta["contacts"]`` holds the contact segments the feet were
      pinned to (not for a saved clip, which is returned as saved).

    Raises:
      InputError: no such file, or an unknown format (the message names the
        file and the formats accepted); ClipError: a malformed file.
    """
    src = resolve(spec, clip=clip)
    if src.kind == CLIP_NPZ:
        return MotionClip.load(src.path)
    if cache is None:
        cache = os.environ.get("TERRAIN_RUNNER_CACHE", "") not in ("", "0")
    key = _cache_key(src, config, obstacles) if cache else None
    if key is not None:
        hit = _cache_get(key)
        if hit is not None:
            return hit
    result = load_clip_result(src.path, clip=src.clip, config=config, obstacles=obstacles)
    out = result.clip
    if key is not None:
        _cache_put(key, out)
    return out


# ---------------------------------------------------------------------------
# cache
# ---------------------------------------------------------------------------

#: Modules whose code decides a retargeted clip.
_CODE_MODULES = (
    "terrain_runner.character.humanoid",
    "terrain_runner.character.skeleton",
    "terrain_runner.motion.clip",
    "terrain_runner.motion.deepmimic",
    "terrain_runner.motion.keypoints",
    "terrain_runner.motion.kinematics",
    "terrain_runner.motion.contacts",
    "terrain_runner.motion.retarget",
    "terrain_runner.motion.bvh",
    "terrain_runner.motion.keypoint_files",
)


def _code_hash() -> str:
    h = hashlib.sha256(__version__.encode())
    for name in _CODE_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.origin or not os.path.isfile(spec.origin):
            h.update(f"{name}:absent".encode())
            continue
        with open(spec.origin, "rb") as f:
            h.update(f.read())
    return h.hexdigest()[:16]


def _file_hash(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _settings_repr(obj) -> str:
    if obj is None:
        return "default"
    if dataclasses.is_dataclass(obj):
        return json.dumps(dataclasses.asdict(obj), sort_keys=True, default=str)
    if isinstance(obj, (list, tuple)):
        return "[" + ",".join(_settings_repr(o) for o in obj) + "]"
    return repr(obj)


def cache_dir() -> str:
    """Folder of the clip cache."""
    base = os.environ.get("TERRAIN_RUNNER_CACHE_DIR")
    if not base:
        base = os.path.join(os.path.expanduser("~"), ".cache", "terrain_runner", "clips")
    return base


def _cache_key(src: Source, config, obstacles) -> str:
    h = hashlib.sha256()
    for part in (
        _file_hash(src.path),
        src.kind,
        src.clip or "",
        _settings_repr(config),
        _settings_repr(obstacles),
        _code_hash(),
    ):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def _cache_get(key: str) -> MotionClip | None:
    p = os.path.join(cache_dir(), f"{key}.npz")
    if not os.path.isfile(p):
        return None
    try:
        return MotionClip.load(p)
    except (InputError, ClipError, OSError):
        return None


def _cache_put(key: str, clip: MotionClip) -> None:
    d = cache_dir()
    try:
        os.makedirs(d, exist_ok=True)
        tmp = os.path.join(d, f".{key}.{os.getpid()}.npz")
        clip.save(tmp)
        os.replace(tmp, os.path.join(d, f"{key}.npz"))
    except OSError:
        pass  # a cache that cannot be written is no cache


def mocap_dir() -> Path | None:
    """The shared mocap folder: ``$TERRAIN_RUNNER_MOCAP``, or ``shared/mocap`` beside or above."""
    env = os.environ.get("TERRAIN_RUNNER_MOCAP")
    if env:
        return Path(env)
    for base in (Path.cwd(), Path(__file__).resolve()):
        for parent in (base, *base.parents):
            cand = parent / "shared" / "mocap"
            if cand.is_dir():
                return cand
    return None
