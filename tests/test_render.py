"""Rendering: GL backend, mp4/PNG output, tracking camera, ghost, arrows, ``terrain-runner play``.

Tests that draw pixels skip, with the RenderError message, on a machine with
no working offscreen GL; the ghost's physics and the camera filter need none.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import add_floor, build_humanoid_spec
from terrain_runner.cli import main
from terrain_runner.errors import InputError, RenderError
from terrain_runner.motion.clip import MotionClip
from terrain_runner.render import play
from terrain_runner.render.video import (
    GHOST_PREFIX,
    Arrow,
    SceneRenderer,
    TrackingCamera,
    VideoWriter,
    add_arrow,
    build_render_model,
    compose_strip,
    select_gl_backend,
    strip_indices,
    write_png,
)

W, H = 160, 120
MOCAP = Path(
    os.environ.get("TERRAIN_RUNNER_MOCAP", Path(__file__).resolve().parents[2] / "shared" / "mocap")
)


def scene_spec() -> mujoco.MjSpec:
    spec = build_humanoid_spec()
    add_floor(spec)
    return spec


@pytest.fixture(scope="module")
def gl():
    try:
        return select_gl_backend()
    except RenderError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def renderer(gl):
    with SceneRenderer(scene_spec(), width=W, height=H, ghost=True) as r:
        yield r


def tiny_deepmimic(path: Path, *, n: int = 12, dt: float = 1 / 30, loop: bool = True) -> Path:
    """A DeepMimic-format clip (Y-up, 44 values a frame): a slow walk-like leg swing."""
    frames = []
    ident = [1.0, 0.0, 0.0, 0.0]
    for i in range(n):
        ph = 2 * np.pi * i / (n - 1)

        def about_z(a):  # DeepMimic z is the lateral axis
            return [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]

        s = np.sin(ph)
        frame = [dt, 1.0 * i * dt, 0.86, 0.0, *ident, *ident, *ident]
        frame += [*about_z(0.3 * s), -0.2, *ident, *about_z(-0.2 * s), 0.3]
        frame += [*about_z(-0.3 * s), -0.2, *ident, *about_z(0.2 * s), 0.3]
        assert len(frame) == 44
        frames.append([float(v) for v in frame])
    path.write_text(json.dumps({"Loop": "wrap" if loop else "none", "Frames": frames}))
    return path


def read_video(path: Path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    with imageio.get_reader(os.fspath(path)) as r:
        return [np.asarray(f) for f in r]


# ---------------------------------------------------------------------------
# backend
# ---------------------------------------------------------------------------


def _python(code: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )


def test_backend_is_chosen_in_a_fresh_process(gl):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = (
        "import mujoco\n"  # mujoco imported first, as any of our modules does
        "from terrain_runner.render.video import select_gl_backend, SceneRenderer\n"
        "from terrain_runner.character.humanoid import build_humanoid_spec, add_floor\n"
        "s = build_humanoid_spec(); add_floor(s)\n"
        "b = select_gl_backend()\n"
        "img = SceneRenderer(s, width=32, height=32).render(s.compile().qpos0)\n"
        "print(b, img.shape, int(img.std() > 0))\n"
    )
    r = _python(code, env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[0] in ("egl", "osmesa")
    assert r.stdout.split()[-1] == "1"  # not a blank image


def test_backend_that_cannot_work_says_what_to_install():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"  # needs a display, and there is none
    code = (
        "from terrain_runner.render.video import SceneRenderer\n"
        "from terrain_runner.character.humanoid import build_humanoid_spec\n"
        "from terrain_runner.errors import RenderError\n"
        "try:\n"
        "    SceneRenderer(build_humanoid_spec(), width=32, height=32)\n"
        "except RenderError as e:\n"
        "    print('RenderError:', e)\n"
    )
    r = _python(code, env)
    assert "RenderError:" in r.stdout, r.stdout + r.stderr
    assert "MUJOCO_GL=glfw" in r.stdout
    assert "apt-get install libegl1 libgl1" in r.stdout and "libosmesa6" in r.stdout


# ---------------------------------------------------------------------------
# frames, video, strip
# ---------------------------------------------------------------------------


def test_render_video_decodes(renderer, tmp_path):
    q = renderer.model.qpos0[: renderer.scene_nq].copy()
    out = tmp_path / "tiny.mp4"
    with VideoWriter(out, fps=30) as v:
        for i in range(5):
            q[0] = 0.1 * i
            frame = renderer.render(q, dt=1 / 30)
            assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
            v.append(frame)
    assert v.n_frames == 5
    assert out.is_file() and out.stat().st_size > 0
    frames = read_video(out)
    assert len(frames) == 5
    assert frames[0].shape == (H, W, 3)
    assert frames[0].std() > 5  # a picture, not a blank


def test_video_writer_checks_frames_and_removes_partial_files(tmp_path):
    out = tmp_path / "bad.mp4"
    with pytest.raises(ValueError, match="even"):
        with VideoWriter(out) as v:
            v.append(np.zeros((16, 16, 3), np.uint8))
            v.append(np.zeros((15, 16, 3), np.uint8))
    assert not out.exists()
    with pytest.raises(ValueError, match="uint8"):
        VideoWriter(out).append(np.zeros((16, 16, 3)))


def test_strip_size_and_png(tmp_path):
    assert strip_indices(100, 10).tolist() == [0, 11, 22, 33, 44, 55, 66, 77, 88, 99]
    assert strip_indices(3, 10).tolist() == [0, 1, 2]
    frames = [np.full((H, W, 3), 20 * i, np.uint8) for i in range(10)]
    img = compose_strip(frames, crop=0.5, gap=4)
    assert img.shape == (H, 10 * 80 + 9 * 4, 3)
    assert (img[:, 80:84] == 255).all()  # the gap
    assert (img[:, 84 : 84 + 80] == 20).all()  # the second frame
    import imageio.v2 as imageio

    write_png(tmp_path / "s.png", img)
    assert imageio.imread(tmp_path / "s.png").shape == img.shape


# ---------------------------------------------------------------------------
# camera
# ---------------------------------------------------------------------------


def test_tracking_camera_follows_a_runner_without_lag_or_jitter():
    cam = TrackingCamera(tau=0.3, tau_z=1.0)
    rng = np.random.default_rng(0)
    dt, v = 1 / 30, 4.0
    cam.reset(np.array([0.0, 0.0, 0.9]))
    err, zs = [], []
    for k in range(1, 121):
        bounce = 0.05 * np.sin(2 * np.pi * 3 * k * dt)  # the bounce of a run
        target = np.array([v * k * dt, 0.0, 0.9 + bounce]) + rng.normal(0, 0.01, 3)
        look = cam.update(target, dt)
        err.append(np.linalg.norm(look[:2] - [v * k * dt, 0.0]))
        zs.append(look[2])
    assert max(err[-30:]) < 0.05  # no steady lag at constant speed
    assert np.ptp(zs[-60:]) < 0.3 * 0.1  # the bounce is filtered out
    # the camera looks at the look-at point from the requested direction
    c = mujoco.MjvCamera()
    cam.apply(c)
    assert np.allclose(c.lookat, cam.lookat) and c.azimuth == cam.azimuth


def test_renderer_camera_looks_at_the_root(renderer):
    q = renderer.model.qpos0[: renderer.scene_nq].copy()
    renderer.camera.reset(np.zeros(3))
    for k in range(60):
        q[0] = 2.0 * k / 30
        renderer.set_state(q)
        renderer.camera.update(renderer.target, 1 / 30)
    assert np.allclose(renderer.target[:2], q[:2])
    assert np.linalg.norm(renderer.camera.lookat[:2] - q[:2]) < 0.1


# ---------------------------------------------------------------------------
# ghost and arrows
# ---------------------------------------------------------------------------


def test_ghost_is_in_the_model_and_touches_nothing():
    model = build_render_model(scene_spec(), ghost=True)
    assert model.nq == 2 * skeleton.NQ and model.nu == skeleton.NU  # the ghost has no servos
    assert model.joint(GHOST_PREFIX + "root").qposadr[0] == skeleton.NQ
    ghost_body = model.body(GHOST_PREFIX + "pelvis").id
    is_ghost = np.zeros(model.nbody, bool)
    for b in range(model.nbody):
        root = b
        while model.body_parentid[root] != 0:
            root = model.body_parentid[root]
        is_ghost[b] = root == ghost_body
    ghost_geoms = is_ghost[model.geom_bodyid]
    assert ghost_geoms.sum() == len(skeleton.BODY_NAMES)  # one geom per body
    assert (model.geom_contype[ghost_geoms] == 0).all()
    assert (model.geom_conaffinity[ghost_geoms] == 0).all()
    assert (model.geom_rgba[ghost_geoms, 3] < 1).all()

    # both characters overlapping, on the floor, for 0.5 s
    data = mujoco.MjData(model)
    data.qpos[skeleton.NQ :] = data.qpos[: skeleton.NQ]
    touched_floor = False
    for _ in range(int(0.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        for c in data.contact[: data.ncon]:
            assert not ghost_geoms[c.geom1] and not ghost_geoms[c.geom2]
        touched_floor |= data.ncon > 0
    assert touched_floor  # the character itself does collide


def test_arrow_is_drawn(renderer):
    q = renderer.model.qpos0[: renderer.scene_nq].copy()
    plain = renderer.render(q)
    scene = mujoco.MjvScene(renderer.model, maxgeom=100)
    n = scene.ngeom
    assert add_arrow(scene, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    assert scene.ngeom == n + 1
    assert scene.geoms[n].type == mujoco.mjtGeom.mjGEOM_ARROW
    assert not add_arrow(scene, np.zeros(3), np.zeros(3))  # zero vector: nothing
    pushed = renderer.render(q, arrows=[Arrow((0.0, -1.0, 1.0), (0.0, 1.0, 0.3))])
    assert np.abs(pushed.astype(int) - plain).sum() > 0


def test_ghost_is_drawn(renderer):
    q = renderer.model.qpos0[: renderer.scene_nq].copy()
    renderer.camera.reset(np.array([0.0, 0.0, 0.9]))
    near = renderer.render(q)
    g = q.copy()
    g[1] += 50.0  # the ghost far out of view
    away = renderer.render(q, ghost_qpos=g)
    assert np.abs(near.astype(int) - away).sum() > 0


# ---------------------------------------------------------------------------
# play
# ---------------------------------------------------------------------------


def test_playback_clip_loops_to_the_requested_length(tmp_path):
    from terrain_runner.motion.deepmimic import load_deepmimic

    clip = load_deepmimic(tiny_deepmimic(tmp_path / "c.txt"))
    assert clip.loop and clip.duration < 1
    assert play.playback_clip(clip, None).duration >= play.MIN_LOOP_SECONDS
    assert play.playback_clip(clip, 1.5).duration >= 1.5
    assert play.frame_times(1.0, 30).shape == (31,)


def test_load_clip_dispatch(tmp_path):
    from terrain_runner.motion.deepmimic import load_deepmimic

    clip = load_deepmimic(tiny_deepmimic(tmp_path / "c.txt"))
    clip.save(tmp_path / "c.npz")
    back = play.load_clip(tmp_path / "c.npz")
    assert isinstance(back, MotionClip) and np.allclose(back.qpos, clip.qpos)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="other.npz"):
        play.load_clip(tmp_path / "other.npz")
    (tmp_path / "c.xyz").write_text("?")
    with pytest.raises(InputError, match="unknown clip format"):
        play.load_clip(tmp_path / "c.xyz")


def test_play_shipped_clip_writes_json_report(tmp_path):
    out = tmp_path / "run.json"
    assert main(["play", "run", "--simulate", "--seconds", "1.6", "--json", str(out)]) == 0
    import json

    rep = json.loads(out.read_text())
    assert rep["clip"] == "run" and rep["loop"] and rep["simulated"]
    assert 3.0 < rep["mean_speed_mps"] < 4.5
    # open loop, no feedback: the run falls within a cycle or two
    assert rep["fell"] and 0.1 < rep["fell_at_s"] < 1.6


def test_play_writes_video_and_strip(gl, tmp_path, capsys):
    clip = tiny_deepmimic(tmp_path / "walk.txt")
    out = tmp_path / "walk.mp4"
    size = ["--width", str(W), "--height", str(H), "--quiet"]
    assert main(["play", str(clip), "--video", str(out), "--seconds", "1.0", *size]) == 0
    frames = read_video(out)
    assert len(frames) == 31 and frames[0].shape == (H, W, 3)
    import imageio.v2 as imageio

    strip = imageio.imread(tmp_path / "walk.png")
    assert strip.shape == (H, 10 * (W // 2) + 9 * 4, 3)
    assert "wrote" in capsys.readouterr().err


def test_play_simulate(gl, tmp_path, capsys):
    clip = tiny_deepmimic(tmp_path / "walk.txt")
    out = tmp_path / "sim.mp4"
    strip = tmp_path / "strip.png"
    args = ["play", str(clip), "--simulate", "--video", str(out), "--strip", str(strip)]
    args += ["--seconds", "0.5", "--fps", "20", "--width", str(W), "--height", str(H), "--quiet"]
    assert main(args) == 0
    assert len(read_video(out)) == 11
    assert strip.is_file()
    assert "open loop" in capsys.readouterr().err


def test_simulate_clip_starts_at_the_clip(tmp_path):
    from terrain_runner.motion.deepmimic import load_deepmimic

    clip = load_deepmimic(tiny_deepmimic(tmp_path / "c.txt"))
    model = play.build_scene_spec(None).spec.compile()
    times = play.frame_times(0.3, 30)
    sim = play.simulate_clip(model, clip, times)
    assert sim.qpos.shape == (len(times), model.nq)
    assert np.allclose(sim.qpos[0, : skeleton.NQ], clip.qpos[0])
    assert np.allclose(sim.reference, clip.sample(times))
    # PD tracking from the clip's pose: still close to it after 0.3 s
    assert abs(sim.qpos[-1, 2] - sim.reference[-1, 2]) < 0.15


@pytest.mark.parametrize("name", ["missing.txt", "clip.xyz"])
def test_play_bad_input_exits_2_naming_the_file(tmp_path, capsys, name):
    path = tmp_path / name
    if name.endswith(".xyz"):
        path.write_text("hello")
    assert main(["play", str(path), "--video", str(tmp_path / "o.mp4")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.mp4").exists()


def test_play_viewer_without_display_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    clip = tiny_deepmimic(tmp_path / "walk.txt")
    assert main(["play", str(clip), "--viewer"]) == 2
    err = capsys.readouterr().err
    assert "display" in err and len(err.strip().splitlines()) == 1


@pytest.mark.skipif(not (MOCAP / "deepmimic").is_dir(), reason=f"no mocap clips at {MOCAP}")
def test_play_deepmimic_run(gl, tmp_path):
    out = tmp_path / "run.mp4"
    clip = MOCAP / "deepmimic" / "humanoid3d_run.txt"
    args = ["play", str(clip), "--video", str(out), "--seconds", "0.5", "--quiet"]
    assert main([*args, "--width", str(W), "--height", str(H)]) == 0
    assert len(read_video(out)) == 16


def test_clip_obstacle_is_added_to_the_scene():
    box = play._track_box({"center_xyz": [2.0, 0.0, 0.35], "size_xyz": [0.4, 1.6, 0.7]})
    assert box == ((2.0, 0.0, 0.35), (0.4, 1.6, 0.7))
    assert play._track_box({"center_xyz": [0, 0, 0], "size_xyz": [1, 1, 1], "yaw_rad": 0.3}) is None
    scene = play.build_scene_spec(None)
    play.add_clip_obstacle(scene.spec, box)
    m = scene.spec.compile()
    g = m.geom("clip_obstacle")
    assert np.allclose(m.geom_size[g.id], [0.2, 0.8, 0.35]) and m.geom_conaffinity[g.id] == 1


@pytest.mark.skipif(not (MOCAP / "cmu").is_dir(), reason=f"no mocap clips at {MOCAP}")
def test_play_bvh(gl, tmp_path):
    pytest.importorskip("terrain_runner.motion.bvh")
    pytest.importorskip("terrain_runner.motion.retarget")
    out = tmp_path / "cmu.mp4"
    args = ["play", str(MOCAP / "cmu" / "127_08_run.bvh"), "--video", str(out), "--quiet"]
    assert main([*args, "--seconds", "0.3", "--width", str(W), "--height", str(H)]) == 0
    assert len(read_video(out)) == 10


# ---------------------------------------------------------------------------
# play a skill folder (the tracking artifact)
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def skill_folder(tmp_path_factory):
    """A tiny tracking artifact without SAMCON: 0.4 s of the walk, zero offsets, on flat."""
    from terrain_runner.motion.load import load_clip
    from terrain_runner.sim.simulation import make_state
    from terrain_runner.tracking import artifact
    from terrain_runner.tracking.reference import build_reference
    from terrain_runner.tracking.track import scene_model

    folder = tmp_path_factory.mktemp("skills") / "walk"
    model = scene_model("flat")
    ref = build_reference(load_clip("walk").cut(0, 0.4), dt=model.opt.timestep)
    start = make_state(model, ref.qpos[0], ref.qvel[0])
    ctrl = ref.ctrl[:-1]
    rep = artifact.replay(model, start, ctrl, ref.fragment_steps)
    artifact.save_tracking(
        folder,
        {
            "start_state": start,
            "deltas": np.zeros((ref.n_fragments, skeleton.NU)),
            "ctrl": ctrl,
            "ref_qpos": ref.qpos,
            "ref_qvel": ref.qvel,
            "sim_qpos": rep.qpos,
            "sim_qvel": rep.qvel,
            "sim_contacts": rep.contacts,
            "frame_states": rep.frame_states,
            "fragment_cost": np.zeros(ref.n_fragments),
        },
    )
    artifact.write_stage(folder, "track", {"config": {"course": "flat"}})
    return folder, rep, ref


def test_skill_playback_samples_the_simulation_with_the_clip_as_ghost(skill_folder):
    folder, rep, ref = skill_folder
    pb = play.load_skill_playback(folder)
    assert pb.skill == "walk" and pb.course == "flat" and not pb.replayed
    assert pb.duration == pytest.approx(0.4)
    times = play.frame_times(pb.duration, 30)
    qpos, ghost = pb.frames(times)
    assert qpos.shape == (13, rep.qpos.shape[1]) and ghost.shape == (13, skeleton.NQ)
    step = np.round(times / pb.dt).astype(int)  # 30 fps from the 500 Hz grid
    assert np.array_equal(qpos, rep.qpos[step]) and np.array_equal(ghost, ref.qpos[step])
    # a fall is a body other than the feet touching the world
    contacts = np.zeros_like(rep.contacts)
    contacts[:, skeleton.BODY_NAMES.index(skeleton.FOOT_BODIES[0])] = 1
    contacts[100:, skeleton.BODY_NAMES.index("pelvis")] = 1
    fallen = play.SkillPlayback(**{**pb.__dict__, "contacts": contacts})
    assert fallen.fell_at() == pytest.approx(100 * pb.dt) and fallen.fell_at(0.1) is None


def test_play_skill_folder_writes_video_strip_and_report(gl, skill_folder, tmp_path, capsys):
    folder, rep, ref = skill_folder
    out, rep_json = tmp_path / "walk.mp4", tmp_path / "walk.json"
    args = ["play", str(folder), "--video", str(out), "--json", str(rep_json), "--fps", "20"]
    args += ["--ghost-offset", "1.0", "--width", str(W), "--height", str(H), "--quiet"]
    assert main(args) == 0
    frames = read_video(out)
    assert len(frames) == 9 and frames[0].shape == (H, W, 3)  # 0.4 s at 20 fps
    assert frames[0].std() > 5
    import imageio.v2 as imageio

    assert imageio.imread(tmp_path / "walk.png").shape == (H, 9 * (W // 2) + 8 * 4, 3)
    report = json.loads(rep_json.read_text())
    assert report["skill"] == "walk" and report["course"] == "flat"
    assert report["duration_s"] == pytest.approx(0.4) and report["frames"] == 9
    assert not report["replayed"] and report["replay_matches"] is None
    not_feet = [i for i, b in enumerate(skeleton.BODY_NAMES) if b not in skeleton.FOOT_BODIES]
    assert report["fell"] == bool(rep.contacts[:, not_feet].any())
    drift = np.linalg.norm(rep.qpos[:, :2] - ref.qpos[:, :2], axis=1).max()
    assert report["max_root_drift_m"] == pytest.approx(drift)
    assert "wrote" in capsys.readouterr().err


def test_play_skill_folder_replay_matches(skill_folder, tmp_path, capsys):
    folder, _, _ = skill_folder
    out = tmp_path / "r.json"
    assert main(["play", str(folder), "--replay", "--json", str(out)]) == 0
    assert "bit-identical" in capsys.readouterr().err
    report = json.loads(out.read_text())
    assert report["replayed"] and report["replay_matches"] is True


def test_play_skill_folder_without_artifact_exits_2(tmp_path, capsys):
    folder = tmp_path / "untracked"
    folder.mkdir()
    (folder / "skill.json").write_text('{"format_version": 1, "skill": "x", "stages": {}}')
    assert main(["play", str(folder), "--video", str(tmp_path / "o.mp4")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert str(folder) in err and "terrain-runner track" in err
    assert not (tmp_path / "o.mp4").exists()


def test_play_skill_folder_replay_reports_a_mismatch(skill_folder, tmp_path, capsys):
    import shutil

    from terrain_runner.tracking import artifact

    folder = tmp_path / "walk"
    shutil.copytree(skill_folder[0], folder)
    arrays = artifact.load_tracking(folder)
    arrays["sim_qpos"][-1, 0] += 1e-9  # not what the controls give
    artifact.save_tracking(folder, arrays)
    assert main(["play", str(folder), "--replay", "--json", str(tmp_path / "r.json")]) == 1
    assert "DIFFERS" in capsys.readouterr().err
    assert json.loads((tmp_path / "r.json").read_text())["replay_matches"] is False


def test_play_replay_on_another_engine_version_compares_within_tolerance(
    skill_folder, tmp_path, capsys
):
    """Recorded on another MuJoCo: one note line, rounding-size differences pass, exit 0."""
    import shutil

    from terrain_runner.tracking import artifact

    folder = tmp_path / "walk"
    shutil.copytree(skill_folder[0], folder)
    arrays = artifact.load_tracking(folder)
    arrays["sim_qpos"][-1, 0] += 1e-13  # what another version's rounding gives
    artifact.save_tracking(folder, arrays)
    artifact.write_stage(
        folder, "track", {"config": {"course": "flat"}, "provenance": {"mujoco": "0.0.1"}}
    )
    out = tmp_path / "r.json"
    assert main(["play", str(folder), "--replay", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "recorded with mujoco 0.0.1" in err and "within tolerance" in err
    report = json.loads(out.read_text())
    assert report["replay_matches"] is True and report["replay_exact"] is False
    arrays["sim_qpos"][-1, 0] += 1e-6  # a real difference still fails
    artifact.save_tracking(folder, arrays)
    assert main(["play", str(folder), "--replay", "--json", str(out)]) == 1
    assert "DIFFERS" in capsys.readouterr().err
