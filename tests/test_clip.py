import json

import numpy as np
import pytest
from conftest import MOCAP, deepmimic_frames, needs_mocap

from terrain_runner.character import skeleton
from terrain_runner.errors import ClipError, InputError
from terrain_runner.motion import quat
from terrain_runner.motion.clip import MotionClip, blend
from terrain_runner.motion.deepmimic import load_deepmimic


@pytest.fixture
def clip(deepmimic_file):
    return load_deepmimic(deepmimic_file)


def pose_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest joint-rotation angle (rad) between two qpos rows."""
    worst = 0.0
    for j in skeleton.JOINTS:
        if j.kind == skeleton.BALL:
            qa, qb = a[j.qpos_adr : j.qpos_adr + 4], b[j.qpos_adr : j.qpos_adr + 4]
            worst = max(worst, 2 * np.arccos(min(1.0, abs(float(np.dot(qa, qb))))))
        else:
            worst = max(worst, abs(a[j.qpos_adr] - b[j.qpos_adr]))
    return worst


def test_nan_and_shape_are_rejected():
    q = np.zeros((3, skeleton.NQ))
    q[:, 3] = 1
    q[:, [j.qpos_adr for j in skeleton.JOINTS if j.kind == skeleton.BALL]] = 1
    MotionClip(q, fps=30)
    q[1, 5] = np.nan
    with pytest.raises(ClipError, match="frame 1 holds NaN"):
        MotionClip(q, fps=30, source="x.npz")
    with pytest.raises(ClipError, match=r"\(frames, 43\)"):
        MotionClip(np.zeros((3, 10)), fps=30)


def test_resample_and_cut(clip):
    r = clip.resample(90)
    assert r.duration == pytest.approx(clip.duration)
    np.testing.assert_allclose(r.qpos[0], clip.qpos[0], atol=1e-12)
    np.testing.assert_allclose(r.qpos[-1], clip.qpos[-1], atol=1e-12)
    np.testing.assert_allclose(
        r.qpos[3], clip.qpos[1], atol=1e-9
    )  # 90 fps frame 3 == 30 fps frame 1
    c = clip.cut(0.1, 0.3)
    assert c.n_frames == 7 and not c.loop
    np.testing.assert_allclose(c.qpos[0], clip.qpos[3])


def test_mirror_swaps_sides_and_is_an_involution(clip):
    m = clip.mirror()
    np.testing.assert_allclose(m.joint("left_knee"), clip.joint("right_knee"))
    np.testing.assert_allclose(m.mirror().qpos, clip.qpos, atol=1e-12)


def test_time_scale_beta(clip):
    slow = clip.time_scaled(2.0)
    assert slow.duration == pytest.approx(2 * clip.duration)
    np.testing.assert_allclose(slow.qvel()[:, :3], clip.qvel()[:, :3] / 2, atol=1e-9)


def test_space_scale_alpha_eq5_eq6(clip):
    np.testing.assert_allclose(clip.space_scaled(1.0).qpos, clip.qpos, atol=1e-9)
    half = clip.space_scaled(0.5)
    k = clip.joint("right_knee")
    np.testing.assert_allclose(half.joint("right_knee"), 0.5 * (k - k.mean()) + k.mean())
    h = clip.root_pos[:, 2]
    np.testing.assert_allclose(half.root_pos[:, 2], 0.5 * (h - h.mean()) + h.mean())
    # Eq. 6: velocities scale by alpha
    v, vh = clip.qvel(), half.qvel()
    knee = skeleton.JOINT_BY_NAME["right_knee"].qvel_adr
    np.testing.assert_allclose(vh[1:-1, knee], 0.5 * v[1:-1, knee], atol=1e-9)
    # heading is kept
    np.testing.assert_allclose(half.heading, clip.heading, atol=1e-9)


def test_loop_is_continuous_at_the_seams(clip):
    looped = clip.looped(3)
    n = clip.n_frames - 1
    assert looped.n_frames == 3 * n + 1
    steps = [pose_distance(looped.qpos[i], looped.qpos[i + 1]) for i in range(looped.n_frames - 1)]
    seam = max(steps[n - 1], steps[2 * n - 1])
    assert seam <= 1.5 * np.median(steps) + 1e-9
    # the root keeps moving forward across cycles
    assert np.all(np.diff(looped.root_pos[:, 0]) > 0)


def test_looped_velocity_wraps(clip):
    v = clip.qvel()
    # a loop's first and last frames are the same instant of the cycle
    np.testing.assert_allclose(v[0, 6:], v[-1, 6:], atol=0.5)


def test_blend_goes_from_a_to_b(clip):
    b = clip.mirror()
    out = blend(clip, b, t_switch=0.2, window=0.2)
    np.testing.assert_allclose(out.qpos[0], clip.qpos[0])
    # after the window, b's pose (moved to a's position and heading)
    k = int(round(0.2 * clip.fps)) + int(round(0.25 * clip.fps))
    kb = k - int(round(0.2 * clip.fps))
    assert pose_distance(out.qpos[k], b.qpos[kb]) < 1e-9
    # continuous at the switch
    i = int(round(0.2 * clip.fps))
    assert np.linalg.norm(out.qpos[i, :3] - out.qpos[i - 1, :3]) < 0.1


def test_qvel_of_constant_motion(clip):
    v = clip.qvel()
    # the synthetic root moves at 1 m/s at DeepMimic scale; ours is larger
    s = clip.meta["position_scale"]
    assert s == pytest.approx(1.70 / 1.619, abs=0.01)
    np.testing.assert_allclose(v[1:-1, 0], s, atol=1e-9)


def test_save_load_roundtrip(clip, tmp_path):
    p = tmp_path / "clip.npz"
    clip.save(p)
    back = MotionClip.load(p)
    np.testing.assert_array_equal(back.qpos, clip.qpos)
    assert back.fps == clip.fps and back.loop == clip.loop and back.name == clip.name
    with pytest.raises(InputError, match="no such file"):
        MotionClip.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ClipError, match="junk.npz"):
        MotionClip.load(tmp_path / "junk.npz")


def test_deepmimic_conversion_is_zup(deepmimic_file):
    c = load_deepmimic(deepmimic_file)
    assert c.loop and c.fps == pytest.approx(30)
    # the synthetic root moves along DeepMimic +x, which is our +x
    assert c.root_pos[-1, 0] > c.root_pos[0, 0]
    np.testing.assert_allclose(c.root_pos[:, 1], 0.0, atol=1e-12)
    # identity root orientation stays identity; knees flex positive
    np.testing.assert_allclose(c.root_quat, np.tile([1, 0, 0, 0], (c.n_frames, 1)), atol=1e-12)
    assert (c.joint("right_knee") > 0).all()
    # a hip rotation about DeepMimic z (lateral) is about our y (lateral)
    rv = quat.to_rotvec(c.joint("right_hip"))
    assert np.abs(rv[:, [0, 2]]).max() < 1e-9 and np.abs(rv[:, 1]).max() > 0.1


def test_deepmimic_errors_name_file_and_line(tmp_path):
    frames = deepmimic_frames(5)
    frames[3] = frames[3][:40]
    p = tmp_path / "bad.txt"
    # one frame a line: frame i is on line i + 2
    p.write_text(
        '{"Loop": "none", "Frames": [\n' + ",\n".join(json.dumps(f) for f in frames) + "\n]}"
    )
    with pytest.raises(ClipError) as e:
        load_deepmimic(p)
    assert str(e.value) == f"{p}:5: frame 3 has 40 values, expected 44"
    p.write_text('{"Frames": [[1, 2,')
    with pytest.raises(ClipError, match=r"bad.txt:1: not valid JSON"):
        load_deepmimic(p)
    with pytest.raises(InputError, match="no such file"):
        load_deepmimic(tmp_path / "nope.txt")


@needs_mocap
def test_real_run_clip_is_upright_and_runs():
    c = load_deepmimic(MOCAP / "deepmimic" / "humanoid3d_run.txt")
    assert c.loop and c.duration == pytest.approx(0.8, abs=0.01)
    assert (
        3.4 < c.mean_speed() < 4.0
    )  # README: about 3.56 m/s at DeepMimic scale; ours is 1.05x larger
    assert 0.75 < c.root_pos[:, 2].min() and c.root_pos[:, 2].max() < 1.0
