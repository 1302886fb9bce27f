"""Headless rendering: the GL backend, a tracking camera, a ghost, mp4 and PNG output.

The pieces, from the bottom up:

* :func:`select_gl_backend` picks the offscreen OpenGL backend (``MUJOCO_GL``
  if set, else EGL, else OSMesa) and raises :class:`RenderError` saying what
  to install when none works.
* :func:`build_render_model` compiles a scene spec for viewing: a copy of the
  scene, optionally with a *ghost* (a second, transparent, non-colliding
  humanoid whose joints are named ``ghost/...``), a light that follows the
  character and casts its shadow, and a sky.
* :class:`TrackingCamera` follows the character's root from the side with a
  low-pass filter, so the video does not jitter.
* :class:`SceneRenderer` renders ``(H, W, 3)`` frames of a scene state (the
  scene's ``qpos``, the ghost's ``qpos``, optional :class:`Arrow` overlays).
* :class:`VideoWriter` writes those frames to an h264/yuv420p mp4.
* :func:`strip_indices`, :func:`compose_strip` and :func:`write_png` make the
  film strip: every Nth frame, cropped around the character, side by side.

The physics never needs the render model: simulate the scene as it is, and
pass its ``qpos`` to :meth:`SceneRenderer.render`. The render model holds the
scene's joints first (same ``qpos`` layout) and the ghost's after them.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig, build_humanoid_spec
from terrain_runner.errors import RenderError

#: Offscreen backends tried, in order, when ``MUJOCO_GL`` is not set.
GL_BACKENDS = ("egl", "osmesa")
#: Prefix of the ghost's names (bodies, joints, geoms) in a render model.
GHOST_PREFIX = "ghost/"
#: Default ghost colour: a pale blue at 35 % opacity.
GHOST_RGBA = (0.35, 0.6, 1.0, 0.35)

#: ``stat.extent`` (m) of a render model: the clip planes are 0.01x and 50x it.
RENDER_EXTENT = 5.0

_INSTALL_HINT = (
    "install EGL (apt-get install libegl1 libgl1) or OSMesa (apt-get install libosmesa6), "
    "or set MUJOCO_GL to a backend that works here (egl, osmesa, glfw with a display)"
)

# ---------------------------------------------------------------------------
# GL backend
# ---------------------------------------------------------------------------

_backend: str | None = None

# Creates a context and renders one frame of an empty model: the whole path
# that SceneRenderer takes, in a process of its own.
_PROBE = """
import mujoco
r = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16)
r.render()
r.close()
print("ok")
"""


def _probe(backend: str, *, timeout: float = 60.0) -> str | None:
    """Try ``backend`` in a fresh interpreter; None if it renders, else why not (one line)."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        r = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return f"timed out after {timeout:.0f} s"
    if r.returncode == 0 and r.stdout.strip().endswith("ok"):
        return None
    lines = [ln.strip() for ln in (r.stderr or r.stdout).splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit code {r.returncode}"


def _gl_context_module():
    """MuJoCo's module that holds the ``GLContext`` class ``mujoco.Renderer`` uses."""
    for name in ("mujoco.rendering.classic.gl_context", "mujoco.gl_context"):
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise RenderError(f"this mujoco ({mujoco.__version__}) has no offscreen GL context module")


def _activate(backend: str) -> None:
    """Make ``mujoco.Renderer`` create its contexts with ``backend`` from now on.

    ``import mujoco`` reads ``MUJOCO_GL`` once, when it imports its GL context
    module; PyOpenGL reads ``PYOPENGL_PLATFORM`` once, on its first import. We
    set both and re-import MuJoCo's context module when it was configured for
    another backend (which is safe as long as no GL context exists yet).
    """
    os.environ["MUJOCO_GL"] = backend
    if backend in GL_BACKENDS:
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    mod = _gl_context_module()
    if getattr(mod, "_MUJOCO_GL", backend) != backend:
        try:
            mod = importlib.reload(mod)
        except (ImportError, RuntimeError) as e:
            raise RenderError(
                f"MUJOCO_GL={backend} cannot be used ({e}); {_INSTALL_HINT}"
            ) from None
        if hasattr(mod, "GLContext"):
            mujoco.GLContext = mod.GLContext  # keep the package-level alias in step


def select_gl_backend() -> str:
    """Choose (once per process) the OpenGL backend for offscreen rendering.

    ``MUJOCO_GL`` is honoured when set (then ``PYOPENGL_PLATFORM``); otherwise
    each of :data:`GL_BACKENDS` is tried in a subprocess, and the first that
    renders is used. Call it before anything creates a GL context;
    :class:`SceneRenderer` does.

    Returns:
      The backend name, e.g. ``"egl"``.

    Raises:
      RenderError: no backend works; the message says what to install.
    """
    global _backend
    if _backend is not None:
        return _backend
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not requested and os.environ.get("PYOPENGL_PLATFORM", "").lower() in GL_BACKENDS:
        requested = os.environ["PYOPENGL_PLATFORM"].lower()
    if requested:
        _activate(requested)
        _backend = requested
        return requested
    reasons = []
    for backend in GL_BACKENDS:
        why = _probe(backend)
        if why is None:
            _activate(backend)
            _backend = backend
            return backend
        reasons.append(f"{backend}: {why}")
    raise RenderError(f"no offscreen OpenGL backend works ({'; '.join(reasons)}); {_INSTALL_HINT}")


# ---------------------------------------------------------------------------
# render model: scene + ghost + light + sky
# ---------------------------------------------------------------------------


def ghost_spec(
    cfg: HumanoidConfig | None = None, *, rgba: Sequence[float] = GHOST_RGBA
) -> mujoco.MjSpec:
    """A humanoid for display only: transparent, touching nothing, without servos or sensors."""
    g = build_humanoid_spec(cfg)
    for item in [*g.actuators, *g.sensors]:
        g.delete(item)
    for geom in g.geoms:
        geom.contype = 0
        geom.conaffinity = 0
        geom.rgba = np.asarray(rgba, float)
    return g


def build_render_model(
    scene: mujoco.MjSpec,
    *,
    ghost: bool = False,
    humanoid_cfg: HumanoidConfig | None = None,
    ghost_rgba: Sequence[float] = GHOST_RGBA,
    track_body: str = skeleton.ROOT_BODY,
    width: int = 640,
    height: int = 360,
    shadows: bool = True,
) -> mujoco.MjModel:
    """Compile ``scene`` (unchanged; a copy is edited) for viewing.

    Adds, to the copy: the ghost (when ``ghost``), attached last so that the
    scene's joints keep their ``qpos`` addresses and the ghost's follow; a
    spot light that follows ``track_body`` and casts the character's shadow
    (the scene's own lights stop casting shadows, whose maps are grainy in
    software GL); a sky gradient when the scene has no skybox; an extent of
    :data:`RENDER_EXTENT`; and an offscreen buffer of at least ``width`` x
    ``height`` pixels.
    """
    spec = scene.copy()
    if ghost:
        frame = spec.worldbody.add_frame()
        spec.attach(ghost_spec(humanoid_cfg, rgba=ghost_rgba), prefix=GHOST_PREFIX, frame=frame)
    # a key light over the character's shoulder, moving with it (mode "track")
    if shadows:
        for light in spec.lights:
            light.castshadow = False
        offset = np.array([1.0, -1.5, 5.0])
        key = spec.body(track_body).add_light(
            name="render/key",
            pos=offset,
            dir=-offset / np.linalg.norm(offset),
            type=mujoco.mjtLightType.mjLIGHT_SPOT,
            cutoff=40.0,
            exponent=1.0,
            castshadow=True,
        )
        key.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACK
        key.diffuse = np.array([0.5, 0.5, 0.5])
    if not any(t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX for t in spec.textures):
        spec.add_texture(
            name="render/sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=np.array([0.55, 0.7, 0.88]),
            rgb2=np.array([0.95, 0.96, 1.0]),
            width=256,
            height=256,
        )
    # MuJoCo sizes clip planes and shadow maps by the model's extent; a long
    # course (tens of metres) leaves the key light's shadow map without depth
    # precision, and the floor goes dark. Render at the character's scale.
    spec.stat.extent = RENDER_EXTENT
    vis = spec.visual
    vis.global_.offwidth = max(int(vis.global_.offwidth), int(width))
    vis.global_.offheight = max(int(vis.global_.offheight), int(height))
    vis.quality.shadowsize = 2048
    try:
        return spec.compile()
    except ValueError as e:
        raise RenderError(f"could not compile the render model: {e}") from None


# ---------------------------------------------------------------------------
# tracking camera
# ---------------------------------------------------------------------------


class TrackingCamera:
    """A free camera that follows a point (the root) smoothly.

    The look-at point is a low-pass filtered copy of the target: in the
    ground plane a double exponential (Holt) filter with time constant
    ``tau`` s, which follows a constant velocity with no lag; vertically a
    plain exponential filter with ``tau_z`` s, which ignores the bounce of a
    run. The view direction is fixed in the world: ``azimuth`` 110° and
    ``elevation`` -10° look at a character running along +x from its right
    side, slightly from the front.

    Args:
      distance: camera distance to the look-at point (m).
      azimuth: view direction about world z (degrees; 90 looks along +y).
      elevation: view pitch (degrees; negative looks down).
      tau: time constant of the ground-plane filter (s).
      tau_z: time constant of the vertical filter (s).
      height_offset: added to the filtered target height (m).
    """

    def __init__(
        self,
        *,
        distance: float = 4.5,
        azimuth: float = 110.0,
        elevation: float = -10.0,
        tau: float = 0.35,
        tau_z: float = 1.0,
        height_offset: float = 0.0,
    ):
        if not (distance > 0 and tau > 0 and tau_z > 0):
            raise ValueError("distance, tau and tau_z must be positive")
        self.distance = float(distance)
        self.azimuth = float(azimuth)
        self.elevation = float(elevation)
        self.tau = float(tau)
        self.tau_z = float(tau_z)
        self.height_offset = float(height_offset)
        self._level: np.ndarray | None = None
        self._trend = np.zeros(2)

    @property
    def lookat(self) -> np.ndarray:
        """``(3,)`` current look-at point (m); NaN before the first update."""
        if self._level is None:
            return np.full(3, np.nan)
        return self._level + np.array([0.0, 0.0, self.height_offset])

    def reset(self, target: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Jump to ``target`` ``(3,)`` (m), moving at ``velocity`` ``(3,)`` (m/s; default at rest)."""
        self._level = np.array(target, float).reshape(3)
        v = np.zeros(3) if velocity is None else np.asarray(velocity, float).reshape(3)
        self._trend = v[:2].copy()

    def update(self, target: np.ndarray, dt: float) -> np.ndarray:
        """Move towards ``target`` ``(3,)`` (m) over ``dt`` s; returns the new :attr:`lookat`."""
        target = np.asarray(target, float).reshape(3)
        if self._level is None or not np.isfinite(self._level).all():
            self.reset(target)
            return self.lookat
        if dt <= 0:
            return self.lookat
        a = 1.0 - math.exp(-dt / self.tau)
        az = 1.0 - math.exp(-dt / self.tau_z)
        old = self._level
        new = np.empty(3)
        # Holt: level follows the target, trend follows the level's velocity
        predicted = old[:2] + self._trend * dt
        new[:2] = a * target[:2] + (1 - a) * predicted
        self._trend = a * (new[:2] - old[:2]) / dt + (1 - a) * self._trend
        new[2] = az * target[2] + (1 - az) * old[2]
        self._level = new
        return self.lookat

    def apply(self, cam: mujoco.MjvCamera) -> None:
        """Write the view into a free ``MjvCamera``."""
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation


# ---------------------------------------------------------------------------
# overlays
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Arrow:
    """An arrow to draw: from ``start`` ``(3,)`` (m) along ``vector`` ``(3,)`` (m)."""

    start: tuple[float, float, float]
    vector: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = (1.0, 0.25, 0.1, 1.0)
    width: float = 0.03


def add_arrow(
    scene: mujoco.MjvScene,
    start: np.ndarray,
    vector: np.ndarray,
    *,
    rgba: Sequence[float] = (1.0, 0.25, 0.1, 1.0),
    width: float = 0.03,
) -> bool:
    """Append an arrow from ``start`` along ``vector`` (both ``(3,)``, m) to ``scene``.

    Call it after ``update_scene`` and before ``render`` (for example, a push
    force scaled to metres). ``width`` is the shaft radius (m). Returns False,
    adding nothing, when the scene is full or the vector is zero.
    """
    start = np.asarray(start, float).reshape(3)
    vector = np.asarray(vector, float).reshape(3)
    if scene.ngeom >= scene.maxgeom or not np.linalg.norm(vector) > 0:
        return False
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        geom,
        mujoco.mjtGeom.mjGEOM_ARROW,
        np.zeros(3),
        np.zeros(3),
        np.eye(3).ravel(),
        np.asarray(rgba, np.float32),
    )
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, width, start, start + vector)
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR
    scene.ngeom += 1
    return True


# ---------------------------------------------------------------------------
# the renderer
# ---------------------------------------------------------------------------


class SceneRenderer:
    """Offscreen frames of a scene, seen by a :class:`TrackingCamera`.

    Args:
      scene: the scene's ``MjSpec`` (humanoid and world); it is not modified.
      width, height: frame size (pixels).
      ghost: also show a ghost humanoid (see :meth:`render`).
      humanoid_cfg: the character's config (for the ghost's proportions).
      camera: the camera (default: a new :class:`TrackingCamera`).
      track_body: the body the camera and the key light follow.
      ghost_offset: ``(3,)`` shift (m) of the ghost's root from the qpos given.
      shadows: the character casts a shadow (costs about 2x render time in
        software GL).

    Attributes:
      model, data: the render model (scene joints first, ghost's after).
      scene_nq: ``qpos`` size of the scene without the ghost.
      ghost_qpos_slice: where the ghost's ``(43,)`` qpos lives in ``data.qpos``.
    """

    def __init__(
        self,
        scene: mujoco.MjSpec,
        *,
        width: int = 640,
        height: int = 360,
        ghost: bool = False,
        humanoid_cfg: HumanoidConfig | None = None,
        camera: TrackingCamera | None = None,
        track_body: str = skeleton.ROOT_BODY,
        ghost_offset: Sequence[float] = (0.0, 0.0, 0.0),
        shadows: bool = True,
    ):
        if width < 16 or height < 16:
            raise ValueError(f"frame size must be at least 16x16, got {width}x{height}")
        self.backend = select_gl_backend()
        self.width, self.height = int(width), int(height)
        self.model = build_render_model(
            scene,
            ghost=ghost,
            humanoid_cfg=humanoid_cfg,
            track_body=track_body,
            width=width,
            height=height,
            shadows=shadows,
        )
        self.data = mujoco.MjData(self.model)
        self.camera = camera or TrackingCamera()
        self.ghost = ghost
        self.ghost_offset = np.asarray(ghost_offset, float).reshape(3)
        self._track = self.model.body(track_body).id
        self.scene_nq = self.model.nq - (skeleton.NQ if ghost else 0)
        self.ghost_qpos_slice = slice(self.scene_nq, self.scene_nq + skeleton.NQ) if ghost else None
        if ghost and self.model.joint(GHOST_PREFIX + "root").qposadr[0] != self.scene_nq:
            raise RenderError("the ghost's joints do not come after the scene's")
        self.data.qpos[:] = self.model.qpos0
        self._opt = mujoco.MjvOption()
        self._opt.sitegroup[:] = 0  # servo/contact sites are not part of the picture
        self._cam = mujoco.MjvCamera()
        try:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as e:  # GL errors come as several exception types
            raise RenderError(
                f"could not create an OpenGL context (MUJOCO_GL={self.backend}): {e}; {_INSTALL_HINT}"
            ) from None

    # -- state ----------------------------------------------------------------
    def set_state(self, qpos: np.ndarray, *, ghost_qpos: np.ndarray | None = None) -> None:
        """Pose the scene (``(scene_nq,)``) and the ghost (``(43,)``) and run forward kinematics."""
        qpos = np.asarray(qpos, float)
        if qpos.shape != (self.scene_nq,):
            raise ValueError(f"qpos must be ({self.scene_nq},), got {qpos.shape}")
        self.data.qpos[: self.scene_nq] = qpos
        if self.ghost:
            if ghost_qpos is None:
                ghost_qpos = qpos[: skeleton.NQ]  # overlap the character
            g = np.array(ghost_qpos, float).reshape(skeleton.NQ)
            g[:3] += self.ghost_offset
            self.data.qpos[self.ghost_qpos_slice] = g
        mujoco.mj_forward(self.model, self.data)

    @property
    def target(self) -> np.ndarray:
        """``(3,)`` world position (m) of the tracked body in the current state."""
        return np.array(self.data.xpos[self._track])

    # -- frames ---------------------------------------------------------------
    def render(
        self,
        qpos: np.ndarray,
        *,
        ghost_qpos: np.ndarray | None = None,
        dt: float = 0.0,
        arrows: Sequence[Arrow] = (),
    ) -> np.ndarray:
        """One frame ``(height, width, 3)`` uint8 of the scene at ``qpos``.

        ``dt`` (s) is the time since the previous frame, for the camera's
        filter (0 holds the camera, the first frame snaps it to the root).
        """
        self.set_state(qpos, ghost_qpos=ghost_qpos)
        self.camera.update(self.target, dt)
        self.camera.apply(self._cam)
        r = self._renderer
        r.update_scene(self.data, camera=self._cam, scene_option=self._opt)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False  # 2x cost, little gain
        for a in arrows:
            add_arrow(
                r.scene, np.asarray(a.start), np.asarray(a.vector), rgba=a.rgba, width=a.width
            )
        return r.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# mp4
# ---------------------------------------------------------------------------


class VideoWriter:
    """Writes RGB frames to an mp4 (h264, yuv420p) through imageio-ffmpeg.

    Use as a context manager; a video interrupted by an exception is deleted::

        with VideoWriter("out.mp4", fps=30) as v:
            v.append(frame)  # (H, W, 3) uint8, H and W even, all the same size

    Args:
      path: output file (``.mp4``).
      fps: frames per second of the video.
      crf: h264 constant rate factor (lower is better; 18-28 is sensible).
    """

    def __init__(self, path: str | os.PathLike, *, fps: float = 30.0, crf: int = 20):
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = os.fspath(path)
        self.fps = float(fps)
        self.crf = int(crf)
        self.n_frames = 0
        self._size: tuple[int, int] | None = None
        self._gen = None

    def __enter__(self) -> VideoWriter:
        return self

    def _open(self, width: int, height: int) -> None:
        import imageio_ffmpeg

        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise FileNotFoundError(2, "no such directory", parent)
        self._gen = imageio_ffmpeg.write_frames(
            self.path,
            (width, height),
            fps=self.fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-crf", str(self.crf), "-movflags", "+faststart"],
        )
        self._gen.send(None)
        self._size = (width, height)

    def append(self, frame: np.ndarray) -> None:
        """Add one ``(H, W, 3)`` uint8 frame."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(f"a frame must be (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            raise ValueError(f"h264/yuv420p needs an even frame size, got {w}x{h}")
        if self._gen is None:
            self._open(w, h)
        elif (w, h) != self._size:
            raise ValueError(f"frame size {w}x{h} differs from the video's {self._size}")
        self._gen.send(np.ascontiguousarray(frame))
        self.n_frames += 1

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self.close()
        finally:
            if exc_type is not None and os.path.exists(self.path):
                os.remove(self.path)


# ---------------------------------------------------------------------------
# film strip
# ---------------------------------------------------------------------------


def strip_indices(n_frames: int, n_tiles: int = 10) -> np.ndarray:
    """Indices of ``min(n_tiles, n_frames)`` frames spread evenly, first and last included."""
    if n_frames < 1:
        raise ValueError("no frames")
    n = max(1, min(int(n_tiles), n_frames))
    return np.unique(np.round(np.linspace(0, n_frames - 1, n)).astype(int))


def compose_strip(
    frames: Sequence[np.ndarray], *, crop: float = 0.5, gap: int = 4, background: int = 255
) -> np.ndarray:
    """Frames side by side, each cut to its central ``crop`` fraction of width.

    The tracking camera keeps the character in the middle of each frame, so
    the cut keeps the character and drops most of the empty floor.

    Args:
      frames: ``(H, W, 3)`` uint8 frames of one size.
      crop: kept fraction of each frame's width, in (0, 1].
      gap: pixels of ``background`` between tiles.

    Returns:
      ``(H, n * w + (n - 1) * gap, 3)`` uint8, ``w = round(crop * W)``.
    """
    if not frames:
        raise ValueError("no frames")
    if not 0 < crop <= 1:
        raise ValueError(f"crop must be in (0, 1], got {crop}")
    h, w_full = frames[0].shape[:2]
    w = max(1, int(round(crop * w_full)))
    x0 = (w_full - w) // 2
    n = len(frames)
    out = np.full((h, n * w + (n - 1) * gap, 3), background, np.uint8)
    for i, f in enumerate(frames):
        if f.shape[:2] != (h, w_full):
            raise ValueError(f"frame {i} is {f.shape[:2]}, expected {(h, w_full)}")
        x = i * (w + gap)
        out[:, x : x + w] = f[:, x0 : x0 + w, :3]
    return out


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 image as PNG."""
    import imageio.v2 as imageio

    imageio.imwrite(os.fspath(path), np.asarray(image, np.uint8), format="png")


def label(image: np.ndarray, text: str, *, scale: float = 1.0) -> np.ndarray:
    """``image`` with ``text`` in its top-left corner (unchanged if Pillow cannot draw)."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        return image
    h = image.shape[0]
    size = max(8, int(round(h * 0.06 * scale)))
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im)
    pad = max(2, size // 3)
    x0, y0, x1, y1 = draw.textbbox((pad, pad), text, font=font)
    draw.rectangle((x0 - pad, y0 - pad, x1 + pad, y1 + pad), fill=(255, 255, 255))
    draw.text((pad, pad), text, fill=(20, 20, 20), font=font)
    return np.asarray(im)
