"""BVH parser, forward kinematics, error messages, joint maps and tracks.

Small BVH texts written here test parsing and FK against hand-computed
positions; the real clips in ``../shared/mocap`` (skipped when absent) are
checked for what a person would look at: height, feet on the floor, facing
+x, moving forward, and the speeds that ``../shared/mocap/README.md`` states.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from terrain_runner.errors import ClipError, InputError
from terrain_runner.motion.bvh import (
    JOINT_MAPS,
    BvhClip,
    detect_joint_map,
    load_bvh_track,
    read_bvh,
)
from terrain_runner.motion.keypoints import SITE_NAMES, KeypointTrack

REPO = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("TERRAIN_RUNNER_MOCAP", REPO.parent / "shared" / "mocap"))
needs_mocap = pytest.mark.skipif(
    not (MOCAP / "sfu").is_dir() or not (MOCAP / "cmu").is_dir(),
    reason=f"no mocap clips at {MOCAP}",
)

# ---------------------------------------------------------------------------
# A 5-joint skeleton (line numbers matter: the error tests refer to them)
# ---------------------------------------------------------------------------

HIERARCHY_5 = """\
HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT LeftUpLeg
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT LeftLeg
\t\t{
\t\t\tOFFSET 0 -4 0
\t\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 -4 0
\t\t\t}
\t\t}
\t}
\tJOINT Spine
\t{
\t\tOFFSET 0 2 0
\t\tCHANNELS 3 Yrotation Xrotation Zrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 3 0
\t\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 1 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0083333
"""
# Frame lines are 38, 39, 40. Columns: Hips 0-5, LeftUpLeg 6-8, LeftLeg 9-11,
# Spine 12-14, Head 15-17.
N_CH = 18


def _frames_5() -> list[list[float]]:
    f0 = [1, 2, 3] + [0] * 15  # root moved to (1, 2, 3)
    f1 = [0, 0, 0, 0, 0, 90] + [0] * 12  # root Yrotation 90
    f2 = [0] * 18
    f2[7] = 90  # LeftUpLeg Xrotation 90 (its channels are Z X Y)
    f2[15], f2[16] = 90, 90  # Head Zrotation 90, Yrotation 90
    return [f0, f1, f2]


def _text(frames, hierarchy=HIERARCHY_5) -> str:
    return hierarchy + "".join(" ".join(f"{v:g}" for v in fr) + "\n" for fr in frames)


def _write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _lines(text: str) -> list[str]:
    return text.splitlines()


def _error(tmp_path: Path, text: str) -> ClipError:
    with pytest.raises(ClipError) as e:
        read_bvh(_write(tmp_path, text))
    return e.value


# ---------------------------------------------------------------------------
# Parsing and forward kinematics
# ---------------------------------------------------------------------------


def test_parse_small_skeleton(tmp_path):
    clip = read_bvh(_write(tmp_path, _text(_frames_5())))
    assert isinstance(clip, BvhClip)
    assert clip.names == (
        "Hips",
        "LeftUpLeg",
        "LeftLeg",
        "LeftLeg_End",
        "Spine",
        "Head",
        "Head_End",
    )
    assert clip.joint_names == ("Hips", "LeftUpLeg", "LeftLeg", "Spine", "Head")
    assert clip.parents.tolist() == [-1, 0, 1, 2, 0, 4, 5]
    assert clip.end_site.tolist() == [False, False, False, True, False, False, True]
    assert clip.channels[0] == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Xrotation",
        "Yrotation",
    )
    assert clip.channels[3] == ()
    np.testing.assert_allclose(clip.offsets[2], [0, -4, 0])
    assert clip.frames.shape == (3, N_CH)
    assert clip.frame_time == pytest.approx(0.0083333)
    assert clip.fps == 120.0  # 1/0.0083333 snapped to the integer rate
    assert clip.duration == pytest.approx(2 / 120)
    assert clip.lines[1] == 6  # LeftUpLeg declared on line 6


def test_forward_kinematics_hand_computed(tmp_path):
    pos, rot = read_bvh(_write(tmp_path, _text(_frames_5()))).forward_kinematics()
    order = ("Hips", "LeftUpLeg", "LeftLeg", "LeftLeg_End", "Spine", "Head", "Head_End")
    # frame 0: the rest pose moved to (1, 2, 3)
    expect0 = [(1, 2, 3), (2, 2, 3), (2, -2, 3), (2, -6, 3), (1, 4, 3), (1, 7, 3), (1, 8, 3)]
    # frame 1: root turned +90 deg about y (x -> -z)
    expect1 = [(0, 0, 0), (0, 0, -1), (0, -4, -1), (0, -8, -1), (0, 2, 0), (0, 5, 0), (0, 6, 0)]
    # frame 2: thigh +90 about x (down -> -z); head Rz(90) @ Ry(90): up -> -x
    expect2 = [(0, 0, 0), (1, 0, 0), (1, 0, -4), (1, 0, -8), (0, 2, 0), (0, 5, 0), (-1, 5, 0)]
    for f, expect in enumerate((expect0, expect1, expect2)):
        for name, e in zip(order, expect, strict=True):
            np.testing.assert_allclose(pos[f, order.index(name)], e, atol=1e-9, err_msg=name)
    # world rotations: end sites share their parent's
    np.testing.assert_allclose(rot[:, 3], rot[:, 2])
    np.testing.assert_allclose(
        rot[1, 0], Rotation.from_euler("y", 90, degrees=True).as_matrix(), atol=1e-12
    )


def test_channel_order_matters(tmp_path):
    """Listing Yrotation before Zrotation composes Ry @ Rz instead of Rz @ Ry."""
    h = HIERARCHY_5.replace(
        "CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Yrotation Zrotation Xrotation"
    )
    pos = read_bvh(_write(tmp_path, _text(_frames_5(), h))).world_positions()
    np.testing.assert_allclose(pos[2, 6], [0, 5, 1], atol=1e-9)  # Ry(90) Rz(90) (0,1,0) = +z


def test_position_channel_order(tmp_path):
    h = HIERARCHY_5.replace(
        "CHANNELS 6 Xposition Yposition Zposition", "CHANNELS 6 Zposition Xposition Yposition"
    )
    frames = _frames_5()
    frames[0][:3] = [3, 1, 2]  # Z X Y
    pos = read_bvh(_write(tmp_path, _text(frames, h))).world_positions()
    np.testing.assert_allclose(pos[0, 0], [1, 2, 3])


def test_local_rotations_match_scipy_euler(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.uniform(-180, 180, size=(3, N_CH))
    clip = read_bvh(_write(tmp_path, _text(frames.round(4))))
    _, rots = clip.local_transforms()
    orders = {"Hips": "ZXY", "LeftUpLeg": "ZXY", "LeftLeg": "XYZ", "Spine": "YXZ", "Head": "ZYX"}
    cols = clip.channel_columns()
    for name, seq in orders.items():
        j = clip.index(name)
        ang = clip.frames[:, cols[j][-3:]]
        expect = Rotation.from_euler(seq, ang, degrees=True).as_matrix()  # intrinsic
        np.testing.assert_allclose(rots[:, j], expect, atol=1e-12, err_msg=name)


def test_crlf_and_blank_lines(tmp_path):
    text = _text(_frames_5()).replace("\n", "\r\n") + "\r\n\r\n"
    clip = read_bvh(_write(tmp_path, text))
    assert clip.n_frames == 3


def test_rest_positions(tmp_path):
    rest = read_bvh(_write(tmp_path, _text(_frames_5()))).rest_positions()
    np.testing.assert_allclose(rest[3], [1, -8, 0])
    np.testing.assert_allclose(rest[6], [0, 6, 0])


# ---------------------------------------------------------------------------
# Errors: each names the file, the line and what was expected
# ---------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_bvh(tmp_path / "nope.bvh")
    with pytest.raises(InputError, match="no such file"):
        load_bvh_track(tmp_path / "nope.bvh")


def test_truncated_frames(tmp_path):
    text = _text(_frames_5()).replace("Frames: 3", "Frames: 5")
    e = _error(tmp_path, text)
    assert e.line == 36  # the Frames: line
    assert "'Frames: 5' but the file ends after 3 frame lines (line 40): truncated?" in str(e)
    assert str(e).startswith(str(tmp_path / "clip.bvh") + ":36: ")


def test_truncated_mid_hierarchy(tmp_path):
    text = "\n".join(_lines(HIERARCHY_5)[:12]) + "\n"  # cut after LeftLeg's OFFSET
    e = _error(tmp_path, text)
    assert e.line == 12
    assert "file ends inside joint 'LeftLeg' (line 10)" in e.message
    assert "expecting OFFSET, CHANNELS, JOINT, End Site or '}'" in e.message
    assert "truncated?" in e.message


def test_truncated_mid_offset(tmp_path):
    lines = _lines(HIERARCHY_5)[:12]
    lines[-1] = "\t\t\tOFFSET 0 -4"
    e = _error(tmp_path, "\n".join(lines))
    assert e.line == 12
    assert "while expecting 3 numbers after OFFSET" in e.message


def test_truncated_after_motion(tmp_path):
    text = "\n".join(_lines(HIERARCHY_5)[:35]) + "\n"
    e = _error(tmp_path, text)
    assert e.line == 35
    assert "expecting 'Frames: N' after MOTION (truncated?)" in e.message


def test_frame_with_wrong_value_count(tmp_path):
    frames = _frames_5()
    frames[1] = frames[1][:-1]
    e = _error(tmp_path, _text(frames))
    assert e.line == 39
    assert "frame 1 has 17 values, expected 18" in e.message
    assert ":39: frame 1 has 17 values, expected 18" in str(e)


def test_last_frame_cut_short(tmp_path):
    text = _text(_frames_5())
    text = text[: text.rstrip().rfind(" ")] + "\n"  # drop the last value
    e = _error(tmp_path, text)
    assert e.line == 40
    assert "frame 2 has 17 values, expected 18" in e.message
    assert "(truncated?)" in e.message


def test_non_numeric_value(tmp_path):
    lines = _lines(_text(_frames_5()))
    vals = lines[37].split()
    vals[4] = "abc"
    lines[37] = " ".join(vals)
    e = _error(tmp_path, "\n".join(lines))
    assert e.line == 38
    assert "frame 0 value 5 of 18 ('abc') is not a number" in e.message


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf"])
def test_nan_value(tmp_path, bad):
    lines = _lines(_text(_frames_5()))
    vals = lines[39].split()
    vals[6] = bad
    lines[39] = " ".join(vals)
    e = _error(tmp_path, "\n".join(lines))
    assert e.line == 40
    assert f"frame 2 value 7 of 18 is {bad!r}, expected a finite number" in e.message


def test_more_frames_than_declared(tmp_path):
    e = _error(tmp_path, _text(_frames_5()).replace("Frames: 3", "Frames: 2"))
    assert e.line == 40
    assert "more frame lines than the 2 declared by 'Frames:' on line 36" in e.message


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        (
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation Wrotation Yrotation",
            9,
            "joint 'LeftUpLeg' (line 6): unknown channel 'Wrotation' (channel 2 of 3); expected "
            "Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation",
        ),
        (
            "OFFSET 1 0 0",
            "OFFSET 1 x 0",
            8,
            "OFFSET of joint 'LeftUpLeg' (line 6) needs 3 numbers, found 'x'",
        ),
        ("JOINT Head", "JOINT Spine", 24, "joint name 'Spine' is used twice (first on line 20)"),
        (
            "JOINT Head",
            "JIONT Head",
            24,
            "expected OFFSET, CHANNELS, JOINT, End Site or '}' in joint 'Spine' (line 20), found 'JIONT'",
        ),
        ("Frames: 3", "Frames: three", 36, "'Frames:' needs a whole number, found 'three'"),
        ("Frames: 3", "Frames: 0", 36, "a clip needs at least 1 frame"),
        ("Frame Time: 0.0083333", "Frame Time: 0", 37, "'Frame Time: 0' must be a positive number"),
        (
            "Frame Time: 0.0083333",
            "FrameRate 120",
            37,
            "expected 'Frame Time: seconds', found 'FrameRate 120'",
        ),
        (
            "HIERARCHY\n",
            "HIERARCHIE\n",
            1,
            "expected 'HIERARCHY' at the start of a BVH file, found 'HIERARCHIE'",
        ),
        (
            "CHANNELS 3 Xrotation Yrotation Zrotation",
            "CHANNELS 7 Xrotation Yrotation Zrotation",
            13,
            "declares 7, expected 0 to 6",
        ),
    ],
)
def test_hierarchy_errors(tmp_path, old, new, line, message):
    h = HIERARCHY_5.replace(old, new, 1)
    assert h != HIERARCHY_5
    e = _error(tmp_path, _text(_frames_5(), h))
    assert e.line == line, str(e)
    assert message in e.message


def test_errors_are_clip_errors_not_tracebacks(tmp_path):
    """Garbage of every kind gives a ClipError, never an IndexError/ValueError."""
    text = _text(_frames_5())
    for cut in range(0, len(text), 37):
        try:
            read_bvh(_write(tmp_path, text[:cut]))
        except ClipError:
            pass


# ---------------------------------------------------------------------------
# Joint maps
# ---------------------------------------------------------------------------

SFU_NAMES = (
    "Hips LeftUpLeg LeftLeg LeftFoot LeftToeBase LeftToeBase_End RightUpLeg RightLeg "
    "RightFoot RightToeBase RightToeBase_End Spine Spine1 Neck Head Head_End LeftShoulder "
    "LeftArm LeftForeArm LeftHand LeftHandThumb L_Wrist_End RightShoulder RightArm "
    "RightForeArm RightHand RightHandThumb R_Wrist_End"
).split()
CMU_NAMES = (
    "Hips LHipJoint LeftHip LeftKnee LeftAnkle LeftToe LeftToe_End RHipJoint RightHip "
    "RightKnee RightAnkle RightToe RightToe_End lowerback Chest Chest2 lowerneck Neck Head "
    "Head_End LeftCollar LeftShoulder LeftElbow LeftWrist lhand LFingers LThumb RightCollar "
    "RightShoulder RightElbow RightWrist rhand RFingers RThumb"
).split()
CMU_MB_NAMES = (
    "Hips LHipJoint LeftUpLeg LeftLeg LeftFoot LeftToeBase LeftToeBase_End RHipJoint "
    "RightUpLeg RightLeg RightFoot RightToeBase RightToeBase_End LowerBack Spine Spine1 Neck "
    "Neck1 Head Head_End LeftShoulder LeftArm LeftForeArm LeftHand LeftFingerBase "
    "RightShoulder RightArm RightForeArm RightHand RightFingerBase"
).split()


@pytest.mark.parametrize(
    ("names", "key"), [(SFU_NAMES, "sfu"), (CMU_NAMES, "cmu"), (CMU_MB_NAMES, "cmu_mb")]
)
def test_detect_joint_map(names, key):
    found, jmap = detect_joint_map(names)
    assert found == key
    assert set(jmap) <= set(SITE_NAMES)


def test_detect_joint_map_with_namespace():
    found, _ = detect_joint_map([f"mixamorig:{n}" for n in SFU_NAMES])
    assert found == "sfu"


def test_no_joint_map_fits(tmp_path):
    p = _write(tmp_path, _text(_frames_5()))
    with pytest.raises(ClipError) as e:
        load_bvh_track(p)
    msg = e.value.message
    assert msg.startswith(
        "no built-in joint map fits its 7 joints (Hips, LeftUpLeg, LeftLeg, LeftLeg_End, Spine, "
        "... and 2 more); the closest, 'cmu_mb', lacks 'LHipJoint' and 13 more."
    )
    assert "Rename the joints" in msg and "load_bvh_track(FILE, joint_map=" in msg
    assert len(msg) < 400 and "\n" not in msg
    assert e.value.path == str(p)


# ---------------------------------------------------------------------------
# A full SFU-named skeleton, in inches, built here
# ---------------------------------------------------------------------------

ROT = ("Zrotation", "Xrotation", "Yrotation")


def _n(name, offset, children=(), end=None, channels=ROT):
    return {"name": name, "offset": offset, "children": list(children), "end": end, "ch": channels}


def _side(prefix: str, sign: float):
    leg = _n(
        f"{prefix}UpLeg",
        (sign * 3.5, 0, 0),
        [
            _n(
                f"{prefix}Leg",
                (0, -17, 0),
                [
                    _n(
                        f"{prefix}Foot",
                        (0, -16, 0),
                        [_n(f"{prefix}ToeBase", (0, -2, 5.25), end=(0, 0, 2))],
                    )
                ],
            )
        ],
    )
    arm = _n(
        f"{prefix}Shoulder",
        (0, 8, 0),
        [
            _n(
                f"{prefix}Arm",
                (sign * 6, 0, 0),
                [
                    _n(
                        f"{prefix}ForeArm",
                        (sign * 11, 0, 0),
                        [_n(f"{prefix}Hand", (sign * 10, 0, 0), end=(sign * 3, 0, 0))],
                    )
                ],
            )
        ],
    )
    return leg, arm


def sfu_like_skeleton(rename=None):
    """Hips at the midpoint of the hips; rest pose T-pose, facing +Z; 66 in tall.

    Height = head_top rise (4 + 8 + 8 + 6 + 5 = 31) + thigh 17 + shin 16 +
    ankle over toe 2 = 66 in = 1.6764 m.
    """
    ll, la = _side("Left", 1.0)
    rl, ra = _side("Right", -1.0)
    head = _n("Neck", (0, 8, 0), [_n("Head", (0, 6, 0), end=(0, 5, 0))])
    spine = _n("Spine", (0, 4, 0), [_n("Spine1", (0, 8, 0), [head, la, ra])])
    root = _n(
        "Hips",
        (0, 0, 0),
        [ll, rl, spine],
        channels=("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
    )
    if rename:

        def ren(n):
            n["name"] = rename(n["name"])
            for c in n["children"]:
                ren(c)

        ren(root)
    return root


def _emit(node, depth, out, kw="JOINT"):
    t = "\t" * depth
    out.append(f"{t}{kw} {node['name']}")
    out.append(f"{t}{{")
    out.append(f"{t}\tOFFSET {' '.join(f'{v:g}' for v in node['offset'])}")
    out.append(f"{t}\tCHANNELS {len(node['ch'])} {' '.join(node['ch'])}")
    for c in node["children"]:
        _emit(c, depth + 1, out)
    if node["end"] is not None:
        out += [
            f"{t}\tEnd Site",
            f"{t}\t{{",
            f"{t}\t\tOFFSET {' '.join(f'{v:g}' for v in node['end'])}",
            f"{t}\t}}",
        ]
    out.append(f"{t}}}")


def _channel_count(node) -> int:
    return len(node["ch"]) + sum(_channel_count(c) for c in node["children"])


def _columns(node, out=None, col=0):
    out = {} if out is None else out
    out[node["name"]] = col
    col += len(node["ch"])
    for c in node["children"]:
        col = _columns(c, out, col)[1]
    return out, col


SPEED = 2.0  # m/s, along BVH +X
FPS = 120


def sfu_like_text(root, n_frames=25, swing=20.0, heading=90.0) -> str:
    """Frames of a straight walk at SPEED m/s facing BVH ``(sin h, 0, cos h)``."""
    out = ["HIERARCHY"]
    _emit(root, 0, out, kw="ROOT")
    nch = _channel_count(root)
    cols, _ = _columns(root)
    out += ["MOTION", f"Frames: {n_frames}", f"Frame Time: {1 / FPS:.7f}"]
    for k in range(n_frames):
        t = k / FPS
        v = np.zeros(nch)
        h = np.deg2rad(heading)
        v[0] = SPEED / 0.0254 * t * np.sin(h)  # inches
        v[1] = 35.0  # hips over the toes: legs straight, toes at y = 0
        v[2] = SPEED / 0.0254 * t * np.cos(h)
        v[5] = heading  # Yrotation: turns the T-pose's +Z facing
        name = [n for n in cols if n.endswith("UpLeg")][0]  # the left thigh swings
        v[cols[name] + 1] = swing * np.sin(2 * np.pi * t / 0.2)
        out.append(" ".join(f"{x:.6f}" for x in v))
    return "\n".join(out) + "\n"


H_IN = 66.0
RS = 1.70 / (H_IN * 0.0254)


@pytest.fixture
def sfu_like(tmp_path):
    return _write(tmp_path, sfu_like_text(sfu_like_skeleton()), "sfu_like.bvh")


def test_track_sites_units_and_scale(sfu_like):
    tr = load_bvh_track(sfu_like)
    assert isinstance(tr, KeypointTrack)
    assert tr.names == SITE_NAMES  # every site, in SITE_NAMES order
    m = tr.meta
    assert m["joint_map_name"] == "sfu"
    assert m["unit"] == "inch" and m["metric_scale"] == pytest.approx(0.0254)
    assert m["source_height_m"] == pytest.approx(H_IN * 0.0254)
    assert m["retarget_scale"] == pytest.approx(RS)
    assert m["position_scale"] == pytest.approx(0.0254 * RS)
    assert m["leg_based_height_m"] == pytest.approx(
        (17 + 16 + 2) * 0.0254 * 1.70 / 0.92553, rel=1e-4
    )
    assert set(m["synthesized"]) == {"left_heel", "right_heel"}  # root = Hips joints' midpoint
    assert tr.fps == FPS and tr.n_frames == 25
    json.dumps(m)  # meta is JSON-serializable


def test_track_standing_height_feet_and_facing(sfu_like):
    tr = load_bvh_track(sfu_like)
    p0 = dict(zip(tr.names, tr.positions[0], strict=True))
    assert p0["head_top"][2] == pytest.approx(1.70, abs=1e-6)
    for s in ("left", "right"):
        assert p0[f"{s}_toe"][2] == pytest.approx(0.0, abs=1e-6)
        assert p0[f"{s}_heel"][2] == pytest.approx(0.0, abs=1e-6)
        # heel a third of ankle->toe behind the ankle
        np.testing.assert_allclose(
            p0[f"{s}_heel"][:2] - p0[f"{s}_ankle"][:2], [-5.25 / 3 * 0.0254 * RS, 0], atol=1e-9
        )
        assert p0[f"{s}_toe"][0] > p0[f"{s}_ankle"][0]  # toes point +x
    np.testing.assert_allclose(p0["root"], [0, 0, 35 * 0.0254 * RS], atol=1e-9)
    left = p0["left_hip"] - p0["right_hip"]
    np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-9)
    # BVH +X (where the root's Yrotation 90 turns the T-pose) is already our +x
    assert tr.meta["world_transform"]["yaw_rad"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("heading", [0.0, 30.0, -150.0])
def test_track_facing_detected(tmp_path, heading):
    """Whatever way the source faces, the track faces +x and moves along +x."""
    text = sfu_like_text(sfu_like_skeleton(), heading=heading)
    tr = load_bvh_track(_write(tmp_path, text))
    left = tr.position("left_hip")[0] - tr.position("right_hip")[0]
    np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-6)
    v = np.diff(tr.position("root"), axis=0) * tr.fps
    np.testing.assert_allclose(v[:, 0], SPEED * RS, rtol=1e-5)
    np.testing.assert_allclose(v[:, 1], 0, atol=1e-4)  # 6-decimal file values
    # BVH facing (sin h, 0, cos h) is, Z-up, (sin h, -cos h): its yaw is h - 90 deg
    yaw = np.rad2deg(tr.meta["world_transform"]["yaw_rad"])
    assert (yaw - (heading - 90) + 180) % 360 - 180 == pytest.approx(0, abs=1e-6)
    np.testing.assert_allclose(tr.rotations[0, tr.index("root")], np.eye(3), atol=1e-9)


def test_track_speed_scales_with_body(sfu_like):
    tr = load_bvh_track(sfu_like)
    v = np.diff(tr.position("root"), axis=0) * tr.fps
    np.testing.assert_allclose(v[:, 0], SPEED * RS, rtol=1e-5)
    np.testing.assert_allclose(v[:, 1:], 0, atol=1e-9)
    # metric speed = track speed / retarget scale
    assert v[:, 0].mean() / tr.meta["retarget_scale"] == pytest.approx(SPEED, rel=1e-5)


def test_track_rotations_in_our_body_convention(sfu_like):
    tr = load_bvh_track(sfu_like)
    R = tr.rotations
    assert R.shape == (tr.n_frames, len(tr.names), 3, 3)
    r0 = {n: R[0, i] for i, n in enumerate(tr.names)}
    for n in (
        "root",
        "chest",
        "neck",
        "head",
        "head_top",
        "left_hip",
        "left_knee",
        "left_ankle",
        "right_toe",
    ):
        np.testing.assert_allclose(r0[n], np.eye(3), atol=1e-9, err_msg=n)
    # T-pose: our hanging arm turned +90 deg (left) / -90 deg (right) about x
    for s, ang in (("left", 90), ("right", -90)):
        rx = Rotation.from_euler("x", ang, degrees=True).as_matrix()
        for part in ("shoulder", "elbow", "wrist"):
            np.testing.assert_allclose(r0[f"{s}_{part}"], rx, atol=1e-9)
    # over every frame: R_thigh @ (0, 0, -1) points from the hip to the knee
    d = tr.position("left_knee") - tr.position("left_hip")
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, tr.index("left_hip")] @ [0, 0, -1], d, atol=1e-9)
    assert np.ptp(d[:, 0]) > 0.3  # the thigh does swing


def test_track_resample(sfu_like):
    full = load_bvh_track(sfu_like)
    half = load_bvh_track(sfu_like, fps=60)
    assert half.fps == 60 and half.n_frames == 13
    np.testing.assert_allclose(half.positions, full.positions[::2], atol=1e-9)
    np.testing.assert_allclose(half.rotations, full.rotations[::2], atol=1e-9)
    assert half.meta["source_fps"] == 120
    odd = load_bvh_track(sfu_like, fps=50)
    assert odd.n_frames == 11  # 0.2 s at 50 fps
    np.testing.assert_allclose(odd.position("root")[-1, 0], SPEED * RS * 0.2, rtol=1e-6)


def test_track_namespace_prefix(tmp_path):
    root = sfu_like_skeleton(rename=lambda n: f"mixamorig:{n}")
    tr = load_bvh_track(_write(tmp_path, sfu_like_text(root)))
    assert tr.meta["joint_map_name"] == "sfu"
    assert tr.meta["joint_map"]["left_hip"] == "mixamorig:LeftUpLeg"


def test_track_custom_joint_map(tmp_path):
    root = sfu_like_skeleton(rename=lambda n: n.replace("Left", "L_").replace("Right", "R_"))
    p = _write(tmp_path, sfu_like_text(root))
    with pytest.raises(ClipError, match="no built-in joint map fits"):
        load_bvh_track(p)
    jmap = {
        "root": "Hips",
        "left_hip": "L_UpLeg",
        "left_knee": "L_Leg",
        "left_ankle": "L_Foot",
        "left_toe": "L_ToeBase",
        "right_hip": "R_UpLeg",
        "right_knee": "R_Leg",
        "right_ankle": "R_Foot",
        "right_toe": "R_ToeBase",
        "head_top": "Head_End",
    }
    tr = load_bvh_track(p, joint_map=jmap)
    assert tr.meta["joint_map_name"] == "custom"
    assert set(tr.names) == set(jmap) | {"left_heel", "right_heel"}
    assert tr.meta["source_height_m"] == pytest.approx(H_IN * 0.0254)
    assert "left_shoulder" in tr.meta["missing_sites"]


@pytest.mark.parametrize(
    ("jmap", "message"),
    [
        (
            {"left_hip": "L_Thigh"},
            "joint_map maps site 'left_hip' to joint 'L_Thigh', which is not in the skeleton of this file (26 joints and end sites: Hips, LeftUpLeg",
        ),
        (
            {"left_hips": "LeftUpLeg"},
            "joint_map has site 'left_hips', which is not one of our sites: root, chest",
        ),
        (
            {"left_hip": "LeftUpLeg"},
            "joint_map must map ['left_knee', 'left_ankle', 'right_hip', 'right_knee', 'right_ankle']",
        ),
    ],
)
def test_custom_joint_map_errors(sfu_like, jmap, message):
    with pytest.raises(ClipError) as e:
        load_bvh_track(sfu_like, joint_map=jmap)
    assert message in e.value.message


def test_unit_override_and_scale_by_legs(sfu_like):
    tr = load_bvh_track(sfu_like, unit=0.0254, scale_by="legs")
    leg_h = (17 + 16 + 2) * 0.0254 * 1.70 / 0.925536
    assert tr.meta["source_height_m"] == pytest.approx(leg_h, rel=1e-5)
    assert tr.meta["unit"] == "given"
    # legs-scaled: the straight-legged hips stand at our standing hip height
    assert tr.position("root")[0, 2] == pytest.approx(0.925536, rel=1e-5)


def test_implausible_height(tmp_path):
    root = sfu_like_skeleton()

    def grow(n):
        n["offset"] = tuple(1000 * v for v in n["offset"])
        n["end"] = None if n["end"] is None else tuple(1000 * v for v in n["end"])
        for c in n["children"]:
            grow(c)

    grow(root)
    p = _write(tmp_path, sfu_like_text(root))
    with pytest.raises(ClipError, match="cannot infer the length unit: the skeleton is 6.6e"):
        load_bvh_track(p)
    assert load_bvh_track(p, unit=0.0254e-3).meta["metric_scale"] == pytest.approx(0.0254e-3)


def test_ground_option(sfu_like):
    tr = load_bvh_track(sfu_like, ground=True)
    assert tr.meta["floor_estimate_m"] == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------------------
# The real clips
# ---------------------------------------------------------------------------

BVH_FILES = [
    "cmu/127_08_run.bvh",
    "cmu/127_24_run_dive_roll.bvh",
    "cmu/127_25_run_jump_over.bvh",
    "cmu/127_33_run_over_step.bvh",
    "sfu/0015_HopOverObstacle001.bvh",
    "sfu/0015_JumpOverObstacle001.bvh",
    "sfu/0017_ParkourRoll001.bvh",
    "sfu/0017_RunningOnBench001.bvh",
]
#: 127_33 starts mid-stride on a raised forefoot: its toe joints are 6.7 cm up.
NOT_FLAT_AT_START = {"cmu/127_33_run_over_step.bvh"}
_cache: dict[tuple, KeypointTrack] = {}


def real(name: str, **kw) -> KeypointTrack:
    key = (name, tuple(sorted(kw.items())))
    if key not in _cache:
        _cache[key] = load_bvh_track(MOCAP / name, **kw)
    return _cache[key]


def metric_speed(tr: KeypointTrack, window_s: float = 0.25) -> np.ndarray:
    """Horizontal root speed (m/s at source scale), centred differences over a window."""
    r = tr.position("root")[:, :2] / tr.meta["retarget_scale"]
    w = max(1, int(round(window_s * tr.fps / 2)))
    sp = np.full(tr.n_frames, np.nan)
    sp[w:-w] = np.linalg.norm(r[2 * w :] - r[: -2 * w], axis=1) * tr.fps / (2 * w)
    return sp


def lowest_foot(tr: KeypointTrack) -> np.ndarray:
    idx = [tr.index(n) for n in tr.names if n.endswith(("_toe", "_heel"))]
    return tr.positions[:, idx, 2].min(axis=1)


@needs_mocap
@pytest.mark.parametrize("name", BVH_FILES)
def test_real_clip_basics(name):
    tr = real(name)
    db = name.split("/")[0]
    assert tr.meta["joint_map_name"] == db
    assert tr.names == SITE_NAMES
    # units inferred from the skeleton height, not from the database name
    expect_unit = {"sfu": 0.0254, "cmu": 0.0254 / 0.45}[db]
    assert tr.meta["metric_scale"] == pytest.approx(expect_unit)
    assert tr.meta["source_height_m"] * tr.meta["retarget_scale"] == pytest.approx(1.70)
    assert 1.35 < tr.meta["source_height_m"] < 1.85
    # faces +x at the start: the hips' left-right vector is +y
    left = tr.position("left_hip")[0] - tr.position("right_hip")[0]
    assert left[1] / np.linalg.norm(left) > 0.9
    np.testing.assert_allclose(tr.position("root")[0, :2], 0, atol=1e-9)
    # moves forward: mean root x-velocity over the first third of the clip
    third = tr.n_frames // 3
    vx = np.diff(tr.position("root")[:third, 0]) * tr.fps
    assert vx.mean() > 0.3
    # the floor is z = 0: the lowest foot point, over the clip, within 6 cm of it
    assert abs(tr.meta["floor_estimate_m"]) < 0.06
    if name not in NOT_FLAT_AT_START:
        # ... and in the first frame, on flat ground
        assert abs(lowest_foot(tr)[0]) < 0.06
    # rotations follow the bones
    d = tr.position("left_knee") - tr.position("left_hip")
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.einsum("ta,ta->t", tr.rotations[:, tr.index("left_hip")] @ [0, 0, -1], d)
    assert c.min() > 0.999
    json.dumps(tr.meta)


@needs_mocap
@pytest.mark.parametrize("name", [n for n in BVH_FILES if n.startswith("sfu/")])
def test_real_sfu_stands_170(name):
    """The SFU clips start standing: the head top is at about 1.70 m."""
    tr = real(name)
    assert tr.position("head_top")[0, 2] == pytest.approx(1.70, abs=0.06)
    assert abs(lowest_foot(tr)[0]) < 0.06


@needs_mocap
def test_real_cmu_127_08_speed_matches_readme():
    """README: 1.16 s at 120 fps, a straight run accelerating 3.6 -> 5.1 m/s,
    4.3-5.1 m/s over frames 30-139 (at the source's metric scale)."""
    tr = real("cmu/127_08_run.bvh")
    assert tr.meta["source_frames"] == 139 and tr.fps == 120
    r = tr.position("root")[:, :2] / tr.meta["retarget_scale"]
    mean = np.linalg.norm(r[-1] - r[30]) / ((tr.n_frames - 1 - 30) / tr.fps)
    assert 4.3 <= mean <= 5.1
    sp = metric_speed(tr)
    seg = sp[30:][np.isfinite(sp[30:])]
    assert 4.0 <= seg[:5].mean() <= 4.6  # ~4.3 m/s at frame 30 ...
    assert 4.9 <= seg[-5:].mean() <= 5.3  # ... ~5.1 m/s at the end
    assert 3.4 <= np.nanmin(sp[:30]) <= 3.9  # starts at ~3.6 m/s
    # the 1.70 m rescale makes it faster, by the retarget scale
    assert tr.meta["retarget_scale"] > 1


@needs_mocap
@pytest.mark.parametrize(
    ("name", "t0", "t1", "lo", "hi"),
    [
        ("cmu/127_33_run_over_step.bvh", 0.0, 0.6, 2.2, 3.2),  # run at 2.3-3.0 m/s
        ("cmu/127_33_run_over_step.bvh", 1.45, 1.71, 3.2, 3.8),  # out at 3.5 m/s
        ("cmu/127_24_run_dive_roll.bvh", 0.0, 0.65, 2.1, 3.5),  # run at 2.2-3.4 m/s
        ("cmu/127_25_run_jump_over.bvh", 1.5, 1.92, 2.3, 3.5),  # runs out at 2.4-3.4 m/s
        ("sfu/0017_RunningOnBench001.bvh", 0.5, 3.0, 1.4, 2.6),  # jog at 1.5-2.5 m/s
        ("sfu/0015_HopOverObstacle001.bvh", 1.2, 1.6, 1.9, 2.7),  # leap at about 2.4 m/s
    ],
)
def test_real_speeds_match_readme(name, t0, t1, lo, hi):
    tr = real(name)
    sp = metric_speed(tr)
    t = np.arange(tr.n_frames) / tr.fps
    seg = sp[(t >= t0) & (t <= t1) & np.isfinite(sp)]
    assert len(seg) > 5
    assert lo <= seg.min() and seg.max() <= hi, (seg.min(), seg.max())


@needs_mocap
def test_real_bench_heights_match_readme():
    """README: a step up onto ~0.45 m, then onto ~0.8 m (hips to 1.51 m).

    Measured here: the feet on 0.44-0.49 m, then on 0.78-0.83 m; the hips
    peak at 1.62 m, 0.82 m above the bench top (a standing hip height).
    """
    tr = real("sfu/0017_RunningOnBench001.bvh")
    hips = tr.position("root")[:, 2] / tr.meta["retarget_scale"]
    low = lowest_foot(tr) / tr.meta["retarget_scale"]
    assert 0.75 <= low.max() <= 0.85  # standing on the 0.8 m bench
    t = np.arange(tr.n_frames) / tr.fps
    first = low[(t > 1.3) & (t < 1.5)]
    assert 0.40 <= first.min() and first.max() <= 0.52  # the 0.45 m step
    assert 1.45 <= hips.max() <= 1.70
    assert 0.75 <= hips.max() - low[hips.argmax()] <= 0.9


@needs_mocap
def test_real_resample_60(tmp_path):
    tr = real("sfu/0017_RunningOnBench001.bvh")
    half = real("sfu/0017_RunningOnBench001.bvh", fps=60)
    assert half.fps == 60 and half.n_frames == (tr.n_frames - 1) // 2 + 1
    np.testing.assert_allclose(half.positions, tr.positions[::2], atol=1e-9)


@needs_mocap
def test_real_ground_option():
    tr = real("sfu/0015_HopOverObstacle001.bvh", ground=True)
    assert tr.meta["floor_estimate_m"] == pytest.approx(0.0, abs=1e-9)
    assert abs(lowest_foot(tr)[0]) < 0.02
    assert tr.meta["world_transform"]["z_shift_m"] < -0.03  # this file's floor is ~5 cm low


@needs_mocap
def test_joint_maps_match_real_names():
    for db, key in (("sfu", "sfu"), ("cmu", "cmu")):
        f = sorted((MOCAP / db).glob("*.bvh"))[0]
        names = read_bvh(f).names
        assert detect_joint_map(names)[0] == key
        for spec in JOINT_MAPS[key].values():
            for n in (spec,) if isinstance(spec, str) else spec:
                assert n in names
