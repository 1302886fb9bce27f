"""The clearing skills' reference clips (``skills/<skill>/recipe.yaml``) on their courses.

Kinematic checks, no physics: each recipe builds; its feet and hands in
contact rest on the surface under them (floor, step top, box top, ledge
top); no body but the intended effectors touches the obstacle, and none goes
into it or into the floor; the course's obstacle is where the clip's contacts
are; the clip starts and ends in a sensible state. The recipe tests need the
mocap clips (``needs_mocap``); the new edits are also tested on shipped clips.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import MOCAP, needs_mocap

from terrain_runner.character import skeleton
from terrain_runner.motion import authoring
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.contacts import FEET, HANDS, clip_contacts, kinematics_points
from terrain_runner.motion.kinematics import forward_kinematics, lowest_point
from terrain_runner.motion.load import shipped_clips
from terrain_runner.tracking.recipe import Recipe, build_clip, load_recipe
from terrain_runner.world.build import compile_scene, scene_obstacle_geoms
from terrain_runner.world.course import get_course

SKILLS_DIR = Path(__file__).resolve().parents[1] / "skills"
CLEARING = ("jump", "vault", "drop-roll")
#: The bodies that may touch each skill's obstacle (on its top face only).
MAY_TOUCH = {"jump": FEET, "vault": ("left_hand",), "drop-roll": FEET}
#: Contact height tolerance (m): an effector in contact is this close to its surface.
ON_SURFACE = 0.03
#: The course's obstacle must be where the clip's contacts say, to this (m).
PLACED = 0.02


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _recipe(skill: str) -> Recipe:
    return load_recipe(SKILLS_DIR / skill / "recipe.yaml")


def _build(recipe: Recipe, n_edits: int | None = None) -> MotionClip:
    """The recipe's clip, after its first ``n_edits`` edits (all by default)."""
    if n_edits is not None:
        recipe = dataclasses.replace(recipe, edits=recipe.edits[:n_edits])
    return build_clip(recipe, clip_path=str(MOCAP / recipe.clip))


@functools.cache
def built(skill: str) -> MotionClip:
    return _build(_recipe(skill))


def _edit_args(recipe: Recipe, name: str) -> dict:
    return next(args for n, args in recipe.edits if n == name)


def _surface_under(boxes, p: np.ndarray) -> float:
    """Top of the highest course box under the point ``p`` (within 15 cm below it), else 0."""
    tops = [b.top for b in boxes if b.covers(p[:2], margin=0.0) and p[2] > b.top - 0.15]
    return max(tops, default=0.0)


def _contacts(skill: str):
    """Contacts of the built clip against its course's surfaces, and the kinematics."""
    clip = built(skill)
    kin = forward_kinematics(clip)
    boxes = authoring.course_surfaces(_recipe(skill).course)
    return clip_contacts(kin, obstacles=boxes), kin, boxes


def _obstacle_distances(skill: str):
    """Per character body and frame: signed distance to the course's obstacle geoms (m),
    and the height of the nearest point on the obstacle (m); ``distmax`` 0.1 m."""
    clip = built(skill)
    m = compile_scene(_recipe(skill).course)
    d = mujoco.MjData(m)
    qa = int(m.joint("root").qposadr[0])
    obstacle = [g for ids in scene_obstacle_geoms(m).values() for g in ids]
    bodies = list(skeleton.BODY_NAMES)
    geoms = [m.geom(b).id for b in bodies]
    dist = np.full((clip.n_frames, len(bodies)), 0.1)
    z_near = np.full((clip.n_frames, len(bodies)), np.nan)
    fromto = np.zeros(6)
    for t in range(clip.n_frames):
        d.qpos[qa : qa + skeleton.NQ] = clip.qpos[t]
        mujoco.mj_kinematics(m, d)
        for w in obstacle:
            for k, g in enumerate(geoms):
                r = mujoco.mj_geomDistance(m, d, w, g, 0.1, fromto)
                if r < dist[t, k]:
                    dist[t, k] = r
                    z_near[t, k] = fromto[2]
    return bodies, dist, z_near


def _trunk_tilt_deg(clip: MotionClip, frame: int) -> float:
    """Angle (deg) between the pelvis-to-head line and the vertical."""
    kin = forward_kinematics(clip.qpos[frame : frame + 1], fps=clip.fps)
    v = kin.body_position("head")[0] - kin.body_position("pelvis")[0]
    return float(np.degrees(np.arccos(v[2] / np.linalg.norm(v))))


# ---------------------------------------------------------------------------
# the recipes (need the mocap clips)
# ---------------------------------------------------------------------------


@needs_mocap
@pytest.mark.parametrize("skill", CLEARING)
def test_recipe_builds_a_one_shot_clip_on_its_shipped_course(skill):
    r = _recipe(skill)
    assert r.skill == skill and not r.cyclic
    assert r.course == f"track-{skill}"
    course = get_course(r.course)
    assert [o.skill for o in course.obstacles] == [skill]
    clip = built(skill)
    assert clip.name == skill and not clip.loop
    assert 1.0 <= clip.duration <= 3.5
    # the runner starts at x = y = 0 (the course's convention), on the start ground
    assert np.linalg.norm(clip.qpos[0, :2]) < 0.05
    kin = forward_kinematics(clip)
    assert kin.sole_height[0].min() == pytest.approx(course.ground_height(0.0), abs=0.01)


@needs_mocap
@pytest.mark.parametrize("skill", CLEARING)
def test_feet_and_hands_in_contact_rest_on_the_course(skill):
    contacts, kin, boxes = _contacts(skill)
    pts = dict(zip(contacts.bodies, kinematics_points(kin, contacts.bodies), strict=True))
    assert contacts.segments
    for s in contacts.segments:
        pos, _ = lowest_point(pts[s.body], kin.fps)
        err = np.array([pos[t, 2] - _surface_under(boxes, pos[t]) for t in range(s.start, s.end)])
        # on it in every frame but the touch-down and lift-off ones, which get some slack
        assert np.all(np.abs(err[1:-1]) <= ON_SURFACE), (s, err)
        assert np.all(np.abs(err) <= 0.05) and np.abs(err).min() <= 0.01, (s, err)
        assert s.surface == pytest.approx(_surface_under(boxes, pos[s.start]), abs=0.01)
    # the contacts the clip was pinned to are on their surfaces to the millimetre
    pinned = built(skill).meta.get("contacts", [])
    assert pinned
    for seg in pinned:
        pos, _ = lowest_point(pts[seg["body"]], kin.fps)
        p = pos[seg["start"] : seg["end"]]
        assert np.abs(p[:, 2] - seg["surface"]).max() <= 0.005, seg
        assert all(_surface_under(boxes, q) == pytest.approx(seg["surface"], abs=0.01) for q in p)
    course = get_course(_recipe(skill).course)
    o = course.obstacles[0]
    top = course.top_height(0)
    hands = [s for s in contacts.segments if s.body in HANDS]
    feet = [s for s in contacts.segments if s.body in FEET]
    if skill == "jump":
        assert not hands
        raised = [s for s in feet if s.surface > 0.1]
        assert raised and raised[0].body == "right_foot"
        assert {s.body for s in raised} == set(FEET)
        assert all(s.surface == pytest.approx(top) for s in raised)
        # ... and it ends standing on the step top
        assert feet[-1].surface == pytest.approx(top) and feet[-1].end == kin.n_frames
    elif skill == "vault":
        assert [(s.body, s.surface) for s in hands] == [("left_hand", pytest.approx(top))]
        h = hands[0]
        assert all(s.surface == 0.0 for s in feet)
        before = [s for s in feet if s.end <= h.start]
        after = [s for s in feet if s.start >= h.end]
        assert len(before) >= 2 and len(after) >= 2
        foot_x = {id(s): pts[s.body][s.start : s.end, :, 0] for s in feet}
        assert all(foot_x[id(s)].max() < o.x_min for s in before)
        assert all(foot_x[id(s)].min() > o.x_max for s in after)
    else:  # drop-roll: feet on the ledge top before the take-off, then the floor
        info = built(skill).meta["drop_splice"]
        k_to = int(round(info["takeoff_s"] * kin.fps))
        on_top = [s for s in contacts.segments if s.surface > 0.1]
        assert on_top and all(s.body in FEET and s.end <= k_to + 1 for s in on_top)
        assert all(s.surface == pytest.approx(top) for s in on_top)
        landed = [s for s in contacts.segments if s.start > k_to]
        assert landed and all(s.surface == 0.0 for s in landed)
        assert all(pts[s.body][s.start : s.end, :, 0].min() > o.x for s in landed)


@needs_mocap
@pytest.mark.parametrize("skill", CLEARING)
def test_only_the_intended_effectors_touch_the_obstacle_and_only_its_top(skill):
    bodies, dist, z_near = _obstacle_distances(skill)
    course = get_course(_recipe(skill).course)
    top = course.top_height(0)
    for k, b in enumerate(bodies):
        if b in MAY_TOUCH[skill]:
            assert dist[:, k].min() > -0.005, (b, dist[:, k].min())  # at most 5 mm in
            near = dist[:, k] < 0.01
            assert np.all(z_near[near, k] > top - 0.01), (b, np.nanmin(z_near[near, k]))
        else:
            assert dist[:, k].min() > 0.01, (b, int(dist[:, k].argmin()), dist[:, k].min())
    touching = {b for k, b in enumerate(bodies) if (dist[:, k] < 0.01).any()}
    assert touching, "the intended effectors never touch the obstacle"
    assert touching <= set(MAY_TOUCH[skill])


@needs_mocap
@pytest.mark.parametrize("skill", CLEARING)
def test_no_body_goes_into_the_floor(skill):
    clip = built(skill)
    assert authoring.floor_penetration(clip).max() < 0.005  # not the feet and hands
    kin = forward_kinematics(clip)
    assert kin.sole_height.min() > -0.005
    assert kin.hand_low[..., 2].min() > -0.005


@needs_mocap
def test_jump_step_starts_where_the_first_foot_lands_on_it():
    r = _recipe("jump")
    step = get_course(r.course).obstacles[0]
    assert step.type == "step" and step.depth is None  # the clip ends on its top
    # measured on the retargeted clip before the feet are re-pinned to the course
    names = [n for n, _ in r.edits]
    raw = _build(r, names.index("pin_to_course"))
    kin = forward_kinematics(raw)
    raised = [s for s in clip_contacts(kin, bodies=FEET).segments if s.surface > 0.1]
    assert len(raised) >= 2
    first = raised[0]
    heel_x = kin.foot_corners[first.start : first.end, FEET.index(first.body), :, 0].min()
    assert 0 <= heel_x - step.x <= PLACED, (heel_x, step.x)
    for s in raised:
        assert abs(s.surface - step.height) <= PLACED, (s, step.height)


@needs_mocap
def test_vault_box_is_the_clips_box():
    from terrain_runner.motion.keypoint_files import load_keypoint_npz
    from terrain_runner.motion.load import load_clip

    r = _recipe("vault")
    box = get_course(r.course).obstacles[0]
    assert (box.type, box.height, box.depth, box.width, box.yaw) == ("vault", 0.7, 0.4, 1.6, 0.0)
    # the source's box, in the retargeted clip's frame, then moved like the clip
    src = load_keypoint_npz(str(MOCAP / r.clip)).meta["obstacle"]
    cut = _edit_args(r, "cut")
    root0 = load_clip(str(MOCAP / r.clip)).cut(**cut).qpos[0, :2]
    centre = np.array(src["center_xyz"][:2]) - root0
    assert abs(box.x + box.depth / 2 - centre[0]) <= PLACED
    assert abs(box.y - centre[1]) <= PLACED
    assert abs(box.height - src["size_xyz"][2]) <= PLACED  # 0.687 m: scaled to our size
    # the hand rests on the middle part of the box top
    contacts, kin, _ = _contacts("vault")
    (h,) = [s for s in contacts.segments if s.body in HANDS]
    p = kin.hand_low[h.start : h.end, HANDS.index(h.body)]
    assert np.all(np.abs(p[:, 0] - (box.x + box.depth / 2)) < box.depth / 2 - 0.05)
    assert np.all(np.abs(p[:, 1] - box.y) < box.width / 2 - 0.05)


@needs_mocap
def test_drop_roll_ledge_is_where_the_clip_leaves_it():
    r = _recipe("drop-roll")
    course = get_course(r.course)
    ledge = course.obstacles[0]
    h = _edit_args(r, "drop_splice")["drop_height"]
    assert ledge.type == "ledge" and ledge.height == pytest.approx(h)
    assert course.start_height == pytest.approx(h) and course.landing_height(0) == 0.0
    assert 0.9 <= h <= 1.5
    info = built("drop-roll").meta["drop_splice"]
    assert info["drop_height_m"] == pytest.approx(h)
    assert 0 <= ledge.x - info["edge_x"] <= PLACED
    assert ledge.x_min == pytest.approx(course.x_start)  # the platform runs from the start
    # the fall is ballistic: the CoM's vertical acceleration between take-off and landing
    clip = built("drop-roll")
    kin = forward_kinematics(clip)
    a = int(round(info["takeoff_s"] * clip.fps)) + 1
    b = int(np.floor(info["landing_s"] * clip.fps)) - 1
    acc = np.diff(kin.com[a : b + 1, 2], 2) * clip.fps**2
    assert len(acc) > 10 and np.allclose(acc, -9.81, atol=0.05)


@needs_mocap
@pytest.mark.parametrize("skill", CLEARING)
def test_clip_starts_and_ends_in_a_sensible_state(skill):
    clip = built(skill)
    course = get_course(_recipe(skill).course)
    contacts, kin, boxes = _contacts(skill)
    n = int(0.2 * clip.fps)
    entry = np.linalg.norm(kin.com_vel[:n, :2], axis=1).mean()
    exit_ = np.linalg.norm(kin.com_vel[-n:, :2], axis=1).mean()
    lo, hi = {"jump": (2.2, 3.1), "vault": (4.0, 6.0), "drop-roll": (2.2, 3.5)}[skill]
    assert lo <= entry <= hi
    assert exit_ > 1.5 and kin.com_vel[-n:, 0].mean() > 1.5  # still going along +x
    # upright (a runner leans forward 5-45 deg), on a foot, at both ends
    for frame in (0, clip.n_frames - 1):
        assert _trunk_tilt_deg(clip, frame) < 50
        on = [s for s in contacts.segments if s.body in FEET and s.start <= frame < s.end]
        assert on, f"no foot on the ground in frame {frame}"
    first_ground = course.ground_height(0.0)
    last_ground = course.ground_height(float(clip.qpos[-1, 0]))
    assert clip.qpos[0, 2] - first_ground > 0.74
    # evaluate's task criterion asks for the root above 0.74 m at the end
    assert clip.qpos[-1, 2] - last_ground > 0.74 and clip.qpos[-1, 2] > 0.74
    # the end is past the obstacle, on the ground it leads to
    assert clip.qpos[-1, 0] > course.obstacles[0].x + 0.3
    assert last_ground == pytest.approx(course.landing_height(0))


# ---------------------------------------------------------------------------
# the new edits, on shipped clips (no mocap needed)
# ---------------------------------------------------------------------------


def _shipped(name: str) -> MotionClip:
    return MotionClip.load(shipped_clips()[name])


def test_face_course_moves_the_start_to_the_origin_and_turns_it_along_x():
    from terrain_runner.motion import quat
    from terrain_runner.motion.clip import _transform_root

    run = _shipped("run").looped(2)
    q = _transform_root(run.qpos, quat.yaw_quat(0.6), np.array([2.0, -1.0]), pivot=np.zeros(2))
    moved = run.replace(qpos=q)
    out = authoring.face_course(moved)
    assert np.allclose(out.qpos[0, :2], 0.0, atol=1e-12)
    d = out.qpos[-1, :2] - out.qpos[0, :2]
    assert abs(d[1]) < 1e-9 and d[0] > 0
    # a rigid motion: the poses and the feet relative to the root are unchanged
    assert np.allclose(out.qpos[:, 7:], moved.qpos[:, 7:])
    k0, k1 = forward_kinematics(moved), forward_kinematics(out)
    assert np.allclose(k0.sole_height, k1.sole_height, atol=1e-9)
    kept = authoring.face_course(moved, turn=False)
    assert np.allclose(quat.yaw(kept.qpos[:, 3:7]), quat.yaw(moved.qpos[:, 3:7]))


def test_clear_floor_lifts_the_bodies_out_of_the_floor_and_keeps_the_rest():
    roll = _shipped("roll")  # the DeepMimic roll: its back sinks 1 cm into the floor
    before = authoring.floor_penetration(roll).max()
    assert before > 0.005
    out = authoring.clear_floor(roll)
    assert authoring.floor_penetration(out).max() < 0.002
    changed = np.abs(out.qpos - roll.qpos).max(axis=1) > 1e-9
    assert 0 < changed.sum() < roll.n_frames  # only around the frames that needed it
    # planted feet stay where they were
    c = clip_contacts(roll, bodies=FEET)
    k0, k1 = forward_kinematics(roll), forward_kinematics(out)
    for s in c.segments:
        f = FEET.index(s.body)
        a, b = k0.foot_corners[s.start : s.end, f], k1.foot_corners[s.start : s.end, f]
        assert np.abs(a - b).max() < 0.01
    assert authoring.clear_floor(out) is out  # nothing left to do


def test_drop_splice_runs_off_falls_ballistically_and_lands_where_the_fall_ends():
    run = _shipped("run").looped(3)
    feet = clip_contacts(run, bodies=FEET).segments
    landing = feet[4].start / run.fps  # a touchdown late in the clip
    h = 0.6
    out = authoring.drop_splice(run, drop_height=h, landing=landing)
    info = out.meta["drop_splice"]
    k_to = int(round(info["takeoff_s"] * out.fps))
    assert k_to == feet[3].end  # the end of the last contact before the landing
    # the run-off is the approach, lifted by h, with its feet on the ledge top
    assert np.allclose(out.qpos[: k_to + 1, 2], run.qpos[: k_to + 1, 2] + h)
    assert np.allclose(out.qpos[: k_to + 1, 3:], run.qpos[: k_to + 1, 3:])
    # the fall: a parabola under gravity, longer than the clip's own flight
    kin = forward_kinematics(out)
    k_land = info["landing_s"] * out.fps
    inside = np.arange(k_to + 1, int(np.ceil(k_land)))
    acc = np.diff(kin.com[k_to : inside[-1] + 1, 2], 2) * out.fps**2  # centred in flight
    assert np.allclose(acc, -9.81, atol=1e-6)
    assert info["flight_s"] > info["roll_flight_s"]
    vz = info["takeoff_com_velocity"][2] - 9.81 * info["flight_s"]
    assert info["landing_com_velocity_flight"][2] == pytest.approx(vz)
    # then the clip from its landing state on, on the floor, moved forward
    assert out.duration == pytest.approx(
        run.duration + info["flight_s"] - info["roll_flight_s"], abs=1.5 / out.fps
    )
    assert info["roll_shift_xy"][0] > 0
    after = clip_contacts(kin, bodies=FEET).segments
    landed = [s for s in after if s.start > k_to]
    assert landed and all(s.surface == 0.0 for s in landed)
    assert all(s.surface == pytest.approx(h, abs=0.005) for s in after if s.end <= k_to)
    # ... and the landed part is the clip itself, moved along the floor only
    k = np.arange(int(np.ceil(k_land)), out.n_frames)
    src = run.sample((k - k_land) / out.fps + info["roll_landing_s"])
    assert np.allclose(out.qpos[k, 2], src[:, 2], atol=1e-4)
    assert np.allclose(out.qpos[k, 7:], src[:, 7:], atol=1e-4)
    # a CoM that cannot come down to the landing state is refused
    with pytest.raises(ValueError):
        authoring.drop_splice(run, drop_height=-0.5, landing=landing)
