"""``MotionClip``: a kinematic motion on our skeleton, and its operations.

A clip is a series of generalized positions ``qpos`` of our humanoid
(``(T, 43)``: root position, root quaternion, then each joint's quaternion or
hinge angle, in :mod:`terrain_runner.character.skeleton` order), sampled at a
fixed frame rate. Everything else (velocities, forward kinematics, CoM,
contacts) is derived from it.

Operations return new clips and never modify their input:

* :meth:`MotionClip.resample`, :meth:`MotionClip.cut`, :meth:`MotionClip.mirror`
* :meth:`MotionClip.looped` (repeat a cycle, spreading its seam mismatch)
* :meth:`MotionClip.time_scaled` (β of §4.1.1) and
  :meth:`MotionClip.space_scaled` (α, Eqs. 5-6)
* :func:`blend` (cross-fade two clips over a window, §5.3)
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.errors import ClipError, InputError
from terrain_runner.motion import quat

CLIP_FORMAT_VERSION = 1

_BALLS = [j for j in skeleton.JOINTS if j.kind == skeleton.BALL]
_HINGES = [j for j in skeleton.JOINTS if j.kind == skeleton.HINGE]
#: qpos slices (start, stop) of every quaternion block: the root and ball joints.
QUAT_SLICES = [(3, 7)] + [(j.qpos_adr, j.qpos_adr + 4) for j in _BALLS]
HINGE_QPOS = np.array([j.qpos_adr for j in _HINGES])


@dataclass(frozen=True)
class MotionClip:
    """A kinematic clip on our skeleton.

    Attributes:
      qpos: ``(T, nq)`` generalized positions (m, unit quaternions, rad).
      fps: frames per second.
      name: a short name for reports.
      source: where the clip came from (file path and any edit applied).
      loop: True when the clip is one cycle of a periodic motion.
      meta: free-form provenance (JSON-serializable).
    """

    qpos: np.ndarray
    fps: float
    name: str = ""
    source: str = ""
    loop: bool = False
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        q = np.array(self.qpos, dtype=float)
        where = self.source or self.name or None
        if q.ndim != 2 or q.shape[1] != skeleton.NQ:
            raise ClipError(where, f"qpos must be (frames, {skeleton.NQ}), got {q.shape}")
        if len(q) < 2:
            raise ClipError(where, f"a clip needs at least 2 frames, got {len(q)}")
        bad = ~np.isfinite(q)
        if bad.any():
            frame = int(np.argwhere(bad)[0, 0])
            raise ClipError(where, f"frame {frame} holds NaN or infinite values")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ClipError(where, f"fps must be positive, got {self.fps}")
        for a, b in QUAT_SLICES:
            q[:, a:b] = quat.continuous(quat.canonical(q[:, a:b]))
        q.flags.writeable = False
        object.__setattr__(self, "qpos", q)
        object.__setattr__(self, "fps", float(self.fps))

    # -- basic properties ---------------------------------------------------
    @property
    def n_frames(self) -> int:
        return len(self.qpos)

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    @property
    def root_pos(self) -> np.ndarray:
        return self.qpos[:, 0:3]

    @property
    def root_quat(self) -> np.ndarray:
        return self.qpos[:, 3:7]

    @property
    def heading(self) -> np.ndarray:
        """Root yaw (rad) per frame, unwrapped."""
        return np.unwrap(quat.yaw(self.root_quat))

    def joint(self, name: str) -> np.ndarray:
        """``(T, 4)`` quaternions of a ball joint or ``(T,)`` angles of a hinge."""
        j = skeleton.JOINT_BY_NAME[name]
        block = self.qpos[:, j.qpos_adr : j.qpos_adr + j.nq]
        return block if j.kind == skeleton.BALL else block[:, 0]

    def mean_speed(self) -> float:
        """Mean horizontal root speed (m/s) over the clip."""
        d = np.linalg.norm(np.diff(self.root_pos[:, :2], axis=0), axis=1).sum()
        return float(d / self.duration)

    def qvel(self) -> np.ndarray:
        """``(T, nv)`` generalized velocities by central differences.

        Root linear velocity is in the world frame, root angular velocity in
        the root's local frame and ball-joint velocities in the child frame,
        as in MuJoCo's ``qvel``. End frames use one-sided differences, or wrap
        around for a looping clip.
        """
        q = self.qpos
        T = len(q)
        if self.loop and T > 2:
            # the last frame is the first frame of the next cycle
            step = cycle_transform(q)
            prv = np.concatenate([step(q[-2:-1], inverse=True), q[:-1]])
            nxt = np.concatenate([q[1:], step(q[1:2])])
            return _differentiate(prv, nxt, 2 * self.dt)
        prv = np.concatenate([q[:1], q[:-1]])
        nxt = np.concatenate([q[1:], q[-1:]])
        h = np.full(T, 2 * self.dt)
        h[0] = h[-1] = self.dt
        return _differentiate(prv, nxt, h)

    # -- operations -----------------------------------------------------------
    def replace(self, **changes) -> MotionClip:
        return dataclasses.replace(self, **changes)

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """Interpolated qpos at times ``t`` (s): linear for vectors, slerp for rotations."""
        t = np.atleast_1d(np.asarray(t, float))
        src = self.times
        out = np.empty((len(t), skeleton.NQ))
        tt = np.clip(t, 0.0, self.duration)
        out[:, 0:3] = np.stack([np.interp(tt, src, self.qpos[:, i]) for i in range(3)], 1)
        for i in HINGE_QPOS:
            out[:, i] = np.interp(tt, src, self.qpos[:, i])
        for a, b in QUAT_SLICES:
            out[:, a:b] = quat.slerp_series(src, self.qpos[:, a:b], tt)
        return out

    def resample(self, fps: float) -> MotionClip:
        """The clip at another frame rate, over the same duration."""
        n = int(round(self.duration * fps)) + 1
        t = np.linspace(0.0, self.duration, n)
        return self.replace(qpos=self.sample(t), fps=(n - 1) / self.duration if n > 1 else fps)

    def cut(self, start: float, stop: float) -> MotionClip:
        """Frames with ``start <= t <= stop`` (seconds); no longer a loop."""
        if not (0 <= start < stop):
            raise ClipError(self.source or None, f"bad cut [{start}, {stop}] s")
        i0 = int(round(start * self.fps))
        i1 = min(int(round(stop * self.fps)), self.n_frames - 1)
        if i1 - i0 < 1:
            raise ClipError(self.source or None, f"cut [{start}, {stop}] s holds < 2 frames")
        return self.replace(
            qpos=self.qpos[i0 : i1 + 1],
            loop=False,
            source=f"{self.source} [cut {start:.3f}-{stop:.3f} s]",
        )

    def mirror(self) -> MotionClip:
        """Left/right mirror image (reflection through the x-z plane)."""
        return self.replace(
            qpos=skeleton.mirror_qpos(self.qpos),
            name=f"{self.name}-mirror",
            source=f"{self.source} [mirrored]",
        )

    def time_scaled(self, beta: float) -> MotionClip:
        """The same frames played ``beta`` times slower (duration × β, §4.1.1)."""
        if not beta > 0:
            raise ValueError(f"beta must be positive, got {beta}")
        return self.replace(fps=self.fps / beta)

    def space_scaled(self, alpha: float) -> MotionClip:
        """Scale the range of motion by α about its mean (Eqs. 5-6).

        ``x <- α (x - x̄) + x̄`` for the root height and every joint rotation;
        rotations are scaled by angle only (a slerp from the mean rotation), and
        the root orientation about an upright trunk (zero mean) in the facing
        frame, so the heading is kept. Velocities derived from the result are
        then scaled by α as Eq. 6 asks.
        """
        q = np.array(self.qpos)
        h = q[:, 2]
        q[:, 2] = alpha * (h - h.mean()) + h.mean()
        # root: scale the tilt out of the facing frame towards upright
        yaw_q = quat.yaw_quat(quat.yaw(q[:, 3:7]))
        tilt = quat.mul(quat.inv(yaw_q), q[:, 3:7])
        q[:, 3:7] = quat.mul(yaw_q, quat.from_rotvec(alpha * quat.to_rotvec(tilt)))
        for j in _BALLS:
            s = slice(j.qpos_adr, j.qpos_adr + 4)
            mean = _mean_quat(q[:, s])
            dev = quat.mul(quat.inv(mean)[None], q[:, s])
            q[:, s] = quat.mul(mean[None], quat.from_rotvec(alpha * quat.to_rotvec(dev)))
        for i in HINGE_QPOS:
            m = q[:, i].mean()
            q[:, i] = alpha * (q[:, i] - m) + m
        return self.replace(qpos=q)

    def looped(self, n_cycles: int) -> MotionClip:
        """Repeat a cycle ``n_cycles`` times, spreading its seam over each cycle.

        The last frame of a cycle is taken to be the first frame of the next
        one, moved by the cycle's root displacement and heading change
        (:func:`cycle_transform`). Any pose mismatch between them (the seam) is
        first spread linearly over the cycle (:func:`closed_cycle`), so the
        repeated clip is continuous.
        """
        if n_cycles < 1:
            raise ValueError("n_cycles must be >= 1")
        cyc = closed_cycle(self.qpos)
        step = cycle_transform(cyc)
        frames, cur = [], cyc[:-1]
        for _ in range(n_cycles):
            frames.append(cur)
            cur = step(cur)
        frames.append(cur[:1])
        return self.replace(
            qpos=np.concatenate(frames),
            loop=True,
            source=f"{self.source} [looped x{n_cycles}]",
        )

    def shift_phase(self, frames: int) -> MotionClip:
        """A loop started ``frames`` frames later: frames ``s..T-1``, then ``0..s`` carried on."""
        if not self.loop:
            raise ClipError(self.source or None, "shift_phase needs a looping clip")
        s = int(frames) % (self.n_frames - 1)
        if s == 0:
            return self
        step = cycle_transform(self.qpos)
        q = np.concatenate([self.qpos[s:-1], step(self.qpos[: s + 1])])
        return self.replace(qpos=q, source=f"{self.source} [phase +{s} frames]")

    def symmetric_cycle(self, *, half_frames: int | None = None) -> MotionClip:
        """A left/right symmetric two-step cycle built from the clip's first step.

        The first half (``half_frames`` intervals, default half the clip) is
        turned to face +x on average; its end is bent (the mismatch spread
        linearly over it) onto the mirror image of its first frame, carried
        forward by the step's displacement; the second step is the mirror
        image of the first. The result loops, runs straight, and its half
        cycles close on each other under mirroring, which is what a cyclic
        reference with mirrored feedback needs (§3, ``ALGORITHMS.md``
        "loop seam").
        """
        n = half_frames if half_frames is not None else (self.n_frames - 1) // 2
        if not 2 <= n <= self.n_frames - 1:
            raise ClipError(self.source or None, f"half_frames {n} out of range")
        half = np.array(self.qpos[: n + 1])
        # face +x on average, starting at the origin in y
        mean_yaw = float(np.mean(np.unwrap(quat.yaw(half[:, 3:7]))))
        half = _transform_root(half, quat.yaw_quat(-mean_yaw), np.zeros(2), pivot=half[0, :2])
        step_x = half[-1, 0] - half[0, 0]
        # the end of the first step must be the mirror of its start, moved forward
        target = skeleton.mirror_qpos(half[0])
        target[0] = half[0, 0] + step_x
        target[1] = -half[0, 1]
        half = _bend_to(half, target)
        second = skeleton.mirror_qpos(half)
        second[:, 0] += step_x
        qpos = np.concatenate([half[:-1], second])
        return self.replace(
            qpos=qpos,
            loop=True,
            source=f"{self.source} [symmetric cycle from frames 0-{n}]",
        )

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the clip as ``.npz`` (arrays and a JSON header, no pickle)."""
        header = {
            "format_version": CLIP_FORMAT_VERSION,
            "fps": self.fps,
            "name": self.name,
            "source": self.source,
            "loop": self.loop,
            "meta": self.meta,
        }
        np.savez_compressed(path, qpos=self.qpos, header=np.array(json.dumps(header)))

    @staticmethod
    def load(path: str | os.PathLike) -> MotionClip:
        """Read a clip written by :meth:`save` (``allow_pickle=False``)."""
        p = os.fspath(path)
        if not os.path.isfile(p):
            raise InputError(p, "no such file")
        try:
            with np.load(p, allow_pickle=False) as z:
                header = json.loads(str(z["header"]))
                qpos = z["qpos"]
        except (OSError, KeyError, ValueError) as e:
            raise ClipError(p, f"not a Terrain Runner clip file ({e})") from None
        if header.get("format_version") != CLIP_FORMAT_VERSION:
            raise ClipError(p, f"clip format {header.get('format_version')} is not supported")
        return MotionClip(
            qpos=qpos,
            fps=header["fps"],
            name=header.get("name", ""),
            source=header.get("source", p),
            loop=bool(header.get("loop", False)),
            meta=header.get("meta", {}),
        )


def blend(a: MotionClip, b: MotionClip, t_switch: float, window: float) -> MotionClip:
    """Play ``a`` until ``t_switch``, then ``b`` from its start, cross-faded over ``window`` s.

    ``b`` is moved so that its root position and heading at its first frame
    match ``a``'s at ``t_switch``; poses are then slerped from ``a`` to ``b``
    with a smoothstep weight over ``[t_switch, t_switch + window]``. The
    result has ``a``'s frame rate.
    """
    if not (0 <= t_switch <= a.duration):
        raise ValueError(f"t_switch {t_switch} outside clip a (0..{a.duration:.3f} s)")
    if window < 0 or window > b.duration:
        raise ValueError(f"window {window} must be in [0, {b.duration:.3f}] s")
    fps = a.fps
    qa_sw = a.sample(t_switch)[0]
    b0 = b.qpos[0]
    dyaw = quat.yaw(qa_sw[3:7]) - quat.yaw(b0[3:7])
    rot = quat.yaw_quat(dyaw)
    shift = qa_sw[:2] - b0[:2]
    nb = int(np.floor(b.duration * fps + 1e-9)) + 1
    tb = np.arange(nb) / fps
    qb = _transform_root(b.sample(tb), rot, shift, pivot=b0[:2])
    na = int(np.floor(t_switch * fps + 1e-9))
    ta_over = t_switch + tb
    out = np.concatenate([a.sample(np.arange(na) / fps), qb])
    # cross-fade over the window where a still has frames
    k = np.where((tb <= window) & (ta_over <= a.duration))[0]
    if window > 0 and len(k):
        w = np.clip(tb[k] / window, 0, 1)
        w = w * w * (3 - 2 * w)
        out[na + k] = _interp_qpos(a.sample(ta_over[k]), qb[k], w)
    return MotionClip(
        qpos=out,
        fps=fps,
        name=f"{a.name}+{b.name}",
        source=f"blend({a.source} @ {t_switch:.3f} s, {b.source}, window {window:.3f} s)",
    )


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def closed_cycle(qpos: np.ndarray) -> np.ndarray:
    """One cycle whose last frame is its first frame carried forward.

    The seam mismatch (last frame against the first frame moved by the cycle's
    root displacement and heading change) is spread linearly over the cycle.
    """
    q = np.array(qpos, float)
    first, last = q[0], q[-1]
    dyaw = quat.yaw(last[3:7]) - quat.yaw(first[3:7])
    rot = quat.yaw_quat(dyaw)
    target = _transform_root(first[None], rot, last[:2] - first[:2], pivot=first[:2])[0]
    target[2] = first[2]
    return _bend_to(q, target)


def _bend_to(q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Frames ``q`` with ``w(t) * (target - q[-1])`` added, w rising 0 -> 1: ends on target."""
    w = np.linspace(0.0, 1.0, len(q))
    last = q[-1]
    fix = np.empty_like(q)
    fix[:, 0:3] = q[:, 0:3] + w[:, None] * (target[0:3] - last[0:3])
    for i in HINGE_QPOS:
        fix[:, i] = q[:, i] + w * (target[i] - last[i])
    for a, b in QUAT_SLICES:
        err = quat.to_rotvec(quat.mul(target[a:b], quat.inv(last[a:b])))
        fix[:, a:b] = quat.mul(quat.from_rotvec(w[:, None] * err[None]), q[:, a:b])
    fix[-1] = target
    return fix


def cycle_transform(cycle: np.ndarray):
    """The rigid xy-plane motion that carries a cycle's first frame onto its last.

    Returns ``step(frames, inverse=False)``, which applies it (or its inverse)
    to ``(T, nq)`` frames: the root is rotated about z by the cycle's heading
    change and moved by its displacement; joint rotations are unchanged.
    """
    p0, p1 = cycle[0, :2].copy(), cycle[-1, :2].copy()
    dyaw = float(quat.yaw(cycle[-1, 3:7]) - quat.yaw(cycle[0, 3:7]))

    def step(frames: np.ndarray, inverse: bool = False) -> np.ndarray:
        if inverse:
            return _transform_root(frames, quat.yaw_quat(-dyaw), p0 - p1, pivot=p1)
        return _transform_root(frames, quat.yaw_quat(dyaw), p1 - p0, pivot=p0)

    return step


def _transform_root(
    q: np.ndarray, rot: np.ndarray, shift: np.ndarray, pivot: np.ndarray
) -> np.ndarray:
    """Rotate frames about world z through ``pivot`` by ``rot``, then shift them in xy."""
    q = np.array(q, float)
    rel = np.concatenate([q[:, :2] - pivot, np.zeros((len(q), 1))], axis=1)
    q[:, :2] = quat.rotate(rot, rel)[:, :2] + pivot + shift
    q[:, 3:7] = quat.mul(rot[None], q[:, 3:7])
    return q


def _differentiate(prv: np.ndarray, nxt: np.ndarray, h) -> np.ndarray:
    """qvel from neighbouring frames, as MuJoCo's mj_differentiatePos would give."""
    h = np.broadcast_to(np.asarray(h, float), (len(prv),))[:, None]
    v = np.empty((len(prv), skeleton.NV))
    v[:, 0:3] = (nxt[:, 0:3] - prv[:, 0:3]) / h
    # root angular velocity in the local frame: log(q_prv^-1 q_nxt) / h
    v[:, 3:6] = quat.to_rotvec(quat.mul(quat.inv(prv[:, 3:7]), nxt[:, 3:7])) / h
    for j in skeleton.JOINTS:
        a, va = j.qpos_adr, j.qvel_adr
        if j.kind == skeleton.BALL:
            d = quat.mul(quat.inv(prv[:, a : a + 4]), nxt[:, a : a + 4])
            v[:, va : va + 3] = quat.to_rotvec(d) / h
        else:
            v[:, va] = (nxt[:, a] - prv[:, a]) / h[:, 0]
    return v


def _mean_quat(q: np.ndarray) -> np.ndarray:
    """Mean rotation of ``(T, 4)`` quaternions (chordal L2 mean)."""
    return quat.from_rot(quat.to_rot(q).mean())[0]


def _interp_qpos(qa: np.ndarray, qb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per-frame interpolation of qpos rows with weights ``w`` (0 -> a, 1 -> b)."""
    out = qa + w[:, None] * (qb - qa)
    for a, b in QUAT_SLICES:
        d = quat.to_rotvec(quat.mul(quat.inv(qa[:, a:b]), qb[:, a:b]))
        out[:, a:b] = quat.mul(qa[:, a:b], quat.from_rotvec(w[:, None] * d))
    return out
