"""Clip edits that need the character's kinematics (authoring for tracking).

These are the edits a skill recipe names (``skills/<skill>/recipe.yaml``), so
that every reference can be rebuilt from its source clip.
"""

from __future__ import annotations

import numpy as np

from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.kinematics import forward_kinematics
from terrain_runner.motion.retarget import _IK, cleanup_clip


def _fourier_smooth(y: np.ndarray, harmonics: int) -> np.ndarray:
    """A looping signal ``(T+1,)`` (last sample = first) cut to its first harmonics.

    A linear trend from the first to the last sample is kept as it is.
    """
    T = len(y) - 1
    trend = np.linspace(0.0, y[-1] - y[0], T + 1)
    r = y - trend
    phase = 2 * np.pi * np.arange(T) / T
    smooth = np.full(T, r[:T].mean())
    for h in range(1, harmonics + 1):
        c = np.cos(h * phase)
        s = np.sin(h * phase)
        smooth += 2 / T * (r[:T] @ c) * c + 2 / T * (r[:T] @ s) * s
    return np.append(smooth, smooth[0]) + trend


def smooth_lateral_com(clip: MotionClip, *, harmonics: int = 1) -> MotionClip:
    """Shift the root sideways so that the CoM sways smoothly, then re-pin the feet.

    For a looping clip the lateral CoM path (in the clip's mean heading frame)
    is replaced by its first ``harmonics`` Fourier harmonics over the cycle,
    keeping its mean: a running cycle sways once per stride. Clips built from
    mirrored half cycles (the DeepMimic run) otherwise jump several cm sideways
    at every step, which no simulated character can follow.
    """
    if not clip.loop:
        raise ValueError("smooth_lateral_com needs a looping clip")
    kin = forward_kinematics(clip)
    heading = float(np.mean(clip.heading))
    lateral = np.array([-np.sin(heading), np.cos(heading)])
    y = kin.com[:, :2] @ lateral
    smooth = _fourier_smooth(y, harmonics)
    q = np.array(clip.qpos)
    q[:, :2] += (smooth - y)[:, None] * lateral[None]
    edited = clip.replace(
        qpos=q, source=f"{clip.source} [lateral CoM smoothed, {harmonics} harmonic(s)]"
    )
    return cleanup_clip(edited)


def smooth_vertical_com(clip: MotionClip, *, harmonics: int = 4) -> MotionClip:
    """Move the root up and down so that the CoM height is smooth, then re-pin the feet.

    The CoM height of a looping clip is replaced by its first ``harmonics``
    Fourier harmonics over the cycle (a two-step run cycle bounces twice, so 4
    keeps two harmonics per step). Kinematic runs often have a bump at touch
    down (the DeepMimic run's CoM drops 4 cm in one frame, then rises), which a
    simulated body, whose CoM moves only under gravity and contact forces,
    cannot reproduce: the error shows as a root-height mismatch of 0.1 m and more.
    """
    if not clip.loop:
        raise ValueError("smooth_vertical_com needs a looping clip")
    kin = forward_kinematics(clip)
    z = kin.com[:, 2]
    smooth = _fourier_smooth(z, harmonics)
    q = np.array(clip.qpos)
    q[:, 2] += smooth - z
    edited = clip.replace(
        qpos=q, source=f"{clip.source} [vertical CoM smoothed, {harmonics} harmonic(s)]"
    )
    return cleanup_clip(edited)


#: Sites :func:`stride_scaled` places: the root and each foot's ankle, toe and heel.
_STRIDE_SITES = (
    "root", "right_ankle", "right_toe", "right_heel", "left_ankle", "left_toe", "left_heel",
)  # fmt: skip


def stride_scaled(
    clip: MotionClip, *, gamma: float, lower_root: bool = False, iterations: int = 40
) -> MotionClip:
    """The run with its stride γ times as long, at the same cadence (a longer or shorter step).

    Every forward (x) coordinate of the root and of the feet's ankle, toe and
    heel is scaled by γ about the first frame's root, so that a planted foot
    stays planted and the root goes γ times as fast; heights and lateral
    positions are kept. The legs reach the new foot positions by IK (``mink``),
    with the root's pose held and the clip's own posture as regularizer; the
    upper body keeps its joint angles. The clip must face +x (a
    ``symmetric_cycle`` faces it so). Pair it with ``time_scaled`` for another
    cadence: speed = γ · stride / (β · cycle).

    A longer stride than the clip's may put the feet out of the legs' reach
    with the root's height held. With ``lower_root`` the IK may also lower the
    root (its height costs 1 % of its forward and lateral position, in the
    pelvis frame), as a runner does who lengthens his stride; the root's
    forward and lateral position and its orientation stay the scaled clip's.

    The returned clip's ``source`` records γ and the IK's worst foot miss (m).
    """
    if not 0.3 <= gamma <= 2.0:
        raise ValueError(f"stride_scaled: gamma must be in [0.3, 2.0], got {gamma}")
    kin = forward_kinematics(clip)
    pts = kin.sites(_STRIDE_SITES)
    x0 = float(clip.qpos[0, 0])
    target = pts.copy()
    target[..., 0] = x0 + gamma * (pts[..., 0] - x0)
    q = np.array(clip.qpos, float)
    q[:, 0] = x0 + gamma * (q[:, 0] - x0)
    ik = _IK(_STRIDE_SITES, damping=1e-3, max_iterations=iterations, tolerance=1e-5)
    n = len(_STRIDE_SITES)
    pos_cost = np.ones((n, 3))
    pos_cost[0] = (10.0, 10.0, 0.1) if lower_root else 10.0
    ori_cost = np.r_[10.0, np.zeros(n - 1)]
    out = np.empty_like(q)
    for t in range(len(q)):
        wxyz = np.tile(q[t, 3:7], (n, 1))
        out[t] = ik.solve(
            q[t], target[t], wxyz, pos_cost, ori_cost, posture_q=q[t], posture_cost=1e-2
        )
        z = out[t, 2]
        out[t, :7] = q[t, :7]  # the root's pose is the scaled clip's ...
        if lower_root:
            out[t, 2] = min(z, q[t, 2])  # ... but lowered where the IK lowered it
    got = forward_kinematics(out, fps=clip.fps).sites(_STRIDE_SITES)
    miss = float(np.linalg.norm(got[:, 1:] - target[:, 1:], axis=-1).max())
    drop = float((q[:, 2] - out[:, 2]).max())
    low = f", root lowered up to {drop:.3f} m" if lower_root else ""
    return clip.replace(
        qpos=out, source=f"{clip.source} [stride x{gamma:g}, IK miss {miss:.3f} m{low}]"
    )


def ballistic_flight(clip: MotionClip, *, gravity: float = 9.81, min_frames: int = 2) -> MotionClip:
    """Make every flight phase ballistic: the CoM flies a parabola under gravity.

    Flight is where no foot is in contact (:func:`~terrain_runner.motion.contacts.clip_contacts`).
    Between the last stance frame before it and the first one after it, the
    CoM is moved (by shifting the root) onto the unique parabola with
    acceleration ``-gravity`` through both, and onto the straight line between
    them horizontally. Kinematic clips are often far from this (the DeepMimic
    run drops 4.6 cm in one frame after its apex), and a simulated character,
    which does fly ballistically, cannot follow them.
    """
    from terrain_runner.character import skeleton
    from terrain_runner.motion.contacts import clip_contacts

    kin = forward_kinematics(clip)
    contacts = clip_contacts(kin, bodies=skeleton.FOOT_BODIES)
    stance = contacts.masks().any(axis=1)
    T = clip.n_frames
    q = np.array(clip.qpos)
    i = 0
    n_fixed = 0
    while i < T:
        if stance[i]:
            i += 1
            continue
        j = i
        while j < T and not stance[j]:
            j += 1
        a, b = i - 1, j  # stance frames around the flight [i, j)
        if a >= 0 and b < T and j - i >= min_frames:
            t = (np.arange(a, b + 1) - a) / clip.fps
            dur = t[-1]
            c0, c1 = kin.com[a], kin.com[b]
            vz = (c1[2] - c0[2] + 0.5 * gravity * dur**2) / dur
            want = np.empty((len(t), 3))
            want[:, :2] = c0[:2] + np.outer(t / dur, c1[:2] - c0[:2])
            want[:, 2] = c0[2] + vz * t - 0.5 * gravity * t**2
            q[a : b + 1, 0:3] += want - kin.com[a : b + 1]
            n_fixed += 1
        i = j
    return clip.replace(qpos=q, source=f"{clip.source} [ballistic flight x{n_fixed}]")


# ---------------------------------------------------------------------------
# clearing skills: placing a clip on its course, and the drop-roll splice
# ---------------------------------------------------------------------------


def face_course(clip: MotionClip, *, until: float | None = None, turn: bool = True) -> MotionClip:
    """Put a clip where a course expects its runner: at x = y = 0, running along +x.

    The clip is moved in the horizontal plane so that its first root position
    is at x = y = 0 and, with ``turn``, rotated about the vertical through it
    so that the root's displacement from the first frame to time ``until``
    (s; default the last frame) points along +x. A rigid motion of the whole
    clip: contacts stay where they were relative to each other, and the feet
    stay pinned. Courses place their obstacles in this frame (the runner
    starts at x = 0 facing +x), so measure obstacle positions after it.
    """
    from terrain_runner.motion import quat
    from terrain_runner.motion.clip import _transform_root

    q = np.array(clip.qpos)
    p0 = q[0, :2].copy()
    yaw = 0.0
    if turn:
        i = clip.n_frames - 1 if until is None else int(round(until * clip.fps))
        i = min(max(i, 1), clip.n_frames - 1)
        d = q[i, :2] - p0
        if np.linalg.norm(d) < 1e-6:
            raise ValueError("face_course: the root does not move; nothing to face")
        yaw = -float(np.arctan2(d[1], d[0]))
    q = _transform_root(q, quat.yaw_quat(yaw), -p0, pivot=p0)
    return clip.replace(
        qpos=q,
        source=f"{clip.source} [on course: moved {-p0[0]:+.3f}, {-p0[1]:+.3f} m, "
        f"turned {np.degrees(yaw):+.1f} deg]",
    )


def course_surfaces(course) -> tuple:
    """The boxes of a course that can support a foot or a hand, as contact surfaces.

    Every axis-aligned box of the compiled scene
    (:func:`~terrain_runner.world.build.compile_scene`): raised ground, step
    tops, ledge platforms and vault boxes, as
    :class:`~terrain_runner.motion.contacts.SurfaceBox` (a yawed vault box is
    left out). ``course`` is a :class:`~terrain_runner.world.course.Course`, a
    shipped course's name or a course file.
    """
    import mujoco

    from terrain_runner.motion.contacts import SurfaceBox
    from terrain_runner.world.build import compile_scene, scene_world_geoms

    m = compile_scene(course)
    out = []
    for g in scene_world_geoms(m):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        if not np.allclose(m.geom_quat[g], [1.0, 0.0, 0.0, 0.0], atol=1e-9):
            continue
        out.append(
            SurfaceBox(
                tuple(float(v) for v in m.geom_pos[g]), tuple(2 * float(v) for v in m.geom_size[g])
            )
        )
    return tuple(out)


def pin_to_course(clip: MotionClip, *, course) -> MotionClip:
    """Re-pin the feet and hands of a clip onto the surfaces of ``course``.

    Contacts are detected again on the clip's own kinematics, this time
    against the course's boxes (:func:`course_surfaces`): a foot resting on or
    near a step top (within 5 cm) is a contact on that top, a hand on a vault
    box is one on its top. :func:`~terrain_runner.motion.retarget.cleanup_clip`
    then puts each planted effector exactly on its surface, without sliding.
    Use it after measuring the course from the clip, to remove the few
    millimetres between the clip's raised contacts (each at its own median
    height) and the one height the course's box has. The clip must already be
    in the course's frame (:func:`face_course`).
    """
    boxes = course_surfaces(course)
    name = course if isinstance(course, str) else getattr(course, "name", "course")
    out = cleanup_clip(clip, obstacles=boxes)
    return out.replace(source=f"{clip.source} [pinned to course {name}]")


def _last_foot_takeoff(clip: MotionClip, before: float | None = None) -> int:
    """First airborne frame after the last foot contact that ends before ``before`` (s)."""
    from terrain_runner.character import skeleton
    from terrain_runner.motion.contacts import clip_contacts

    contacts = clip_contacts(clip, bodies=skeleton.FOOT_BODIES)
    limit = clip.n_frames - 1 if before is None else int(round(before * clip.fps))
    ends = [s.end for s in contacts.segments if s.end <= limit]
    if not ends:
        raise ValueError(
            f"drop_splice: no foot contact ends before {limit / clip.fps:.3f} s in {clip.name!r}; "
            "give takeoff= (s)"
        )
    return min(max(ends), clip.n_frames - 1)


def _resolve_clip(spec) -> MotionClip:
    """A clip, or a clip file (a relative path is looked up in the mocap folder)."""
    import os

    from terrain_runner.motion.load import load_clip, mocap_dir, shipped_clip_path

    if isinstance(spec, MotionClip):
        return spec
    s = os.fspath(spec)
    if shipped_clip_path(s) is None and not os.path.isabs(s) and not os.path.exists(s):
        base = mocap_dir()
        if base is not None:
            s = str(base / s)
    return load_clip(s)


def drop_splice(
    approach: MotionClip,
    roll: MotionClip | str | None = None,
    *,
    drop_height: float,
    landing: float,
    takeoff: float | None = None,
    roll_takeoff: float | None = None,
    window: float = 0.15,
    gravity: float = 9.81,
) -> MotionClip:
    """Splice a drop from a ledge: run-off, ballistic fall of ``drop_height``, roll.

    No clip shows a drop followed by a roll (the mocap README); this builds
    one from a clip that runs off (``approach``) and a clip that lands and
    rolls (``roll``; ``None``: the same clip, e.g. a run into a dive roll).

    1. **Run-off.** ``approach`` up to its take-off, the first airborne frame
       after its last foot contact (``takeoff``, s, in ``approach``; default:
       found from the feet's contacts, before ``landing`` when ``roll`` is the
       same clip), lifted by ``drop_height``: it runs on the ledge top, its
       planted feet still pinned, there at ``drop_height``.
    2. **Fall.** The CoM flies the parabola under ``gravity`` that leaves the
       take-off CoM with the take-off CoM velocity (both from central
       differences of the approach), until it is as high as the roll's CoM at
       its *landing state* (``landing``, s, in ``roll``: the frame its body
       first meets the ground). That fixes the flight time ``T`` and where it
       lands, ``x0 + v0 T``. The poses in flight are the roll's own flight,
       from its take-off (``roll_takeoff``, default: the end of its last foot
       contact before ``landing``) to its landing, time-warped onto ``T``
       with a smooth warp whose rate is 1 at both ends (so joint velocities
       are continuous there; a longer fall hangs in the middle). When the
       approach is another clip, the first ``window`` s of the flight are
       cross-faded from the approach's take-off pose, and the roll is turned
       about the vertical so that its heading at its take-off is the
       approach's at take-off.
    3. **Roll.** ``roll`` from ``landing`` on, moved horizontally so that its
       CoM at the landing state is where the fall ends: the roll stays on the
       floor (z = 0) with its feet and hands pinned where they were. Pose and
       position are continuous at the landing; the CoM velocity is not, by the
       extra vertical speed of the drop (an impact the roll must absorb:
       ``meta["drop_splice"]["landing_velocity_jump"]``).

    The result is at ``approach``'s frame rate, in the course's frame: the
    ledge top is at ``drop_height`` and its edge at
    ``meta["drop_splice"]["edge_x"]`` (the farthest point of the take-off
    foot in its last contact), the floor at 0; a course for it has
    ``start_height: drop_height`` and a ledge of that height there.

    Args:
      approach: the run-off (ends in, or passes, a take-off).
      roll: the landing and roll; a clip, a clip file (relative to the
        mocap folder), or ``None`` for ``approach`` itself.
      drop_height: height of the ledge above the landing floor (m, >= 0).
      landing: time (s) of the landing state in ``roll``.
      takeoff, roll_takeoff: times (s) of the take-offs, if not detected.
      window: take-off cross-fade (s) when ``roll`` is another clip.
      gravity: m/s^2.
    """
    from terrain_runner.character import skeleton
    from terrain_runner.motion import quat
    from terrain_runner.motion.clip import _interp_qpos, _transform_root
    from terrain_runner.motion.contacts import FEET, clip_contacts

    if not (np.isfinite(drop_height) and drop_height >= 0):
        raise ValueError(f"drop_height must be >= 0 (m), got {drop_height}")
    same = roll is None
    roll_clip = approach if same else _resolve_clip(roll)
    if not 0 < landing <= roll_clip.duration:
        raise ValueError(
            f"landing {landing} s outside the roll clip (0..{roll_clip.duration:.3f} s)"
        )
    fps = approach.fps
    dt = 1.0 / fps
    # -- take-off ---------------------------------------------------------------
    if takeoff is None:
        k_to = _last_foot_takeoff(approach, before=landing if same else None)
    else:
        k_to = int(round(takeoff * fps))
    if not 0 < k_to < approach.n_frames:
        raise ValueError(f"take-off frame {k_to} outside the approach")
    t_to = k_to * dt
    kin_a = forward_kinematics(approach)
    c0 = kin_a.com[k_to] + np.array([0.0, 0.0, drop_height])
    v0 = kin_a.com_vel[k_to]
    # the edge: the farthest point of the take-off foot in its last contact
    feet = clip_contacts(kin_a, bodies=FEET)
    last = max((s for s in feet.segments if s.end <= k_to), key=lambda s: s.end, default=None)
    if last is not None:
        fi = FEET.index(last.body)
        edge_x = float(kin_a.foot_corners[last.start : last.end, fi, :, 0].max())
    else:
        edge_x = float(kin_a.foot_corners[k_to, :, :, 0].max())
    # -- the roll's take-off and landing state ------------------------------------
    if same:
        rt = t_to
    elif roll_takeoff is not None:
        rt = float(roll_takeoff)
    else:
        try:
            rt = _last_foot_takeoff(roll_clip, before=landing) / roll_clip.fps
        except ValueError:
            rt = landing  # the roll starts airborne: hold its landing pose in flight
    if not 0 <= rt <= landing:
        raise ValueError(f"roll take-off {rt:.3f} s must come before the landing {landing} s")
    D = landing - rt
    # turn the roll so its heading at its take-off is the approach's at take-off
    dyaw = 0.0
    if not same:
        ha = float(quat.yaw(approach.qpos[k_to, 3:7]))
        hr = float(quat.yaw(roll_clip.sample(rt)[0, 3:7]))
        dyaw = ha - hr
    kin_r1 = forward_kinematics(roll_clip.sample(landing))
    c1 = kin_r1.com[0]
    rot = quat.yaw_quat(dyaw)
    c1_turned = quat.rotate(rot, c1 - np.r_[c1[:2], 0.0]) + np.r_[c1[:2], 0.0]  # pivot at c1
    # -- flight time: z0 + vz T - g T^2 / 2 = z1 ----------------------------------
    fall = c0[2] - c1_turned[2]
    disc = v0[2] ** 2 + 2 * gravity * fall
    if disc <= 0:
        raise ValueError("drop_splice: the take-off CoM never comes down to the landing CoM")
    T = (v0[2] + np.sqrt(disc)) / gravity
    land_xy = c0[:2] + v0[:2] * T
    shift = land_xy - c1[:2]

    def place_roll(q: np.ndarray) -> np.ndarray:
        return _transform_root(q, rot, shift, pivot=c1[:2])

    # -- frames -------------------------------------------------------------------
    # flight frames: the output frames strictly between the take-off and the landing
    u = np.arange(1, int(np.ceil(T / dt - 1e-9))) * dt
    u = u[u < T - 1e-9]
    # pose time in the roll: rate 1 at both ends, s(0) = rt, s(T) = landing
    x = u / T
    smooth = x * x * (3 - 2 * x)
    if 1 - 1.5 * (T - D) / T > 0.25:
        s_roll = rt + u - (T - D) * smooth
    else:
        s_roll = rt + D * x
    q_fly = place_roll(roll_clip.sample(s_roll)) if len(u) else np.zeros((0, skeleton.NQ))
    if not same and len(u) and window > 0:
        w = np.clip(u / window, 0.0, 1.0)
        w = w * w * (3 - 2 * w)
        held = np.repeat(approach.qpos[k_to : k_to + 1], len(u), axis=0)
        q_fly = _interp_qpos(held, q_fly, w)
    if len(u):
        want = np.empty((len(u), 3))
        want[:, :2] = c0[:2] + np.outer(u, v0[:2])
        want[:, 2] = c0[2] + v0[2] * u - 0.5 * gravity * u**2
        q_fly[:, 0:3] += want - forward_kinematics(q_fly, fps=fps).com
    # the roll from the landing state, on the output grid
    t_land = t_to + T
    n_out_end = int(np.floor((t_land + roll_clip.duration - landing) * fps + 1e-9))
    t_roll = np.arange(k_to + len(u) + 1, n_out_end + 1) * dt - t_land + landing
    q_roll = place_roll(roll_clip.sample(t_roll))
    q_app = np.array(approach.qpos[: k_to + 1])
    q_app[:, 2] += drop_height
    q = np.concatenate([q_app, q_fly, q_roll])
    # -- record -----------------------------------------------------------------------
    v_land_fly = np.r_[v0[:2], v0[2] - gravity * T]
    v_land_roll = forward_kinematics(roll_clip).com_vel[int(round(landing * roll_clip.fps))]
    v_land_roll = quat.rotate(rot, v_land_roll)
    info = {
        "drop_height_m": float(drop_height),
        "takeoff_s": round(t_to, 6),
        "landing_s": round(float(t_land), 6),
        "flight_s": round(float(T), 6),
        "roll_flight_s": round(float(D), 6),
        "roll_landing_s": float(landing),
        "edge_x": round(edge_x, 6),
        "takeoff_com": [round(float(v), 6) for v in c0],
        "takeoff_com_velocity": [round(float(v), 6) for v in v0],
        "landing_com_velocity_flight": [round(float(v), 6) for v in v_land_fly],
        "landing_com_velocity_roll": [round(float(v), 6) for v in v_land_roll],
        "landing_velocity_jump": round(float(np.linalg.norm(v_land_fly - v_land_roll)), 6),
        "roll_turn_deg": round(float(np.degrees(dyaw)), 6),
        "roll_shift_xy": [round(float(v), 6) for v in shift],
    }
    out = MotionClip(
        qpos=q,
        fps=fps,
        name=approach.name,
        source=f"drop_splice({approach.source} to {t_to:.3f} s, +{drop_height:g} m; "
        f"fall {T:.3f} s; {'same clip' if same else roll_clip.source} from {landing:.3f} s)",
        meta={k: v for k, v in approach.meta.items() if k != "contacts"},
    )
    k_land = t_land * fps  # fractional output frame of the landing state
    contacts = _splice_contacts(
        _planted(approach, kin_a),
        _planted(roll_clip, kin_a if same else None),
        k_to=k_to,
        drop_height=drop_height,
        k_land=k_land,
        landing_frame=landing * roll_clip.fps,
        rate=fps / roll_clip.fps,
        n_frames=len(q),
    )
    return out.replace(meta={**out.meta, "drop_splice": info, "contacts": contacts})


def _planted(clip: MotionClip, kin=None, *, tolerance: float = 0.005) -> list[dict]:
    """Contact segments of the feet and hands, trimmed to the frames where the
    effector's lowest point is within ``tolerance`` of the segment's surface
    (the pinned part: detection grows segments into touch-down and lift-off)."""
    from terrain_runner.motion.contacts import EFFECTORS, _runs, clip_contacts, kinematics_points
    from terrain_runner.motion.kinematics import lowest_point

    kin = kin if kin is not None else forward_kinematics(clip)
    pts = dict(zip(EFFECTORS, kinematics_points(kin, EFFECTORS), strict=True))
    out = []
    for s in clip_contacts(kin, bodies=EFFECTORS).segments:
        z = lowest_point(pts[s.body], kin.fps)[0][s.start : s.end, 2]
        for a, b in _runs(np.abs(z - s.surface) <= tolerance):
            if b - a >= 2:
                out.append({**s.to_dict(), "start": s.start + int(a), "end": s.start + int(b)})
    return out


def _splice_contacts(
    approach: list[dict],
    roll: list[dict],
    *,
    k_to: int,
    drop_height: float,
    k_land: float,
    landing_frame: float,
    rate: float,
    n_frames: int,
) -> list[dict]:
    """Contacts of a drop splice: the approach's up to the take-off, lifted, and the
    roll's from its landing state on, moved to the output frames."""
    out = []
    for s in approach:
        a, b = int(s["start"]), min(int(s["end"]), k_to + 1)
        if b - a >= 2:
            surface = round(float(s["surface"]) + drop_height, 5)
            out.append({**s, "start": a, "end": b, "surface": surface})
    for s in roll:
        a = k_land + (max(float(s["start"]), landing_frame) - landing_frame) * rate
        b = k_land + (float(s["end"]) - landing_frame) * rate
        a, b = int(np.ceil(a - 1e-9)), min(int(np.floor(b + 1e-9)), n_frames)
        if b - a >= 2:
            out.append({**s, "start": a, "end": b})
    out.sort(key=lambda d: (d["start"], d["body"]))
    return out


def floor_penetration(clip: MotionClip, *, bodies=None) -> np.ndarray:
    """``(T, B)`` depth (m, >= 0) by which each body's geom reaches below the floor z = 0.

    ``bodies`` defaults to every body but the feet and hands (whose contacts
    pinning already puts on the floor). Bodies are in
    :data:`~terrain_runner.character.skeleton.BODY_NAMES` order when not given.
    """
    import mujoco

    from terrain_runner.character import skeleton
    from terrain_runner.motion.kinematics import humanoid_model

    m = humanoid_model()
    names = (
        tuple(b for b in skeleton.BODY_NAMES if b not in skeleton.END_EFFECTORS)
        if bodies is None
        else tuple(bodies)
    )
    geoms = [m.geom(n).id for n in names]  # one geom per body, named after it
    d = mujoco.MjData(m)
    out = np.zeros((clip.n_frames, len(geoms)))
    for t in range(clip.n_frames):
        d.qpos[:] = clip.qpos[t]
        mujoco.mj_kinematics(m, d)
        for k, g in enumerate(geoms):
            out[t, k] = max(0.0, -_lowest_z(m, d, g))
    return out


def _lowest_z(m, d, g: int) -> float:
    """Height of the lowest point of geom ``g`` (sphere, capsule or box) in ``d``."""
    import mujoco

    z = float(d.geom_xpos[g, 2])
    R = d.geom_xmat[g].reshape(3, 3)
    size = m.geom_size[g]
    kind = m.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return z - float(size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return z - abs(float(R[2, 2])) * float(size[1]) - float(size[0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return z - float(np.abs(R[2, :]) @ size)
    raise ValueError(f"geom {g}: unsupported type {kind}")


def _floor_limit(model, geoms, *, clearance: float, gain: float = 0.85, detect: float = 0.02):
    """A mink limit that keeps the lowest point of each geom at least ``clearance`` above z = 0.

    Unlike ``mink.CollisionAvoidanceLimit`` (which only stops geoms already in
    contact from going deeper), it also pushes a geom that is below the floor
    back out, by ``gain`` of its depth per IK step: per geom within ``detect``
    of the floor, ``-J_z v <= gain (z - clearance) / dt`` at its lowest point.
    """
    import mink
    import mujoco

    geoms = tuple(int(g) for g in geoms)

    class FloorLimit(mink.Limit):
        def compute_qp_inequalities(self, configuration, dt):
            d = configuration.data
            rows, bounds = [], []
            jacp = np.zeros((3, model.nv))
            for g in geoms:
                z, point = _lowest_point_of(model, d, g)
                if z > clearance + detect:
                    continue
                mujoco.mj_jac(model, d, jacp, None, point, int(model.geom_bodyid[g]))
                rows.append(-jacp[2].copy())
                bounds.append(gain * (z - clearance) / dt)
            if not rows:
                return mink.Constraint()
            return mink.Constraint(G=np.array(rows), h=np.array(bounds))

    return FloorLimit()


def _lowest_point_of(m, d, g: int) -> tuple[float, np.ndarray]:
    """(height, world position) of the lowest point of geom ``g`` (sphere, capsule, box)."""
    import mujoco

    c = np.array(d.geom_xpos[g])
    R = d.geom_xmat[g].reshape(3, 3)
    size = m.geom_size[g]
    kind = m.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        p = c - [0.0, 0.0, size[0]]
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = R[:, 2] * size[1]
        end = c - axis if axis[2] > 0 else c + axis
        p = end - [0.0, 0.0, size[0]]
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        p = c - R @ (np.sign(R[2, :]) * size)
    else:
        raise ValueError(f"geom {g}: unsupported type {kind}")
    return float(p[2]), p


def clear_floor(
    clip: MotionClip,
    *,
    clearance: float = 0.0,
    tolerance: float = 0.003,
    pad: float = 0.1,
    max_iterations: int = 60,
) -> MotionClip:
    """Lift every body out of the floor (z = 0) where the clip pushes it in, by IK.

    Retargeting pins the feet and hands to their surfaces, but nothing keeps
    the other bodies above the floor: in a roll, the shins, thighs and arms of
    our (thicker-limbed) character sink several cm into it. In each frame
    within ``pad`` s of one where a body (not a foot or a hand) is more than
    ``tolerance`` below the floor, mink IK stays near the frame's pose (every
    site's position, the pelvis orientation, the posture), with the feet and
    hands in contact held in place (high weight), under a limit that pushes
    every body out to at least ``clearance`` above the floor
    (:func:`_floor_limit`). A frame whose bodies are all above the floor is
    left as it is, so the edit fades in and out with the penetration. Use it
    on a clip on flat ground (before :func:`drop_splice` lifts part of it).
    """
    import mink

    from terrain_runner.character import skeleton
    from terrain_runner.motion.contacts import FEET, HANDS, clip_contacts
    from terrain_runner.motion.kinematics import humanoid_model

    m = humanoid_model()
    pen = floor_penetration(clip).max(axis=1)
    bad = pen > tolerance
    if not bad.any():
        return clip
    n_pad = int(round(pad * clip.fps))
    work = np.zeros(clip.n_frames, bool)
    for i in np.flatnonzero(bad):
        work[max(0, i - n_pad) : i + n_pad + 1] = True
    kin = forward_kinematics(clip)
    contacts = clip_contacts(kin, bodies=FEET + HANDS)
    held = {b: contacts.mask(b) for b in FEET + HANDS}
    effector_sites = {
        "right_foot": ("right_toe", "right_heel", "right_ankle"),
        "left_foot": ("left_toe", "left_heel", "left_ankle"),
        "right_hand": ("right_wrist",),
        "left_hand": ("left_wrist",),
    }
    site_of = {s: b for b, ss in effector_sites.items() for s in ss}
    conf = mink.Configuration(m)
    tasks = {
        s: mink.FrameTask(s, "site", position_cost=1.0, orientation_cost=0.0)
        for s in kin.site_names
    }
    pelvis = mink.FrameTask("pelvis", "body", position_cost=0.0, orientation_cost=0.5)
    posture = mink.PostureTask(m, cost=0.05)
    body_geoms = [m.geom(b).id for b in skeleton.BODY_NAMES if b not in skeleton.END_EFFECTORS]
    limits = [mink.ConfigurationLimit(m), _floor_limit(m, body_geoms, clearance=clearance)]
    q_out = np.array(clip.qpos)
    for t in np.flatnonzero(work):
        for s, task in tasks.items():
            b = site_of.get(s)
            task.set_position_cost(30.0 if (b is not None and held[b][t]) else 1.0)
            task.set_target(mink.SE3.from_translation(kin.site(s)[t]))
        pelvis.set_target(mink.SE3.from_rotation(mink.SO3(clip.qpos[t, 3:7])))
        posture.set_target(clip.qpos[t])
        q = np.array(clip.qpos[t])
        for j in skeleton.JOINTS:
            if j.kind == skeleton.HINGE:
                lo, hi = m.jnt_range[m.joint(j.name).id]
                q[j.qpos_adr] = np.clip(q[j.qpos_adr], lo, hi)
        conf.update(q)
        for _ in range(max_iterations):
            v = mink.solve_ik(
                conf,
                [*tasks.values(), pelvis, posture],
                dt=1.0,
                solver="daqp",
                damping=1e-3,
                limits=limits,
            )
            conf.integrate_inplace(v, 1.0)
            if np.linalg.norm(v) < 1e-5:
                break
        q_out[t] = conf.q
    left = floor_penetration(clip.replace(qpos=q_out)).max()
    return clip.replace(
        qpos=q_out,
        source=f"{clip.source} [out of the floor: {100 * pen.max():.1f} -> {100 * left:.1f} cm]",
    )
