"""Contact detection for feet and hands, on our clips and on source keypoint tracks.

An effector (a foot or a hand) is *in contact* in a frame when its lowest point
is near the supporting surface and that point is nearly at rest:

* on the floor: lowest point below ``height`` (5 cm), its horizontal speed
  below ``speed`` (0.6 m/s) and, unless it is within ``slide_height`` (2 cm)
  of the floor, its vertical speed below ``vertical_speed_exit`` (a foot
  stepping down from a bench is 7 cm up, moving 2 m/s down, and not yet on
  the floor);
* on a raised surface (a bench, a box top): the lowest point at rest in 3-D
  (horizontal speed below ``speed``, vertical speed below ``vertical_speed``)
  for at least ``raised_min_duration``, for feet (hands only if
  ``raised_hands``: an arm swinging back in a walk is at rest for 0.5 s at
  hip height);
* on a given obstacle's top: as on the floor, but heights are measured from
  the top and the speed limit is ``obstacle_speed`` (2.5 m/s: the generated
  speed vault's hand slides 0.9-2.3 m/s along the box top). With obstacles
  given, unknown raised surfaces are not looked for.

Those are the *seeds*. Segments are grown around the seeds while looser exit
thresholds hold (hysteresis: ``height_exit``, ``speed_exit``; and a foot
skidding on the floor, below ``slide_height`` and ``slide_speed``), gaps shorter
than ``max_gap`` are closed and segments shorter than ``min_duration`` are
dropped, so one-frame flickers vanish. Each segment then gets its surface
height: the top of an obstacle under it when an obstacle list is given,
otherwise the segment's median lowest-point height, snapped to the floor (0)
when that is below ``floor_snap``.

The thresholds come from the clips: DeepMimic's run plants its soles 2-7 cm
*below* the floor and skids 1.1-1.4 m/s for 3 frames after touchdown; a
planted foot moves at 0-0.5 m/s (central differences at 30 fps smear the
touchdown), while a swinging foot passes the floor at 1.5-10 m/s.

The lowest point's velocity is that of the *material* point that is lowest
(a foot-box corner, a toe keypoint), not the derivative of the lowest height,
so a foot that rolls over its toe has a contact-point speed near 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.errors import ClipError
from terrain_runner.motion.keypoints import KeypointTrack
from terrain_runner.motion.kinematics import (
    EFFECTORS,
    Kinematics,
    forward_kinematics,
    humanoid_model,
    lowest_point,
    model_info,
)

FEET: tuple[str, ...] = skeleton.FOOT_BODIES
HANDS: tuple[str, ...] = skeleton.HAND_BODIES


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of contact detection (metres, m/s, seconds)."""

    height: float = 0.05
    height_exit: float = 0.08
    speed: float = 0.6
    speed_exit: float = 0.9
    slide_height: float = 0.02
    slide_speed: float = 1.5
    obstacle_speed: float = 2.5
    vertical_speed: float = 0.3
    vertical_speed_exit: float = 0.5
    raised_min_duration: float = 0.1
    min_duration: float = 0.05
    max_gap: float = 0.05
    floor_snap: float = 0.10
    raised_hands: bool = False

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if name == "raised_hands":
                continue
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"ContactConfig.{name} must be >= 0, got {v}")
        if self.height_exit < self.height or self.speed_exit < self.speed:
            raise ValueError("ContactConfig exit thresholds must be >= the entry thresholds")
        if self.slide_speed < self.speed_exit:
            raise ValueError("ContactConfig.slide_speed must be >= speed_exit")
        if self.vertical_speed_exit < self.vertical_speed:
            raise ValueError("ContactConfig.vertical_speed_exit must be >= vertical_speed")


@dataclass(frozen=True)
class SurfaceBox:
    """An axis-aligned box obstacle that can support a foot or a hand.

    ``center`` and ``size`` (full extents) are in metres, world frame.
    """

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @property
    def top(self) -> float:
        return float(self.center[2] + self.size[2] / 2)

    def covers(self, xy: np.ndarray, margin: float = 0.05) -> bool:
        """Whether the point ``xy`` (2,) lies over the box top, within ``margin``."""
        c, s = np.asarray(self.center, float), np.asarray(self.size, float)
        return bool(np.all(np.abs(np.asarray(xy, float)[:2] - c[:2]) <= s[:2] / 2 + margin))


def obstacles_from_meta(meta: dict) -> tuple[SurfaceBox, ...]:
    """Boxes recorded in a track's or clip's ``meta``.

    Reads ``meta["obstacle"]`` (one box) and ``meta["obstacles"]`` (a list),
    each a dict with ``center_xyz`` and ``size_xyz`` (m, full extents), as the
    keypoint-file reader writes them. Boxes with a nonzero ``yaw_rad`` are
    skipped (a :class:`SurfaceBox` is axis-aligned).
    """
    items = []
    if isinstance(meta.get("obstacle"), dict):
        items.append(meta["obstacle"])
    if isinstance(meta.get("obstacles"), list):
        items += [o for o in meta["obstacles"] if isinstance(o, dict)]
    out = []
    for o in items:
        try:
            c = tuple(float(v) for v in o["center_xyz"])
            sz = tuple(float(v) for v in o["size_xyz"])
        except (KeyError, TypeError, ValueError):
            continue
        if len(c) == 3 and len(sz) == 3 and abs(float(o.get("yaw_rad", 0.0))) < 1e-6:
            out.append(SurfaceBox(c, sz))
    return tuple(out)


@dataclass(frozen=True)
class ContactSegment:
    """Frames ``start <= t < end`` where ``body`` rests on a surface at height ``surface`` (m)."""

    body: str
    start: int
    end: int
    surface: float

    @property
    def n_frames(self) -> int:
        return self.end - self.start

    def to_dict(self) -> dict:
        return {
            "body": self.body,
            "start": self.start,
            "end": self.end,
            "surface": round(self.surface, 5),
        }


@dataclass(frozen=True)
class Contacts:
    """Contact segments of several effectors over ``n_frames`` frames at ``fps``."""

    bodies: tuple[str, ...]
    n_frames: int
    fps: float
    segments: tuple[ContactSegment, ...]

    def of(self, body: str) -> tuple[ContactSegment, ...]:
        """The segments of one body, in time order."""
        return tuple(s for s in self.segments if s.body == body)

    def mask(self, body: str) -> np.ndarray:
        """``(T,)`` bool: frames where ``body`` is in contact."""
        m = np.zeros(self.n_frames, bool)
        for s in self.of(body):
            m[s.start : s.end] = True
        return m

    def masks(self, bodies: Sequence[str] | None = None) -> np.ndarray:
        """``(T, nb)`` bool masks of ``bodies`` (default all)."""
        bodies = self.bodies if bodies is None else bodies
        if not bodies:
            return np.zeros((self.n_frames, 0), bool)
        return np.stack([self.mask(b) for b in bodies], axis=1)

    def surface(self, body: str) -> np.ndarray:
        """``(T,)`` surface height under ``body`` in contact frames, NaN elsewhere."""
        h = np.full(self.n_frames, np.nan)
        for s in self.of(body):
            h[s.start : s.end] = s.surface
        return h

    def to_list(self) -> list[dict]:
        return [s.to_dict() for s in self.segments]

    @staticmethod
    def from_list(
        items: Sequence[dict], *, bodies: Sequence[str], n_frames: int, fps: float
    ) -> Contacts:
        segs = tuple(
            ContactSegment(str(d["body"]), int(d["start"]), int(d["end"]), float(d["surface"]))
            for d in items
        )
        return Contacts(tuple(bodies), int(n_frames), float(fps), segs)


# ---------------------------------------------------------------------------
# detection
# ---------------------------------------------------------------------------


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` runs of True in a 1-D bool array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def detect_segments(
    height: np.ndarray,
    velocity: np.ndarray,
    *,
    fps: float,
    config: ContactConfig | None = None,
    raised: bool | np.ndarray = True,
    ground: np.ndarray | float = 0.0,
    on_obstacle: np.ndarray | bool = False,
) -> list[tuple[int, int]]:
    """Contact runs of one effector from its lowest point.

    Args:
      height: ``(T,)`` height of the lowest point (m).
      velocity: ``(T, 3)`` velocity of the lowest material point (m/s).
      fps: frame rate.
      config: thresholds.
      raised: whether contacts on an unknown raised surface may be seeded (an
        effector at rest above the floor): a bool or a ``(T,)`` mask.
      ground: ``(T,)`` height of the known surface under the point (the floor,
        or the top of an obstacle it is over); heights are measured from it.
      on_obstacle: ``(T,)`` frames over a known obstacle top, where the
        speed limits are ``obstacle_speed`` instead of ``speed``/``speed_exit``.

    Returns:
      ``[(start, end), ...]`` frame ranges (end exclusive), in time order.
    """
    cfg = config or ContactConfig()
    h = np.asarray(height, float)
    v = np.asarray(velocity, float)
    T = len(h)
    h = h - np.broadcast_to(np.asarray(ground, float), (T,))
    raised = np.broadcast_to(np.asarray(raised, bool), (T,))
    on_obs = np.broadcast_to(np.asarray(on_obstacle, bool), (T,))
    vh = np.linalg.norm(v[:, :2], axis=1)
    vz = np.abs(v[:, 2])
    v_in = np.where(on_obs, cfg.obstacle_speed, cfg.speed)
    v_out = np.where(on_obs, cfg.obstacle_speed, cfg.speed_exit)
    # -- seeds: near the ground and slow, or at rest on a raised surface ------
    # (above slide_height, a foot moving fast vertically is landing or leaving)
    settled = (h < cfg.slide_height) | (vz < cfg.vertical_speed_exit)
    ground_seed = (h < cfg.height) & (vh < v_in) & settled
    still = (vh < cfg.speed) & (vz < cfg.vertical_speed) & raised
    raised_seed = np.zeros(T, bool)
    n_raised = max(1, int(np.ceil(cfg.raised_min_duration * fps - 1e-9)))
    for a, b in _runs(still & ~ground_seed):
        if b - a >= n_raised:
            raised_seed[a:b] = True
    seed = ground_seed | raised_seed
    # -- hysteresis: grow seeds while the looser exit thresholds hold ---------
    loose = (vh < v_out) & (
        ((h < cfg.height_exit) & settled) | ((vz < cfg.vertical_speed_exit) & raised)
    )
    # a foot that skids on (or in) the ground is still on it
    loose |= (h < cfg.slide_height) & (vh < cfg.slide_speed)
    loose |= seed
    runs = [(a, b) for a, b in _runs(loose) if seed[a:b].any()]
    # -- close short gaps, drop short segments --------------------------------
    max_gap = int(np.floor(cfg.max_gap * fps + 1e-9))
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] <= max_gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    n_min = max(2, int(np.ceil(cfg.min_duration * fps - 1e-9)))
    return [(int(a), int(b)) for a, b in merged if b - a >= n_min]


def ground_under(
    position: np.ndarray, obstacles: Sequence[SurfaceBox] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Known surface height under ``(T, 3)`` points.

    Returns:
      ``(ground, on_obstacle)``: ``(T,)`` the top of the highest obstacle the
      point is over and at most 15 cm below (else 0, the floor), and ``(T,)``
      whether it is over such an obstacle.
    """
    p = np.asarray(position, float)
    ground = np.zeros(len(p))
    on = np.zeros(len(p), bool)
    for o in obstacles:
        c, sz = np.asarray(o.center, float), np.asarray(o.size, float)
        over = np.all(np.abs(p[:, :2] - c[:2]) <= sz[:2] / 2 + 0.05, axis=1)
        over &= p[:, 2] > o.top - 0.15
        higher = over & (o.top > ground)
        ground[higher] = o.top
        on |= over
    return ground, on


def segment_surface(
    height: np.ndarray,
    position: np.ndarray,
    *,
    config: ContactConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
) -> float:
    """Surface height (m) under one contact segment.

    Args:
      height: ``(n,)`` lowest-point heights over the segment.
      position: ``(n, 3)`` lowest-point positions over the segment.
      obstacles: boxes that may support the effector.

    Returns:
      The top of the highest obstacle under the segment's median position
      whose top is within 15 cm of the median height; else 0 (the floor) when
      the median height is below ``floor_snap``; else that median height.
    """
    cfg = config or ContactConfig()
    med = float(np.median(height))
    xy = np.median(np.asarray(position, float)[:, :2], axis=0)
    tops = [o.top for o in obstacles if o.covers(xy) and abs(o.top - med) < 0.15]
    if tops:
        return max(tops)
    return 0.0 if med < cfg.floor_snap else med


def detect_contacts(
    points: Sequence[np.ndarray],
    *,
    bodies: Sequence[str],
    fps: float,
    config: ContactConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
) -> Contacts:
    """Contacts of several effectors from their material points.

    Args:
      points: one ``(T, n_i, 3)`` array per body: points rigidly attached to
        it whose lowest one touches the surface (foot-box corners, toe/heel
        keypoints, the bottom of a hand).
      bodies: the effector names, one per array.
      fps: frame rate.
      config: thresholds.
      obstacles: optional boxes whose tops support contacts.
    """
    if len(points) != len(bodies):
        raise ValueError(f"{len(points)} point arrays for {len(bodies)} bodies")
    cfg = config or ContactConfig()
    segs: list[ContactSegment] = []
    T = None
    for body, p in zip(bodies, points, strict=True):
        pos, vel = lowest_point(p, fps)
        T = len(pos)
        # known surfaces: the floor and the given obstacles' tops; unknown
        # raised surfaces (a foot at rest above them) only without obstacles,
        # and for hands only if asked (an arm swinging back in a walk rests too)
        ground, on_obs = ground_under(pos, obstacles)
        raised = not obstacles and (body not in HANDS or cfg.raised_hands)
        for a, b in detect_segments(
            pos[:, 2], vel, fps=fps, config=cfg, raised=raised, ground=ground, on_obstacle=on_obs
        ):
            s = segment_surface(pos[a:b, 2], pos[a:b], config=cfg, obstacles=obstacles)
            segs.append(ContactSegment(body, a, b, s))
    segs.sort(key=lambda s: (s.start, s.body))
    return Contacts(tuple(bodies), int(T or 0), float(fps), tuple(segs))


def kinematics_points(kin: Kinematics, bodies: Sequence[str] = EFFECTORS) -> list[np.ndarray]:
    """The material points of ``bodies`` (feet: box corners; hands: sphere bottom)."""
    pts = dict(zip(EFFECTORS, kin.effector_points(), strict=True))
    return [pts[b] for b in bodies]


def clip_contacts(
    clip_or_kin,
    *,
    bodies: Sequence[str] = EFFECTORS,
    config: ContactConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
) -> Contacts:
    """Contacts of a :class:`MotionClip` (or its :class:`Kinematics`) on our character."""
    kin = clip_or_kin if isinstance(clip_or_kin, Kinematics) else forward_kinematics(clip_or_kin)
    return detect_contacts(
        kinematics_points(kin, bodies),
        bodies=bodies,
        fps=kin.fps,
        config=config,
        obstacles=obstacles,
    )


# ---------------------------------------------------------------------------
# contact points of a source keypoint track
# ---------------------------------------------------------------------------


def _our_offsets() -> tuple[float, float]:
    """(ankle height above the sole, hand-sphere radius) of our character (m)."""
    info = model_info()
    m = humanoid_model()
    # the ankle (the foot body's origin) sits half a box height above the box centre
    g = info.foot_geom_ids[0]
    ankle = float(info.foot_half_size[0, 2] - m.geom_pos[g, 2])
    return ankle, float(info.hand_radius[0])


def track_points(track: KeypointTrack, bodies: Sequence[str] = EFFECTORS) -> list[np.ndarray]:
    """Material points of each effector in a source track.

    Feet: the ``toe`` and ``heel`` keypoints (on the sole, as our sites are),
    and the ``ankle`` lowered by our ankle height when the toe or the heel is
    missing. Hands: the ``wrist`` lowered by our hand radius.

    Raises:
      ClipError: the track lacks every keypoint of one of ``bodies``.
    """
    ankle_h, hand_r = _our_offsets()
    out = []
    for body in bodies:
        side = body.split("_")[0]
        pts = []
        if body in FEET:
            for part in ("toe", "heel"):
                if f"{side}_{part}" in track.names:
                    pts.append(track.position(f"{side}_{part}"))
            if len(pts) < 2 and f"{side}_ankle" in track.names:
                pts.append(track.position(f"{side}_ankle") - [0.0, 0.0, ankle_h])
        elif body in HANDS:
            if f"{side}_wrist" in track.names:
                pts.append(track.position(f"{side}_wrist") - [0.0, 0.0, hand_r])
        else:
            raise ValueError(f"unknown effector {body!r}; expected one of {EFFECTORS}")
        if not pts:
            raise ClipError(track.source or None, f"track has no keypoint for {body}")
        out.append(np.stack(pts, axis=1))
    return out


def track_contacts(
    track: KeypointTrack,
    *,
    bodies: Sequence[str] | None = None,
    config: ContactConfig | None = None,
    obstacles: Sequence[SurfaceBox] = (),
) -> Contacts:
    """Contacts of a source track (feet from toe/heel/ankle, hands from wrists).

    ``bodies`` defaults to the feet and whichever hands have a wrist keypoint.
    """
    if bodies is None:
        bodies = FEET + tuple(h for h in HANDS if f"{h.split('_')[0]}_wrist" in track.names)
    return detect_contacts(
        track_points(track, bodies),
        bodies=bodies,
        fps=track.fps,
        config=config,
        obstacles=obstacles,
    )


# ---------------------------------------------------------------------------
# quality of contacts
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactErrors:
    """Foot-contact quality over the contact frames of some bodies.

    Attributes:
      n_frames: number of (body, frame) pairs in contact.
      height_mean, height_max, height_p95: ``|lowest point - surface|`` (m).
      skate_mean: mean horizontal speed of the lowest point in contact (m/s).
      skate_max: its maximum (m/s).
    """

    n_frames: int
    height_mean: float
    height_max: float
    height_p95: float
    skate_mean: float
    skate_max: float

    def to_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in vars(self).items()}


def contact_errors(
    contacts: Contacts,
    points: Sequence[np.ndarray],
    *,
    bodies: Sequence[str] = FEET,
) -> ContactErrors:
    """Height error and skating of ``bodies`` over their contact frames.

    Args:
      contacts: the contact segments (e.g. detected on the source).
      points: one ``(T, n_i, 3)`` array of material points per body (same frames).
      bodies: which bodies ``points`` belong to.
    """
    herr, skate = [], []
    for body, p in zip(bodies, points, strict=True):
        pos, vel = lowest_point(p, contacts.fps)
        m = contacts.mask(body)
        if len(pos) != contacts.n_frames:
            raise ValueError(f"{len(pos)} frames of points for {contacts.n_frames} contact frames")
        surf = contacts.surface(body)
        herr.append(np.abs(pos[m, 2] - surf[m]))
        skate.append(np.linalg.norm(vel[m, :2], axis=1))
    h = np.concatenate(herr) if herr else np.zeros(0)
    s = np.concatenate(skate) if skate else np.zeros(0)
    if len(h) == 0:
        return ContactErrors(0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return ContactErrors(
        n_frames=int(len(h)),
        height_mean=float(h.mean()),
        height_max=float(h.max()),
        height_p95=float(np.percentile(h, 95)),
        skate_mean=float(s.mean()),
        skate_max=float(s.max()),
    )
