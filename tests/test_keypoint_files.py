"""Keypoint .npz readers (generated speed vault, LAAS joint positions).

Small files written here (in the layout of the real ones) test the mapping,
the facing turn, the scaling, the rotation convention and every error; the
real files in ``../shared/mocap`` (skipped when absent) are checked against
what ``../shared/mocap/README.md`` says about them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.errors import ClipError, InputError
from terrain_runner.motion.keypoint_files import (
    LENGTH_UNITS,
    infer_unit,
    laas_clip_names,
    load_keypoint_npz,
    load_laas_npz,
    min_rotation,
)
from terrain_runner.motion.keypoints import KeypointTrack

REPO = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("TERRAIN_RUNNER_MOCAP", REPO.parent / "shared" / "mocap"))
VAULT = MOCAP / "generated" / "speed_vault_0.7m_keypoints.npz"
LAAS = MOCAP / "laas" / "parkour_vaults_joint_positions.npz"
needs_vault = pytest.mark.skipif(not VAULT.is_file(), reason=f"no {VAULT}")
needs_laas = pytest.mark.skipif(not LAAS.is_file(), reason=f"no {LAAS}")

HIP_H = HumanoidConfig().standing_root_height  # 0.9255 m

# ---------------------------------------------------------------------------
# A small generated-keypoint file: SMPL-like segment frames (x left, -y
# forward, z up), a T-pose, facing +y and walking along +y at 1 m/s.
# ---------------------------------------------------------------------------

NAMES = [
    "pelvis",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_foot",
    "right_foot",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand_aux",
    "right_hand_aux",
    "pelvis_aux",
]
THIGH, SHIN, ANKLE_H = 0.41, 0.45, 0.08
LEG = THIGH + SHIN + ANKLE_H  # 0.94 m: straight-leg hip height
VS = HIP_H / LEG  # the retarget scale the legs give


def _local_pose() -> dict[str, np.ndarray]:
    """Rest-pose points in the SMPL-like body frame (pelvis at the origin)."""
    p = {"pelvis": np.zeros(3), "pelvis_aux": np.array([0, -0.3, 0])}
    for s, x in (("left", 1.0), ("right", -1.0)):
        hip = np.array([0.09 * x, -0.07, -0.03])
        p[f"{s}_hip"] = hip
        p[f"{s}_knee"] = hip + [0, 0, -THIGH]
        p[f"{s}_ankle"] = p[f"{s}_knee"] + [0, 0, -SHIN]
        p[f"{s}_foot"] = p[f"{s}_ankle"] + [0, -0.16, 0]
        p[f"{s}_shoulder"] = np.array([0.2 * x, -0.05, 0.47])
        p[f"{s}_elbow"] = p[f"{s}_shoulder"] + [0.29 * x, 0, 0]
        p[f"{s}_wrist"] = p[f"{s}_elbow"] + [0.23 * x, 0, 0]
        p[f"{s}_hand_aux"] = p[f"{s}_wrist"] + [0, -0.2, 0]
    return p


def vault_arrays(T: int = 16, fps: int = 30, speed: float = 1.0) -> dict[str, np.ndarray]:
    loc = _local_pose()
    pelvis_h = 0.03 + THIGH + SHIN + ANKLE_H  # the ankles at ANKLE_H
    Rw = Rotation.from_euler("z", 180, degrees=True).as_matrix()  # faces +y
    t = np.arange(T) / fps
    pos = np.zeros((T, len(NAMES), 3))
    for k, n in enumerate(NAMES):
        pos[:, k] = (Rw @ loc[n]) + np.stack([0 * t, speed * t, 0 * t + pelvis_h], axis=1)
    ori = np.broadcast_to(Rw, (T, len(NAMES), 3, 3)).copy()
    contacts = np.ones((T, 2), np.int64)
    return {
        "keypoint_names": np.array(NAMES),
        "fps": np.array(fps),
        "positions": pos.astype(np.float32),
        "orientations": ori.astype(np.float32),
        "left_foot_contacts": contacts,
        "right_foot_contacts": contacts.copy(),
        "obstacle_center_xyz": np.array([0.0, 3.0, 0.35]),
        "obstacle_size_xyz": np.array([1.6, 0.4, 0.7]),
    }


def write_npz(path: Path, arrays: dict) -> Path:
    np.savez(path, **arrays)
    return path


@pytest.fixture
def vault_file(tmp_path):
    return write_npz(tmp_path / "vault.npz", vault_arrays())


def test_vault_sites_scale_and_facing(vault_file):
    tr = load_keypoint_npz(vault_file)
    assert isinstance(tr, KeypointTrack)
    assert set(tr.names) == {
        "root",
        *(f"{s}_{p}" for s in ("left", "right") for p in ("hip", "knee", "ankle", "toe", "heel")),
        *(f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist")),
    }
    m = tr.meta
    assert m["missing_sites"] == ["chest", "neck", "head", "head_top"]
    assert m["source_height_m"] == pytest.approx(LEG * 1.70 / HIP_H, rel=1e-5)
    assert m["retarget_scale"] == pytest.approx(VS, rel=1e-5)
    assert m["metric_scale"] == 1.0
    assert tr.fps == 30 and tr.n_frames == 16
    p0 = dict(zip(tr.names, tr.positions[0], strict=True))
    # root: between the hips, at our standing hip height, at the origin
    np.testing.assert_allclose(p0["root"], [0, 0, HIP_H], atol=1e-5)
    # faces +x: left is +y, toes ahead of the ankles
    np.testing.assert_allclose(p0["left_hip"] - p0["right_hip"], [0, 0.18 * VS, 0], atol=1e-5)
    for s in ("left", "right"):
        np.testing.assert_allclose(
            p0[f"{s}_toe"] - p0[f"{s}_ankle"], [0.16 * VS, 0, -ANKLE_H * VS], atol=1e-5
        )
        np.testing.assert_allclose(
            p0[f"{s}_heel"] - p0[f"{s}_ankle"], [-0.16 / 3 * VS, 0, -ANKLE_H * VS], atol=1e-5
        )
        assert p0[f"{s}_toe"][2] == pytest.approx(0.0, abs=1e-5)
    v = np.diff(tr.position("root"), axis=0) * tr.fps
    np.testing.assert_allclose(v, np.broadcast_to([VS, 0, 0], v.shape), atol=1e-4)
    assert m["facing_snapped_to_obstacle_axes"] is True


def test_vault_rotations_in_our_body_convention(vault_file):
    tr = load_keypoint_npz(vault_file)
    r0 = {n: tr.rotations[0, i] for i, n in enumerate(tr.names)}
    for n in ("root", "left_hip", "right_knee", "left_ankle", "left_toe", "right_heel"):
        np.testing.assert_allclose(r0[n], np.eye(3), atol=1e-5, err_msg=n)
    for s, ang in (("left", 90), ("right", -90)):  # T-pose arms
        rx = Rotation.from_euler("x", ang, degrees=True).as_matrix()
        for part in ("shoulder", "elbow", "wrist"):
            np.testing.assert_allclose(r0[f"{s}_{part}"], rx, atol=1e-5)


def test_vault_obstacle_and_contacts_in_meta(vault_file):
    tr = load_keypoint_npz(vault_file)
    ob = tr.meta["obstacle"]
    # the box, 2.93 m ahead of the first root (0, 0.07), turned and scaled like the points
    np.testing.assert_allclose(ob["center_xyz"], [2.93 * VS, 0, 0.35 * VS], atol=1e-5)
    np.testing.assert_allclose(ob["size_xyz"], [0.4 * VS, 1.6 * VS, 0.7 * VS], atol=1e-9)
    assert ob["yaw_rad"] == 0.0
    assert ob["source_center_xyz"] == [0.0, 3.0, 0.35]
    c = tr.meta["contacts"]
    assert c["left_foot"] == [[1, 1]] * 16 and len(c["right_foot"]) == 16
    json.dumps(tr.meta)


def test_vault_resample(vault_file):
    tr = load_keypoint_npz(vault_file, fps=60)
    assert tr.fps == 60 and tr.n_frames == 31
    assert tr.rotations.shape == (31, len(tr.names), 3, 3)


def test_vault_facing_not_snapped_without_box_alignment(tmp_path):
    a = vault_arrays()
    R = Rotation.from_euler("z", 30, degrees=True).as_matrix()  # turn everything 30 deg
    a["positions"] = (a["positions"] @ R.T).astype(np.float32)
    a["orientations"] = np.einsum("ab,tkbc->tkac", R, a["orientations"]).astype(np.float32)
    tr = load_keypoint_npz(write_npz(tmp_path / "turned.npz", a))
    assert tr.meta["facing_snapped_to_obstacle_axes"] is False
    left = tr.position("left_hip")[0] - tr.position("right_hip")[0]
    np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-5)
    assert tr.meta["obstacle"]["yaw_rad"] == pytest.approx(-np.deg2rad(120), abs=1e-6)


# -- errors ------------------------------------------------------------------


def test_vault_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_keypoint_npz(tmp_path / "nope.npz")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda a: a.pop("orientations"),
            "missing array 'orientations' ((16, 18, 3, 3) world rotation matrices); the file holds",
        ),
        (lambda a: a.pop("keypoint_names"), "missing array 'keypoint_names'"),
        (lambda a: a.pop("obstacle_size_xyz"), "missing array 'obstacle_size_xyz'"),
        (
            lambda a: a.__setitem__("positions", a["positions"][:, :17]),
            "array 'positions' must be (frames, 18, 3) numbers, got float32 (16, 17, 3)",
        ),
        (
            lambda a: a.__setitem__("orientations", a["orientations"][:5]),
            "array 'orientations' must be (16, 18, 3, 3) numbers, got float32 (5, 18, 3, 3)",
        ),
        (
            lambda a: a.__setitem__("left_foot_contacts", a["left_foot_contacts"][:3]),
            "array 'left_foot_contacts' must be (16, 2) numbers",
        ),
        (
            lambda a: a.__setitem__("obstacle_center_xyz", np.zeros(2)),
            "array 'obstacle_center_xyz' must be (3,) numbers",
        ),
        (
            lambda a: a["positions"].__setitem__((3, 2, 1), np.nan),
            "array 'positions' holds NaN or infinite values (first at index (3, 2, 1))",
        ),
        (
            lambda a: a["orientations"].__setitem__((0, 0, 0, 0), np.inf),
            "array 'orientations' holds NaN or infinite values",
        ),
        (
            lambda a: a.__setitem__(
                "keypoint_names", np.array(["x" + n if n == "left_knee" else n for n in NAMES])
            ),
            "keypoint_names lacks ['left_knee']",
        ),
        (
            lambda a: a["orientations"].__setitem__((0, 0), 2 * np.eye(3)),
            "holds matrices that are not rotations",
        ),
        (
            lambda a: a.__setitem__("positions", a["positions"][:1]),
            "array 'positions' holds 1 frames, a clip needs at least 2",
        ),
    ],
)
def test_vault_errors(tmp_path, edit, message):
    a = vault_arrays()
    edit(a)
    p = write_npz(tmp_path / "bad.npz", a)
    with pytest.raises(ClipError) as e:
        load_keypoint_npz(p)
    assert e.value.path == str(p)
    assert message in e.value.message, e.value.message


def test_vault_unused_keypoints_may_differ(tmp_path):
    a = vault_arrays()
    a["keypoint_names"] = np.array(NAMES[:-1] + ["tail"])  # pelvis_aux is not used
    tr = load_keypoint_npz(write_npz(tmp_path / "v.npz", a))
    assert "tail" in tr.meta["unused_keypoints"]


def test_npz_refuses_pickle_and_non_npz(tmp_path):
    a = vault_arrays()
    a["keypoint_names"] = np.array(NAMES, dtype=object)
    with pytest.raises(ClipError, match="holds object arrays, which are refused"):
        load_keypoint_npz(write_npz(tmp_path / "obj.npz", a))
    txt = tmp_path / "text.npz"
    txt.write_text("hello")
    with pytest.raises(ClipError, match="not an .npz archive"):
        load_keypoint_npz(txt)


# ---------------------------------------------------------------------------
# A small LAAS-layout file
# ---------------------------------------------------------------------------

LAAS_NAMES = [
    "l_hip",
    "l_knee",
    "l_ankle",
    "l_toes",
    "r_hip",
    "r_knee",
    "r_ankle",
    "r_toes",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "l_fingers",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "r_fingers",
]


def laas_clip(T: int, fps: float, speed: float, direction: float) -> np.ndarray:
    """Joint positions of a figure walking along ``direction`` (rad), facing it."""
    fwd = np.array([np.cos(direction), np.sin(direction), 0.0])
    left = np.array([-np.sin(direction), np.cos(direction), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    loc = {}
    for s, x in (("l", 1.0), ("r", -1.0)):
        loc[f"{s}_hip"] = (0.1 * x, 0, 0.9)
        loc[f"{s}_knee"] = (0.1 * x, 0.02, 0.46)
        loc[f"{s}_ankle"] = (0.1 * x, 0, 0.07)
        loc[f"{s}_toes"] = (0.1 * x, 0.12, 0.02)
        loc[f"{s}_shoulder"] = (0.16 * x, 0, 1.4)
        loc[f"{s}_elbow"] = (0.17 * x, 0, 1.07)
        loc[f"{s}_wrist"] = (0.17 * x, 0, 0.83)
        loc[f"{s}_fingers"] = (0.17 * x, 0, 0.75)
    t = np.arange(T) / fps
    out = np.zeros((T, len(LAAS_NAMES), 3))
    for k, n in enumerate(LAAS_NAMES):
        lx, ly, lz = loc[n]  # lateral, forward, up
        out[:, k] = lx * left + ly * fwd + lz * up + np.outer(speed * t, fwd) + [2.0, 1.0, 0.0]
    return out.astype(np.float32)


@pytest.fixture
def laas_file(tmp_path):
    clips = {
        "sv01_AA": laas_clip(20, 25, 1.0, np.pi),
        "sv02_AA": laas_clip(15, 25, 1.2, 0.3),
        "sv02_BB": laas_clip(12, 25, 0.8, -0.5),
    }
    p = write_npz(tmp_path / "laas.npz", {"joint_names": np.array(LAAS_NAMES), **clips})
    info = {k: {"fps": 25.0, "shape": list(v.shape)} for k, v in clips.items()}
    (tmp_path / "clips.json").write_text(json.dumps(info))
    return p


def test_laas_select_and_track(laas_file):
    assert laas_clip_names(laas_file) == ["sv01_AA", "sv02_AA", "sv02_BB"]
    tr = load_laas_npz(laas_file, "sv01")
    assert tr.meta["clip"] == "sv01_AA" and tr.source.endswith("laas.npz:sv01_AA")
    assert tr.rotations is None
    assert tr.fps == 25 and tr.n_frames == 20
    assert tr.meta["fps_from"] == "clips.json"
    assert set(tr.meta["missing_sites"]) == {
        "chest",
        "neck",
        "head",
        "head_top",
        "left_heel",
        "right_heel",
    }
    leg = np.hypot(0.44, 0.02) + np.hypot(0.39, 0.02) + 0.07  # thigh + shin + ankle height
    assert tr.meta["retarget_scale"] == pytest.approx(HIP_H / leg, rel=1e-4)
    p0 = dict(zip(tr.names, tr.positions[0], strict=True))
    np.testing.assert_allclose(p0["root"][:2], 0, atol=1e-6)
    left = p0["left_hip"] - p0["right_hip"]
    np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-5)
    v = np.diff(tr.position("root"), axis=0) * tr.fps / tr.meta["retarget_scale"]
    np.testing.assert_allclose(v[:, 0], 1.0, rtol=1e-4)  # metric speed kept
    assert tr.meta["suspect_frames"] == []
    json.dumps(tr.meta)


def test_laas_full_name_and_fps(laas_file):
    tr = load_laas_npz(laas_file, "sv02_BB", fps=50)
    assert tr.fps == 50 and tr.n_frames == 23


@pytest.mark.parametrize(
    ("clip", "message"),
    [
        (
            "kv09",
            "clip 'kv09' is not in the file; available clips: ['sv01_AA', 'sv02_AA', 'sv02_BB']",
        ),
        ("sv02", "clip 'sv02' is ambiguous; available clips: ['sv02_AA', 'sv02_BB']"),
        (None, "the file holds 3 clips; choose one of ['sv01_AA', 'sv02_AA', 'sv02_BB']"),
    ],
)
def test_laas_clip_name_errors(laas_file, clip, message):
    with pytest.raises(ClipError) as e:
        load_laas_npz(laas_file, clip)
    assert message in e.value.message
    assert e.value.path == str(laas_file)


def test_laas_bad_arrays(tmp_path):
    good = laas_clip(10, 25, 1.0, 0.0)
    nan = good.copy()
    nan[4, 3, 2] = np.nan
    cases = [
        (
            {"joint_names": np.array(LAAS_NAMES), "c1": nan},
            "array 'c1' holds NaN or infinite values (first at index (4, 3, 2))",
        ),
        (
            {"joint_names": np.array(LAAS_NAMES), "c1": good[:, :15]},
            "array 'c1' must be (frames, 16, 3) numbers, got float32 (10, 15, 3)",
        ),
        ({"c1": good}, "missing array 'joint_names'"),
        ({"joint_names": np.array(LAAS_NAMES)}, "holds no clip arrays"),
        ({"joint_names": np.array(LAAS_NAMES[:-1] + ["r_thumb"]), "c1": good}, None),
        (
            {"joint_names": np.array(["x"] + LAAS_NAMES[1:]), "c1": good},
            "joint_names lacks ['l_hip']",
        ),
    ]
    for k, (arrays, message) in enumerate(cases):
        p = write_npz(tmp_path / f"bad{k}.npz", arrays)
        if message is None:
            assert load_laas_npz(p).meta["clip"] == "c1"  # one clip: no name needed
            continue
        with pytest.raises(ClipError) as e:
            load_laas_npz(p, "c1")
        assert message in e.value.message, e.value.message
    with pytest.raises(InputError, match="no such file"):
        load_laas_npz(tmp_path / "nope.npz", "sv01")


def test_laas_clips_json_disagrees(laas_file):
    info_path = laas_file.parent / "clips.json"
    info = json.loads(info_path.read_text())
    info["sv01_AA"]["shape"] = [99, 16, 3]
    info_path.write_text(json.dumps(info))
    with pytest.raises(ClipError) as e:
        load_laas_npz(laas_file, "sv01")
    assert e.value.path == str(info_path)
    assert "entry 'sv01_AA' says shape [99, 16, 3], the array is [20, 16, 3]" in e.value.message
    info_path.write_text("{not json")
    with pytest.raises(ClipError, match="not valid JSON"):
        load_laas_npz(laas_file, "sv01")


def test_laas_suspect_frames(tmp_path):
    c = laas_clip(10, 25, 1.0, 0.0)
    c[0, 1] = [5.0, 0.0, 0.5]  # a knee far away in frame 0
    p = write_npz(tmp_path / "l.npz", {"joint_names": np.array(LAAS_NAMES), "c1": c})
    assert load_laas_npz(p).meta["suspect_frames"] == [0]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("height_units", "unit"),
    [
        (1.7, "metre"),
        (172.0, "centimetre"),
        (1650.0, "millimetre"),
        (66.0, "inch"),
        (27.3, "cmu"),
        (5.6, "foot"),
    ],
)
def test_infer_unit(height_units, unit):
    assert infer_unit(height_units) == (unit, LENGTH_UNITS[unit])


def test_infer_unit_refuses_nonsense():
    with pytest.raises(ClipError, match="cannot infer the length unit"):
        infer_unit(0.2)
    with pytest.raises(ClipError, match="cannot infer the length unit"):
        infer_unit(float("nan"))


def test_min_rotation():
    for u, v in (([0, 0, -1], [0, 1, 0]), ([1, 0, 0], [1, 0, 0]), ([1, 0, 0], [-1, 0, 0])):
        R = min_rotation(np.array(u, float), np.array(v, float))
        np.testing.assert_allclose(R @ u, v, atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


# ---------------------------------------------------------------------------
# The real files
# ---------------------------------------------------------------------------


def _smoothed_speed(tr: KeypointTrack, window_s: float = 0.25) -> np.ndarray:
    r = tr.position("root")[:, :2] / tr.meta["retarget_scale"]
    w = max(1, int(round(window_s * tr.fps / 2)))
    return np.linalg.norm(r[2 * w :] - r[: -2 * w], axis=1) * tr.fps / (2 * w)


@needs_vault
def test_real_vault_matches_readme():
    """README: 80 frames at 30 fps, standing start, run-up to ~5 m/s, a
    one-hand vault over a 0.7 x 0.4 x 1.6 m box: left wrist at 0.72-0.75 m on
    the box top at 1.2-1.4 s, hips peak at 1.35 m; it lands and stops."""
    tr = load_keypoint_npz(VAULT)
    rs = tr.meta["retarget_scale"]
    assert tr.meta["source_frames"] == 80 and tr.fps == 30
    assert 0.9 < rs < 1.1  # a ~1.73 m source
    # standing start on the floor, facing +x
    assert tr.position("root")[0, 2] == pytest.approx(HIP_H, abs=0.03)
    feet = [tr.index(n) for n in tr.names if n.endswith(("_toe", "_heel"))]
    assert np.abs(tr.positions[0, feet, 2]).max() < 0.03
    left = tr.position("left_hip")[0] - tr.position("right_hip")[0]
    assert left[1] / np.linalg.norm(left) > 0.95
    # run-up to about 5 m/s (source scale), then stops
    sp = _smoothed_speed(tr)
    assert 4.5 <= sp.max() <= 6.0
    assert sp[-1] < 0.3
    assert np.diff(tr.position("root")[:, 0]).mean() > 0
    # the box is ahead, 0.7 m high (scaled like the points)
    ob = tr.meta["obstacle"]
    c, size = np.array(ob["center_xyz"]), np.array(ob["size_xyz"])
    np.testing.assert_allclose(size, np.array([0.4, 1.6, 0.7]) * rs, atol=1e-9)
    assert c[0] > 3.0
    # the left wrist on the box top at 1.2-1.4 s
    t = np.arange(tr.n_frames) / tr.fps
    w = tr.position("left_wrist")[(t >= 1.2) & (t <= 1.4)]
    top = c[2] + size[2] / 2
    assert np.all((w[:, 2] - top > 0.0) & (w[:, 2] - top < 0.1))
    assert 0.71 <= (w[:, 2] / rs).min() and (w[:, 2] / rs).max() <= 0.79
    assert np.all(np.abs(w[:, 0] - c[0]) < size[0] / 2 + 0.05)
    assert np.all(np.abs(w[:, 1] - c[1]) < size[1] / 2)
    # the hips peak at about 1.35 m (source scale)
    assert 1.28 <= (tr.position("root")[:, 2] / rs).max() <= 1.40
    # contacts kept, JSON-serializable
    assert len(tr.meta["contacts"]["left_foot"]) == 80
    json.dumps(tr.meta)
    # rotations follow the bones
    for a, b in (("left_hip", "left_knee"), ("right_shoulder", "right_elbow")):
        d = tr.position(b) - tr.position(a)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        c2 = np.einsum("ta,ta->t", tr.rotations[:, tr.index(a)] @ [0, 0, -1], d)
        assert c2.min() > 0.99


@needs_laas
def test_real_laas_clips():
    """README: 16 joints at 25 fps; safety vaults (sv*) about 1 m/s."""
    names = laas_clip_names(LAAS)
    assert len(names) == 16 and "sv01_PKFC" in names
    for n in names:
        tr = load_laas_npz(LAAS, n)
        assert tr.fps == 25 and tr.meta["fps_from"] == "clips.json"
        assert 1.5 < tr.meta["source_height_m"] < 1.85
        v = np.diff(tr.position("root")[:, :2], axis=0) * tr.fps / tr.meta["retarget_scale"]
        assert v[:, 0].mean() > 0.3, n  # moves forward
        if n.startswith("sv"):
            assert 0.7 <= np.linalg.norm(v, axis=1).mean() <= 1.3, n
        feet = [tr.index(k) for k in tr.names if k.endswith("_toe")]
        assert np.abs(tr.positions[:, feet, 2].min()) < 0.04
    with pytest.raises(
        ClipError, match=r"clip 'sv99' is not in the file; available clips: \['kv01_PKFC'"
    ):
        load_laas_npz(LAAS, "sv99")
    assert load_laas_npz(LAAS, "sv01").meta["clip"] == "sv01_PKFC"
