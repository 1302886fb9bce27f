"""``terrain-runner demo``: its report against facts it does not compute itself.

The demo runs once, small and short, and the test checks its JSON against the
mp4 as imageio reads it back, the skill folders and course files as they are
on disk, ``play SKILL --feedback`` run separately, and the pixels: in every
frame of a skill's segment, its obstacle's colour is in view.
"""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
import yaml

from terrain_runner.cli import main
from terrain_runner.errors import RenderError
from terrain_runner.render.video import select_gl_backend

REPO = Path(__file__).resolve().parents[1]
COURSES = REPO / "src" / "terrain_runner" / "data" / "courses"
W, H, FPS, HOLD = 128, 72, 10, 0.2
SKILLS = ["jump", "vault", "drop-roll"]
#: The obstacle's colour in a frame (build.OBSTACLE_RGBA, shaded), by course obstacle type;
#: the character's tan (0.85, 0.62, 0.45) is none of them.
COLOUR = {
    "step": lambda r, g, b: (g - r > 35) & (g - b > 35),  # green
    "vault": lambda r, g, b: (b - g > 35) & (r - g > 20),  # violet
    "ledge": lambda r, g, b: (g - r > 45) & (b - r > 45) & (np.abs(g - b) < 25),  # teal
}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    try:
        select_gl_backend()
    except RenderError as e:
        pytest.skip(str(e))
    out = tmp_path_factory.mktemp("demo")
    video, report = out / "demo.mp4", out / "demo.json"
    args = ["demo", "--video", str(video), "--json", str(report)]
    args += ["--width", str(W), "--height", str(H), "--fps", str(FPS), "--hold", str(HOLD)]
    assert main(args) == 0
    with imageio.get_reader(str(video), format="FFMPEG") as reader:
        frames = np.array([f for f in reader])  # list() asks its length: inf
    return json.loads(report.read_text()), frames, out


def _course_of(skill: str) -> dict:
    doc = json.loads((REPO / "skills" / skill / "skill.json").read_text())
    name = doc["stages"]["track"]["config"]["course"]
    return yaml.safe_load((COURSES / f"{name}.yaml").read_text()) | {"_name": name}


def test_demo_frame_counts_match_the_video(demo):
    rep, frames, out = demo
    assert frames.shape[1:] == (H, W, 3)
    assert rep["frames"] == len(frames)
    assert rep["video_s"] == pytest.approx(len(frames) / FPS)
    first = 0
    for s in rep["skills"]:
        assert s["first_frame"] == first
        # one frame per 1/fps of the simulation, both ends included, then the hold
        assert s["hold_frames"] == round(HOLD * FPS)
        assert s["frames"] == int(np.floor(s["simulated_s"] * FPS + 1e-6)) + 1 + s["hold_frames"]
        first += s["frames"]
    assert first == len(frames)
    strip = imageio.imread(out / "demo.png")
    assert strip.shape[0] == 3 * H + 2 * 4  # one row per skill


def test_demo_reports_each_skill_on_its_course(demo):
    rep, _, _ = demo
    assert [s["skill"] for s in rep["skills"]] == SKILLS
    for s in rep["skills"]:
        course = _course_of(s["skill"])
        assert s["course"] == course["_name"]
        (obstacle,) = course["obstacles"]
        assert s["obstacle_height_m"] == pytest.approx(obstacle["height"])
        # the whole tracked reference: its fragments times the fragment length
        doc = json.loads((REPO / "skills" / s["skill"] / "skill.json").read_text())
        frag = doc["stages"]["track"]["config"]["samcon"]["fragment_duration"]
        with np.load(REPO / "skills" / s["skill"] / "tracking.npz", allow_pickle=False) as z:
            K = len(z["frame_states"]) - 1
        assert s["simulated_s"] == pytest.approx(K * frag)
        assert s["success"] == all(s["task_check"].values())
        assert s["task_check"]["no_fall"] == (not s["fell"])
        assert s["fell"] == (s["fell_at_s"] is not None)
        assert s["result"].startswith("succeeds" if s["success"] else "fails")
    assert rep["succeeded"] == sum(s["success"] for s in rep["skills"])


def test_demo_agrees_with_play_feedback(demo, tmp_path):
    """The same controller as `play SKILL --feedback` from the exact start: the same falls."""
    rep, _, _ = demo
    for s in rep["skills"]:
        out = tmp_path / f"{s['skill']}.json"
        assert (
            main(["play", str(REPO / "skills" / s["skill"]), "--feedback", "--json", str(out)]) == 0
        )
        played = json.loads(out.read_text())
        assert played["closed_loop_fell_at_s"] == s["fell_at_s"]
        assert played["closed_loop_success"] == s["success"]
        assert played["controller"] == s["controller"]


def test_demo_shows_each_obstacle_in_every_frame(demo):
    rep, frames, _ = demo
    f = frames.astype(int)
    for s in rep["skills"]:
        (obstacle,) = _course_of(s["skill"])["obstacles"]
        seg = f[s["first_frame"] : s["first_frame"] + s["frames"]]
        seen = COLOUR[obstacle["type"]](seg[..., 0], seg[..., 1], seg[..., 2]).mean(axis=(1, 2))
        assert seen.min() > 0.005, f"{s['skill']}: no obstacle in frame {int(seen.argmin())}"
        for other, is_colour in COLOUR.items():  # the other skills' obstacles are not there
            if other != obstacle["type"]:
                assert is_colour(seg[..., 0], seg[..., 1], seg[..., 2]).mean() < 0.005


def test_demo_needs_an_output(capsys):
    assert main(["demo"]) == 2
    assert "nothing to do" in capsys.readouterr().err
