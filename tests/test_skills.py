"""The committed skill artifacts: they load, replay exactly, and do what their metrics say."""

import json
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.tracking import artifact
from terrain_runner.tracking.evaluate import ALLOWED_CONTACTS
from terrain_runner.tracking.metrics import fell
from terrain_runner.tracking.track import scene_model

SKILLS = Path(__file__).resolve().parents[1] / "skills"
TRACKED = sorted(p for p in SKILLS.glob("*") if (p / artifact.TRACK_FILE).is_file())


@pytest.mark.parametrize("folder", TRACKED, ids=[p.name for p in TRACKED])
def test_tracked_skill_replays_and_matches_its_metrics(folder):
    doc = json.loads((folder / artifact.SKILL_FILE).read_text())
    assert doc["format_version"] == artifact.FORMAT_VERSION
    entry = doc["stages"]["track"]
    assert entry["compute"]["core_seconds"] > 0
    assert entry["provenance"]["clip_source"]
    arrays = artifact.load_tracking(folder)
    model = scene_model(entry["config"]["course"])
    F = int(round(entry["config"]["samcon"]["fragment_duration"] / model.opt.timestep))
    rep = artifact.replay(model, arrays["start_state"], arrays["ctrl"], F)
    # a fresh model reproduces the stored simulated reference bit for bit on the
    # recorded engine version, and within artifact.REPLAY_RTOL on another one
    rule = artifact.replay_rule(entry)
    if rule.note:
        print(rule.note)
    rule.assert_close(rep.qpos, arrays["sim_qpos"])
    rule.assert_close(rep.frame_states, arrays["frame_states"])
    np.testing.assert_array_equal(rep.contacts, arrays["sim_contacts"])
    # and what the metrics claim about falling and drift holds
    m = entry["metrics"]
    f = fell(rep.contacts, rep.qpos, allowed=ALLOWED_CONTACTS[folder.name])
    assert (f is None) == (m["fell_at_s"] is None)
    drift = np.linalg.norm(rep.qpos[:, :2] - arrays["ref_qpos"][:, :2], axis=1).max()
    assert drift == pytest.approx(m["max_root_drift_m"], rel=1e-9)


def test_replay_rule_is_exact_on_the_recorded_engine_only():
    import mujoco

    stored = np.array([0.0, 1e-3, 2.0, -50.0])
    off = stored * (1 + 1e-12) + 1e-13  # what another engine version's rounding gives
    same = artifact.replay_rule({"provenance": {"mujoco": mujoco.__version__}})
    assert same.exact and same.note is None and same.rtol == 0
    assert same.close(stored, stored) and not same.close(off, stored)
    with pytest.raises(AssertionError):
        same.assert_close(off, stored)
    other = artifact.replay_rule({"provenance": {"mujoco": "0.0.1"}})
    assert not other.exact and other.rtol == artifact.REPLAY_RTOL
    assert len(other.note.splitlines()) == 1 and "0.0.1" in other.note
    assert other.close(off, stored) and not other.close(stored + 1e-6, stored)
    with pytest.raises(AssertionError):
        other.assert_close(stored + 1e-6, stored)
    assert artifact.replay_rule({}).exact  # nothing recorded: exact


def test_committed_skills_record_their_engine_version():
    """The engine the artifacts were made with is pinned in pyproject.toml."""
    import re

    pinned = re.search(r'"mujoco==([^"]+)"', (SKILLS.parent / "pyproject.toml").read_text()).group(
        1
    )
    for folder in TRACKED:
        stages = json.loads((folder / artifact.SKILL_FILE).read_text())["stages"]
        assert stages["track"]["provenance"]["mujoco"] == pinned, folder.name
        for name, entry in stages.items():  # an unfinished stage may have no provenance yet
            assert entry.get("provenance", {}).get("mujoco", pinned) == pinned, (folder.name, name)


def test_every_skill_folder_has_a_recipe():
    from terrain_runner.tracking.recipe import load_recipe

    folders = [p for p in SKILLS.iterdir() if p.is_dir()]
    assert {p.name for p in folders} >= {"run"}
    for p in folders:
        r = load_recipe(p / "recipe.yaml")
        assert r.skill == p.name
