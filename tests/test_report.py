"""``terrain-runner retarget-report``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terrain_runner import cli
from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.motion import quat
from terrain_runner.motion.deepmimic import DEEPMIMIC_JOINTS, DEEPMIMIC_SCALE
from terrain_runner.motion.kinematics import zero_pose_qpos
from terrain_runner.motion.report import evaluate, find_mocap_dir, format_row, list_clips

MOCAP = find_mocap_dir()

_R = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
_HINGE_SIGN = {"right_knee": -1.0, "left_knee": -1.0, "right_elbow": 1.0, "left_elbow": 1.0}


def _write_clip(path: Path, *, sink: float = 0.03, T: int = 20, fps: float = 30.0) -> Path:
    """A DeepMimic-format clip: standing 3 cm in the floor, drifting forward, arms swinging."""
    s = HumanoidConfig().scale / DEEPMIMIC_SCALE
    frames = []
    for t in range(T):
        q = zero_pose_qpos()
        q[0] += 0.1 * t / T
        q[2] -= sink
        j = skeleton.JOINT_BY_NAME["right_shoulder"]
        q[j.qpos_adr : j.qpos_adr + 4] = quat.from_rotvec([0.0, 0.5 * np.sin(t / 3), 0.0])
        x, y, z = q[0:3] / s
        row = [1.0 / fps, x, z, -y, *quat.mul(quat.mul(quat.inv(_R), q[3:7]), _R)]
        for name, n in DEEPMIMIC_JOINTS:
            jj = skeleton.JOINT_BY_NAME[name]
            if n == 4:
                qj = q[jj.qpos_adr : jj.qpos_adr + 4]
                row += list(quat.mul(quat.mul(quat.inv(_R), qj), _R))
            else:
                row.append(_HINGE_SIGN[name] * q[jj.qpos_adr])
        frames.append([float(v) for v in row])
    path.write_text(json.dumps({"Loop": "none", "Frames": frames}))
    return path


def test_find_mocap_dir_upwards(tmp_path, monkeypatch):
    monkeypatch.delenv("TERRAIN_RUNNER_MOCAP", raising=False)
    (tmp_path / "shared" / "mocap").mkdir(parents=True)
    deep = tmp_path / "main" / "src" / "pkg"
    deep.mkdir(parents=True)
    assert find_mocap_dir([deep]) == (tmp_path / "shared" / "mocap").resolve()
    assert find_mocap_dir([tmp_path]) == (tmp_path / "shared" / "mocap").resolve()
    monkeypatch.setenv("TERRAIN_RUNNER_MOCAP", str(deep))
    assert find_mocap_dir([tmp_path / "nowhere"]) == deep


def test_list_clips_skips_what_is_no_clip(tmp_path):
    d = tmp_path / "mocap"
    (d / "deepmimic").mkdir(parents=True)
    _write_clip(d / "deepmimic" / "stand.txt")
    (d / "README.md").write_text("# clips")
    (d / "deepmimic" / "notes.txt").write_text("not a clip")
    np.savez(d / "other.npz", foo=np.zeros(2))
    assert list_clips(d) == [str(d / "deepmimic" / "stand.txt")]


def test_evaluate_one_clip(tmp_path):
    r = evaluate(str(_write_clip(tmp_path / "stand.txt")))
    assert r["clip"] == "stand.txt" and r["format"] == "deepmimic"
    assert r["contact_frames"] == 40  # both feet, every frame
    assert r["source"]["height_max"] == pytest.approx(0.03, abs=0.002)
    assert r["retargeted"]["height_max"] < 0.005
    assert r["retargeted"]["skate_mean"] <= r["source"]["skate_mean"]
    assert r["pass"] and r["duration_s"] == pytest.approx(19 / 30, rel=1e-3)
    line = format_row(r)
    assert line.startswith("stand.txt") and line.rstrip().endswith("pass")


def test_cli_table_and_json(tmp_path, capsys):
    clip = _write_clip(tmp_path / "stand.txt")
    out = tmp_path / "report.json"
    rc = cli.main(["retarget-report", str(clip), "--json", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "stand.txt" in text and "1/1 clips pass" in text
    doc = json.loads(out.read_text())
    assert doc["all_pass"] and doc["clips"][0]["contact_frames"] == 40
    assert set(doc["clips"][0]["source"]) >= {"height_mean", "height_max", "skate_mean"}


def test_cli_names_a_bad_file(tmp_path, capsys):
    rc = cli.main(["retarget-report", str(tmp_path / "missing.bvh"), "--quiet"])
    assert rc == 2
    assert "missing.bvh" in capsys.readouterr().err
    odd = tmp_path / "clip.abc"
    odd.write_text("?")
    rc = cli.main(["retarget-report", str(odd), "--quiet"])
    assert rc == 2 and "clip.abc" in capsys.readouterr().err


def test_cli_without_a_mocap_dir(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("TERRAIN_RUNNER_MOCAP", raising=False)
    rc = cli.main(
        ["retarget-report", "--mocap-dir", str(tmp_path / "none"), "--no-progress"]
    )  # the old spelling still works
    assert rc == 2 and "mocap" in capsys.readouterr().err


@pytest.mark.skipif(MOCAP is None, reason="shared/mocap is absent")
def test_real_deepmimic_run_passes(tmp_path):
    clip = MOCAP / "deepmimic" / "humanoid3d_run.txt"
    if not clip.is_file():
        pytest.skip("no DeepMimic run clip")
    r = evaluate(str(clip))
    assert r["pass"], r
    assert r["source"]["height_max"] > 0.05 and r["mean_speed_mps"] > 3.0
