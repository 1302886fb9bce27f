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
    # a fresh model reproduces the stored simulated reference bit for bit
    np.testing.assert_array_equal(rep.qpos, arrays["sim_qpos"])
    np.testing.assert_array_equal(rep.contacts, arrays["sim_contacts"])
    # and what the metrics claim about falling and drift holds
    m = entry["metrics"]
    f = fell(rep.contacts, rep.qpos, allowed=ALLOWED_CONTACTS[folder.name])
    assert (f is None) == (m["fell_at_s"] is None)
    drift = np.linalg.norm(rep.qpos[:, :2] - arrays["ref_qpos"][:, :2], axis=1).max()
    assert drift == pytest.approx(m["max_root_drift_m"], rel=1e-9)


def test_every_skill_folder_has_a_recipe():
    from terrain_runner.tracking.recipe import load_recipe

    folders = [p for p in SKILLS.iterdir() if p.is_dir()]
    assert {p.name for p in folders} >= {"run"}
    for p in folders:
        r = load_recipe(p / "recipe.yaml")
        assert r.skill == p.name
