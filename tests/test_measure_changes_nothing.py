"""Measuring changes no committed file: evaluate and play leave skills/ as they found it.

Only the commands that learn (track, feedback, parameterize) write into a skill
folder, and ``evaluate --record``.
"""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest
from conftest import REPO

from terrain_runner.cli import main

SKILLS = REPO / "skills"


def snapshot(root) -> dict[str, tuple[str, int]]:
    """Every file under ``root``: its content hash and mtime (ns)."""
    return {
        str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file() and "__pycache__" not in p.parts
    }


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "jump", "--stage", "track"],
        ["evaluate", str(SKILLS / "jump"), "--stage", "feedback", "--trials", "2"],
        ["play", str(SKILLS / "jump"), "--replay"],
        ["play", str(SKILLS / "jump"), "--feedback", "--noise-seed", "1"],
    ],
    ids=["evaluate-track", "evaluate-feedback", "play-replay", "play-feedback"],
)
def test_measuring_a_committed_skill_changes_no_file_in_skills(argv, tmp_path, capsys):
    before = snapshot(SKILLS)
    assert main([*argv, "--json", str(tmp_path / "out.json")]) == 0
    assert snapshot(SKILLS) == before
    assert json.loads((tmp_path / "out.json").read_text())
    assert "recorded in" not in capsys.readouterr().out


def test_evaluate_record_writes_the_stage_record(tmp_path, capsys):
    """--record is the explicit way to make the measurement the skill's record."""
    folder = tmp_path / "jump"
    shutil.copytree(SKILLS / "jump", folder, ignore=shutil.ignore_patterns("*checkpoint*"))
    doc = json.loads((folder / "skill.json").read_text())
    doc["stages"]["track"]["metrics"] = {"stale": True}
    (folder / "skill.json").write_text(json.dumps(doc))
    assert main(["evaluate", str(folder), "--stage", "track"]) == 0
    assert json.loads((folder / "skill.json").read_text()) == doc  # not without --record
    assert main(["evaluate", str(folder), "--stage", "track", "--record"]) == 0
    assert "recorded in" in capsys.readouterr().out
    m = json.loads((folder / "skill.json").read_text())["stages"]["track"]["metrics"]
    committed = json.loads((SKILLS / "jump" / "skill.json").read_text())["stages"]["track"]
    assert "stale" not in m and m["task_success"] == committed["metrics"]["task_success"]
    assert m["replay_matches_artifact"] is True
    # the record keeps what the learning commands read
    assert json.loads((folder / "skill.json").read_text())["stages"]["track"]["provenance"]


def test_evaluate_feedback_record_needs_the_standard_noise(tmp_path, capsys):
    argv = ["evaluate", "jump", "--stage", "feedback", "--record", "--noise-scale", "0.5"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--record" in err
