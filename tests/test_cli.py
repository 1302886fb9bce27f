"""The command line: bad input gets one clear line naming the file, exit code 2."""

import json

import numpy as np
import pytest

from terrain_runner.cli import main

GOOD_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 0 0 0
0 90 1 0 0 0 0 0 0
0 90 2 0 0 0 0 0 0
"""


def run_cli(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


def assert_clean_error(code, err, name):
    assert code == 2
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert name in lines[0]


@pytest.mark.parametrize(
    "case, text, expect",
    [
        ("truncated", GOOD_BVH.rsplit("\n", 3)[0] + "\n", "frames"),
        ("channels", GOOD_BVH.replace("0 90 1 0 0 0 0 0 0", "0 90 1 0 0 0 0 0"), "values"),
        ("nan", GOOD_BVH.replace("0 90 1 0 0 0 0 0 0", "0 90 nan 0 0 0 0 0 0"), ""),
        ("unknown_joint", GOOD_BVH, "map"),
    ],
)
def test_bad_bvh(tmp_path, capsys, case, text, expect):
    p = tmp_path / f"{case}.bvh"
    p.write_text(text)
    code, err = run_cli(capsys, "play", str(p), "--json", str(tmp_path / "o.json"))
    assert_clean_error(code, err, f"{case}.bvh")
    assert expect.lower() in err.lower()


def test_nan_in_deepmimic_frames(tmp_path, capsys):
    from conftest import deepmimic_frames

    frames = deepmimic_frames(5)
    frames[2][9] = float("nan")
    p = tmp_path / "nan.txt"
    p.write_text(json.dumps({"Loop": "none", "Frames": frames}))
    code, err = run_cli(capsys, "play", str(p), "--json", str(tmp_path / "o.json"))
    assert_clean_error(code, err, "nan.txt")
    assert "frame 2" in err


@pytest.mark.parametrize(
    "body, expect",
    [
        ("  - {type: vault, x: 10.0, height: -0.8}\n", "height"),
        (
            "  - {type: vault, x: 10.0, height: 0.8, depth: 2.0}\n"
            "  - {type: vault, x: 11.0, height: 0.8}\n",
            "overlap",
        ),
    ],
)
def test_bad_course(tmp_path, capsys, body, expect):
    p = tmp_path / "bad_course.yaml"
    p.write_text("name: bad\nobstacles:\n" + body)
    code, err = run_cli(
        capsys, "play", "run", "--course", str(p), "--json", str(tmp_path / "o.json")
    )
    assert_clean_error(code, err, "bad_course.yaml:")
    assert expect in err


@pytest.mark.parametrize("command", [["play"], ["retarget-report"]])
def test_missing_file(tmp_path, capsys, command):
    missing = tmp_path / "no_such_clip.bvh"
    code, err = run_cli(
        capsys,
        *command,
        str(missing),
        *(["--json", str(tmp_path / "o.json")] if command == ["play"] else []),
    )
    assert code == 2 and "Traceback" not in err
    assert "no_such_clip.bvh" in err


def test_bench_writes_the_json_the_checks_read(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert (
        main(["bench", "--nsim", "4", "--nstep", "50", "--repeats", "1", "--json", str(out)]) == 0
    )
    res = json.loads(out.read_text())
    for key in ("steps_per_s_1thread", "steps_per_s_batched", "threads", "ratio"):
        assert key in res
    assert res["steps_per_s_1thread"] > 0 and res["threads"] >= 1
    assert res["ratio"] == pytest.approx(res["steps_per_s_batched"] / res["steps_per_s_1thread"])


def test_stand_command(capsys):
    assert main(["stand", "--seconds", "1.0"]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "kp" in out
    heights = [float(ln.split()[1]) for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert len(heights) >= 3 and np.ptp(heights) < 0.03


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_feedback_help_names_both_methods_and_every_skill(capsys):
    text = " ".join(_help(capsys, "feedback").split())
    assert "distill" in text and "CMA-ES" in text and "cma" in text
    assert "skill name (run, jump, vault, drop-roll) or a skill folder" in text


def test_evaluate_help_lists_the_stages_and_record(capsys):
    text = _help(capsys, "evaluate")
    assert "(--stage track)" not in text
    for stage in ("track", "feedback", "parameterize"):
        assert f"\n  {stage} " in text
    assert "--record" in text


def test_progress_is_spelled_quiet_in_every_command(capsys):
    from terrain_runner.cli import COMMANDS

    for name in COMMANDS:
        text = _help(capsys, name)
        assert "--no-progress" not in text, name
        if "progress" in text:
            assert "--quiet" in text, name
