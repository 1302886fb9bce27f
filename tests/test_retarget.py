"""Contacts, IK retargeting with mink, foot pinning and the clip loader.

The fixtures are tiny DeepMimic-format clips written by the test itself; the
tests that use the real clips skip when ``shared/mocap`` is absent.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import InputError
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.contacts import (
    FEET,
    ContactConfig,
    SurfaceBox,
    clip_contacts,
    contact_errors,
    detect_contacts,
    detect_segments,
    kinematics_points,
    track_contacts,
)
from terrain_runner.motion.deepmimic import DEEPMIMIC_JOINTS, DEEPMIMIC_SCALE, load_deepmimic
from terrain_runner.motion.keypoints import SITE_NAMES, KeypointTrack
from terrain_runner.motion.kinematics import forward_kinematics, zero_pose_qpos
from terrain_runner.motion.load import load_clip, resolve
from terrain_runner.motion.retarget import (
    RetargetConfig,
    cleanup_clip,
    cleanup_clip_result,
    keypoint_outliers,
    resample_track,
    retarget_track,
    retarget_track_result,
)

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
if not MOCAP.is_dir():
    MOCAP = Path("/work/shared/mocap")

# ---------------------------------------------------------------------------
# fixtures: a tiny clip in DeepMimic format
# ---------------------------------------------------------------------------

_R = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # Y-up -> Z-up
_HINGE_SIGN = {"right_knee": -1.0, "left_knee": -1.0, "right_elbow": 1.0, "left_elbow": 1.0}


def write_deepmimic(path: Path, qpos: np.ndarray, fps: float) -> Path:
    """Write our ``(T, nq)`` qpos as a DeepMimic ``.txt`` (the inverse of load_deepmimic)."""
    s = HumanoidConfig().scale / DEEPMIMIC_SCALE
    frames = []
    for q in qpos:
        x, y, z = q[0:3] / s
        row = [1.0 / fps, x, z, -y]
        row += list(quat.mul(quat.mul(quat.inv(_R), q[3:7]), _R))
        for name, n in DEEPMIMIC_JOINTS:
            j = skeleton.JOINT_BY_NAME[name]
            if n == 4:
                qj = q[j.qpos_adr : j.qpos_adr + 4]
                row += list(quat.mul(quat.mul(quat.inv(_R), qj), _R))
            else:
                row.append(_HINGE_SIGN[name] * q[j.qpos_adr])
        frames.append([float(v) for v in row])
    path.write_text(json.dumps({"Loop": "none", "Frames": frames}))
    return path


def _set(q: np.ndarray, joint: str, value) -> None:
    j = skeleton.JOINT_BY_NAME[joint]
    if j.kind == skeleton.BALL:
        q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec(value)
    else:
        q[j.qpos_adr] = value


def leg_lift_qpos(T: int = 45) -> np.ndarray:
    """Stand on the left foot, lift the right leg and put it back; arms, chest, neck move.

    Both feet start and end flat on the floor (the zero pose's soles are at 0).
    """
    q = np.repeat(zero_pose_qpos()[None], T, axis=0)
    for t in range(T):
        s = t / (T - 1)
        lift = np.sin(np.pi * np.clip((s - 0.25) / 0.5, 0, 1)) ** 2
        w = np.sin(2 * np.pi * s)
        # thigh forward by a, knee bent by 2a, foot kept flat: a vertical lift
        _set(q[t], "right_hip", [0.0, -0.6 * lift, 0.0])
        _set(q[t], "right_knee", 1.2 * lift)
        _set(q[t], "right_ankle", [0.0, -0.6 * lift, 0.0])
        _set(q[t], "right_shoulder", [0.0, -0.5 * w, 0.0])
        _set(q[t], "left_shoulder", [0.2 * w, 0.5 * w, 0.0])
        _set(q[t], "right_elbow", 0.4 + 0.3 * w)
        _set(q[t], "left_elbow", 0.4 - 0.3 * w)
        _set(q[t], "chest", [0.0, 0.1 * w, 0.2 * w])
        _set(q[t], "neck", [0.0, 0.0, 0.3 * w])
    return q


@pytest.fixture(scope="module")
def leg_lift_clip(tmp_path_factory) -> MotionClip:
    p = write_deepmimic(tmp_path_factory.mktemp("clips") / "leg_lift.txt", leg_lift_qpos(), 30.0)
    return load_deepmimic(p)


def track_from_clip(clip: MotionClip, *, rotations: bool = False) -> KeypointTrack:
    """A synthetic source: our own sites, by forward kinematics."""
    kin = forward_kinematics(clip)
    names = SITE_NAMES
    R = None
    if rotations:
        body = {
            "root": "pelvis",
            "chest": "torso",
            "neck": "head",
            "head": "head",
            "head_top": "head",
        }
        part = {
            "hip": "thigh",
            "knee": "shin",
            "ankle": "foot",
            "toe": "foot",
            "heel": "foot",
            "shoulder": "upper_arm",
            "elbow": "forearm",
            "wrist": "hand",
        }
        for s in names:
            if s not in body:
                side, p = s.split("_", 1)
                body[s] = f"{side}_{part[p]}"
        R = np.stack([kin.body_rotation(body[s]) for s in names], axis=1)
    return KeypointTrack(
        names=names, positions=kin.sites(names), fps=clip.fps, rotations=R, source="synthetic"
    )


# ---------------------------------------------------------------------------
# the DeepMimic writer round-trips (so the fixture means what it says)
# ---------------------------------------------------------------------------


def test_fixture_round_trips(leg_lift_clip):
    q = leg_lift_qpos()
    np.testing.assert_allclose(leg_lift_clip.qpos[:, 0:3], q[:, 0:3], atol=1e-9)
    np.testing.assert_allclose(
        leg_lift_clip.joint("right_knee"), q[:, skeleton.JOINT_BY_NAME["right_knee"].qpos_adr]
    )
    kin = forward_kinematics(leg_lift_clip)
    np.testing.assert_allclose(kin.sole_height[:, 1], 0.0, atol=1e-9)  # left foot planted
    assert kin.sole_height[:, 0].max() > 0.12  # right foot lifted


# ---------------------------------------------------------------------------
# contact detection
# ---------------------------------------------------------------------------


def _stepping_foot(fps: float = 60.0):
    """Planted [0, 30), swing [30, 60), planted [60, 90) 0.8 m further, on the floor."""
    T = 90
    p = np.zeros((T, 3))
    for t in range(30, 60):
        s = (t - 29) / 31
        p[t] = [0.8 * s, 0.0, 0.15 * np.sin(np.pi * s)]
    p[60:] = [0.8, 0.0, 0.0]
    p[:, 2] += 0.004  # a sole a little above the floor
    return p


def test_detect_segments_on_a_stepping_foot():
    fps = 60.0
    p = _stepping_foot(fps)
    v = np.gradient(p, 1 / fps, axis=0)
    segs = detect_segments(p[:, 2], v, fps=fps)
    assert len(segs) == 2
    (a0, b0), (a1, b1) = segs
    assert a0 == 0 and 28 <= b0 <= 31
    assert 59 <= a1 <= 62 and b1 == 90


def test_flickers_are_dropped_and_short_gaps_closed():
    fps = 60.0
    p = _stepping_foot(fps)
    p[15, 0] += 0.03  # a one-frame marker glitch in a planted phase
    p[45, 2] = 0.01  # the swing foot dips to the floor for one frame
    v = np.gradient(p, 1 / fps, axis=0)
    segs = detect_segments(p[:, 2], v, fps=fps)
    assert len(segs) == 2 and segs[0][0] == 0 and segs[0][1] >= 28


def test_raised_surface_and_obstacle_tops():
    fps = 60.0
    p = _stepping_foot(fps)
    p[60:, 2] += 0.45  # the second step lands on a bench
    p[30:60, 2] += 0.45 * np.linspace(0, 1, 30)
    pts = p[:, None, :]
    c = detect_contacts([pts], bodies=["right_foot"], fps=fps)
    assert [s.start for s in c.segments] == [0, c.segments[1].start]
    assert c.segments[0].surface == 0.0  # snapped to the floor
    assert c.segments[1].surface == pytest.approx(0.454, abs=0.01)
    # with the bench given, its top is the surface
    box = SurfaceBox(center=(0.8, 0.0, 0.225), size=(0.4, 0.6, 0.45))
    c = detect_contacts([pts], bodies=["right_foot"], fps=fps, obstacles=[box])
    assert c.segments[1].surface == pytest.approx(0.45)
    m = c.masks()
    assert m.shape == (90, 1) and m[:25].all() and not m[40:50].any()
    assert np.isnan(c.surface("right_foot")[45]) and c.surface("right_foot")[80] == 0.45


def test_hands_resting_mid_air_are_not_contacts_without_obstacles():
    fps = 30.0
    p = np.zeros((30, 1, 3))
    p[:, 0] = [0.0, 0.2, 0.8]  # a hand at rest at hip height (an arm swinging back)
    c = detect_contacts([p], bodies=["right_hand"], fps=fps)
    assert c.segments == ()
    c = detect_contacts([p[..., :]], bodies=["right_foot"], fps=fps)
    assert len(c.segments) == 1 and c.segments[0].surface == pytest.approx(0.8)
    box = SurfaceBox(center=(0.0, 0.2, 0.4), size=(0.5, 0.5, 0.8))
    c = detect_contacts([p], bodies=["right_hand"], fps=fps, obstacles=[box])
    assert len(c.segments) == 1 and c.segments[0].surface == pytest.approx(0.8)


def test_contact_config_is_checked():
    with pytest.raises(ValueError):
        ContactConfig(height=0.1, height_exit=0.05)
    with pytest.raises(ValueError):
        ContactConfig(speed=-1.0)


def test_contacts_of_the_leg_lift(leg_lift_clip):
    c = clip_contacts(leg_lift_clip)
    left = c.of("left_foot")
    assert len(left) == 1 and left[0].start == 0 and left[0].end == leg_lift_clip.n_frames
    right = c.of("right_foot")
    assert len(right) == 2 and right[0].start == 0 and right[1].end == leg_lift_clip.n_frames
    assert (
        right[0].end < 0.4 * leg_lift_clip.n_frames < 0.6 * leg_lift_clip.n_frames < right[1].start
    )
    assert all(s.surface == 0.0 for s in c.segments)
    assert not c.of("right_hand") and not c.of("left_hand")
    # the synthetic track sees the same contacts
    ct = track_contacts(track_from_clip(leg_lift_clip))
    assert [(s.body, s.start, s.end) for s in ct.of("right_foot")] == [
        (s.body, s.start, s.end) for s in right
    ]


# ---------------------------------------------------------------------------
# retargeting a synthetic track
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("rotations", [False, True])
def test_retarget_recovers_feet_and_hands(leg_lift_clip, rotations):
    track = track_from_clip(leg_lift_clip, rotations=rotations)
    t0 = time.perf_counter()
    res = retarget_track_result(track)
    seconds = time.perf_counter() - t0
    clip = res.clip
    assert clip.n_frames == leg_lift_clip.n_frames and clip.fps == pytest.approx(30.0, rel=1e-3)
    kin = forward_kinematics(clip)
    for s in ("right_ankle", "left_ankle", "right_toe", "left_heel", "right_wrist", "left_wrist"):
        err = np.linalg.norm(kin.site(s) - track.position(s), axis=1)
        assert err.max() < 0.02, (s, err.max())
        assert err.mean() < 0.01, (s, err.mean())
    root = np.linalg.norm(kin.site("root") - track.position("root"), axis=1)
    assert root.max() < 0.02
    # knees and elbows stay within their hinge limits
    for j in ("right_knee", "left_knee", "right_elbow", "left_elbow"):
        a = clip.joint(j)
        assert a.min() >= -1e-6 and a.max() <= np.deg2rad(160) + 1e-6
    # the contacts travel with the clip
    assert clip.meta["contacts"] and {d["body"] for d in clip.meta["contacts"]} >= set(FEET)
    # well under 10 ms of IK per frame (all passes), with room for a busy machine
    assert seconds / res.ik_frames < 0.015


def test_retarget_resamples_120_fps_to_60(leg_lift_clip):
    fine = leg_lift_clip.resample(120.0)
    track = track_from_clip(fine)
    clip = retarget_track(track)
    assert clip.fps == pytest.approx(60.0, rel=1e-3)
    assert clip.duration == pytest.approx(fine.duration, abs=1e-9)
    r = resample_track(track, 60.0)
    assert r.n_frames == clip.n_frames


def test_outlier_keypoints_are_ignored(leg_lift_clip):
    track = track_from_clip(leg_lift_clip)
    pos = np.array(track.positions)
    k = track.index("right_knee")
    pos[20:23, k] += [-0.8, -0.4, -0.3]  # a swapped marker for three frames
    bad = KeypointTrack(names=track.names, positions=pos, fps=track.fps, source="glitch")
    out = keypoint_outliers(bad)
    assert out[20:23, k].all() and out.sum() == 3
    clip = retarget_track(bad)
    kin = forward_kinematics(clip)
    err = np.linalg.norm(kin.site("right_ankle") - track.position("right_ankle"), axis=1)
    assert err.max() < 0.03
    assert clip.meta["fit_notes"]["outliers"]["right_knee"] == [20, 21, 22]


# ---------------------------------------------------------------------------
# foot pinning
# ---------------------------------------------------------------------------


def _sinking_skating_clip(
    base: MotionClip, *, sink: float = 0.04, drift: float = 0.2
) -> MotionClip:
    """The leg lift, 4 cm into the floor and sliding forward 0.2 m (0.13 m/s)."""
    q = np.array(base.qpos)
    q[:, 2] -= sink
    q[:, 0] += np.linspace(0.0, drift, len(q))
    return base.replace(qpos=q, name="sinking")


def test_cleanup_pins_sinking_skating_feet(leg_lift_clip):
    bad = _sinking_skating_clip(leg_lift_clip)
    res = cleanup_clip_result(bad)
    src, ret = res.errors(which="source"), res.errors()
    assert src.n_frames == ret.n_frames > 40
    assert src.height_max == pytest.approx(0.04, abs=0.005)  # measured on the source
    assert ret.height_max < 0.03 and ret.height_mean < 0.005
    assert ret.skate_mean <= src.skate_mean
    assert ret.skate_mean < 0.02  # pinned: the source slides at 0.13 m/s
    # the vertical shift that lifts the body out of the floor is smooth
    dz = res.clip.qpos[:, 2] - bad.qpos[:, 2]
    assert 0.03 < dz.min() and dz.max() < 0.05
    assert np.abs(np.diff(dz)).max() < 0.005  # no pops


def test_cleanup_keeps_a_clean_clip(leg_lift_clip):
    clean = cleanup_clip(leg_lift_clip)
    a = forward_kinematics(leg_lift_clip)
    b = forward_kinematics(clean)
    err = np.linalg.norm(a.site_pos - b.site_pos, axis=2)
    # only the lifting foot's first frame off the floor (1.3 cm up, still
    # slow enough to count as planted) is put down, which swings the knee
    leg = [a.site_names.index(f"right_{p}") for p in ("knee", "ankle", "toe", "heel")]
    rest = [i for i in range(len(a.site_names)) if i not in leg]
    assert err[:, rest].max() < 0.01
    assert err[:, leg[1:]].max() < 0.015
    assert clean.meta["contacts"]


def test_cleanup_on_a_raised_surface(leg_lift_clip):
    q = np.array(leg_lift_clip.qpos)
    q[:, 2] += 0.3  # standing on a 0.3 m box
    res = cleanup_clip_result(leg_lift_clip.replace(qpos=q))
    left = res.contacts.of("left_foot")
    assert len(left) == 1 and left[0].surface == pytest.approx(0.3, abs=1e-6)
    assert res.errors().height_max < 0.005


def test_retarget_pins_a_floating_source(leg_lift_clip):
    track = track_from_clip(_sinking_skating_clip(leg_lift_clip, sink=-0.03, drift=0.0))
    res = retarget_track_result(track)
    src, ret = res.errors(which="source"), res.errors()
    assert 0.03 <= src.height_max < 0.05  # floating, and lifting off
    assert ret.height_max < 0.005 and ret.skate_mean <= src.skate_mean + 1e-9


def test_retarget_config_is_checked():
    with pytest.raises(ValueError):
        RetargetConfig(max_fps=0)
    with pytest.raises(ValueError):
        RetargetConfig(position_costs={"root": -1.0})


def test_contact_errors_report_sinking():
    kin = forward_kinematics(np.repeat(zero_pose_qpos()[None], 10, axis=0), fps=30.0)
    c = clip_contacts(kin)
    e = contact_errors(c, kinematics_points(kin, FEET))
    assert e.n_frames == 20 and e.height_max < 1e-9 and e.skate_mean < 1e-9


# ---------------------------------------------------------------------------
# the loader
# ---------------------------------------------------------------------------


def test_load_clip_formats(tmp_path, leg_lift_clip):
    dm = write_deepmimic(tmp_path / "lift.txt", leg_lift_qpos(), 30.0)
    clip = load_clip(dm)
    assert clip.n_frames == 45 and clip.meta["contacts"]
    saved = tmp_path / "saved.npz"
    clip.save(saved)
    again = load_clip(saved)
    np.testing.assert_allclose(again.qpos, clip.qpos)
    assert resolve(saved).kind == "clip_npz" and resolve(dm).kind == "deepmimic"


def test_load_clip_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.bvh"
    with pytest.raises(InputError, match="nope.bvh"):
        load_clip(missing)
    odd = tmp_path / "clip.fbx"
    odd.write_text("x")
    with pytest.raises(InputError, match="clip.fbx") as e:
        load_clip(odd)
    assert "accepted" in str(e.value) and ".bvh" in str(e.value)
    npz = tmp_path / "other.npz"
    np.savez(npz, foo=np.zeros(3))
    with pytest.raises(InputError, match="other.npz"):
        load_clip(npz)
    with pytest.raises(InputError, match=r"lift\.txt"):
        dm = tmp_path / "lift.txt"
        dm.write_text('{"Frames": []}')
        load_clip(f"{dm}:sv01")


def test_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("TERRAIN_RUNNER_CACHE_DIR", str(tmp_path / "cache"))
    dm = write_deepmimic(tmp_path / "lift.txt", leg_lift_qpos(20), 30.0)
    a = load_clip(dm, cache=True)
    files = os.listdir(tmp_path / "cache")
    assert len(files) == 1
    b = load_clip(dm, cache=True)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    assert b.meta["contacts"] == a.meta["contacts"]


# ---------------------------------------------------------------------------
# the real clips (skipped without shared/mocap)
# ---------------------------------------------------------------------------

needs_mocap = pytest.mark.skipif(not MOCAP.is_dir(), reason="shared/mocap is absent")


@needs_mocap
def test_deepmimic_run_feet_are_pinned():
    res = cleanup_clip_result(load_deepmimic(MOCAP / "deepmimic" / "humanoid3d_run.txt"))
    src, ret = res.errors(which="source"), res.errors()
    assert src.height_max > 0.05  # DeepMimic's soles sink into the floor
    assert ret.height_max < 0.03 and ret.skate_mean <= src.skate_mean


@needs_mocap
def test_a_bvh_clip_retargets():
    pytest.importorskip("terrain_runner.motion.bvh")
    path = MOCAP / "cmu" / "127_08_run.bvh"
    if not path.is_file():
        pytest.skip("no CMU run clip")
    from terrain_runner.motion.load import load_clip_result

    res = load_clip_result(path)
    src, ret = res.errors(which="source"), res.errors()
    assert res.clip.fps == pytest.approx(60.0, rel=1e-3)
    assert ret.n_frames > 20 and ret.height_max < 0.03 and ret.skate_mean <= src.skate_mean
    assert res.clip.mean_speed() > 4.0
