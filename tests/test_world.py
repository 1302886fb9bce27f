"""The course in MuJoCo, tested through physics: a probe must or must not touch."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from terrain_runner.character.humanoid import HumanoidConfig
from terrain_runner.world import (
    OBSTACLE_RGBA,
    Course,
    Obstacle,
    build_scene,
    compile_scene,
    get_course,
    scene_obstacle_geoms,
    scene_world_geoms,
    single_obstacle_course,
)

R = 0.05  # probe radius (m)
DROP = 0.25  # probes start this far above where they should come to rest (m)


def geom_id(model: mujoco.MjModel, name: str) -> int:
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    assert g >= 0, name
    return g


def drop_probes(
    course: Course, probes: list[tuple[float, float, float]], *, seconds: float = 0.8
) -> tuple[mujoco.MjModel, mujoco.MjData, list[int]]:
    """Drop one free sphere per ``(x, y, rest_z)`` onto the scene and simulate.

    Probes collide like the character (contype=1, conaffinity=0): with the
    world, not with each other or with the humanoid. Returns the model, the
    data after ``seconds`` and each probe's geom id.
    """
    spec = build_scene(course)
    for k, (x, y, z) in enumerate(probes):
        body = spec.worldbody.add_body(name=f"probe_{k}", pos=np.array([x, y, z + R + DROP]))
        body.add_freejoint()
        body.add_geom(
            name=f"probe_{k}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=np.array([R, 0, 0]),
            mass=0.2,
            contype=1,
            conaffinity=0,
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=int(seconds / model.opt.timestep))
    return model, data, [geom_id(model, f"probe_{k}") for k in range(len(probes))]


def touching(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> set[int]:
    """Geoms in contact with ``geom``."""
    out = set()
    for c in data.contact[: data.ncon]:
        if geom in (c.geom1, c.geom2):
            out.add(c.geom2 if c.geom1 == geom else c.geom1)
    return out


def assert_rests_on(model, data, probe: int, z: float, geom: int, *, label: str) -> None:
    pos = data.geom_xpos[probe]
    assert pos[2] == pytest.approx(z + R, abs=3e-3), label
    assert touching(model, data, probe) == {geom}, label


def test_default_course_probes():
    """On each obstacle's top it rests at the top; beside it, on the ground."""
    course = get_course("default")
    floor = (0.0, "floor")
    # (label, x, y, resting height, geom it must touch)
    cases = [
        ("start platform", 0.5, 1.0, 1.0, "terrain_0"),
        ("before the riser", 14.7, 0.0, 1.0, "terrain_0"),
        ("step top", 15.3, 0.0, 1.5, "obstacle_0_step"),
        ("beside the step", 20.0, 2.3, *floor),
        ("vault top", 33.2, 0.0, 2.3, "obstacle_1_vault"),
        ("beside the vault, on the step", 33.2, 1.0, 1.5, "obstacle_0_step"),
        ("just before the vault", 32.9, 0.0, 1.5, "obstacle_0_step"),
        ("just past the vault", 33.5, 0.0, 1.5, "obstacle_0_step"),
        ("ledge top", 51.7, 0.0, 1.5, "obstacle_2_ledge"),
        ("beside the ledge", 51.0, -2.3, *floor),
        ("below the edge", 52.3, 0.0, *floor),
        ("run-out", 70.0, 0.0, *floor),
        ("past the course end", 73.0, 0.0, *floor),
    ]
    model, data, probes = drop_probes(course, [(x, y, z) for _, x, y, z, _ in cases])
    for (label, x, y, z, name), probe in zip(cases, probes, strict=True):
        assert_rests_on(model, data, probe, z, geom_id(model, name), label=label)
        if y == 0.0:  # on the centre line, the course's own numbers agree
            assert course.surface_height(x) == pytest.approx(z), label


@pytest.mark.parametrize("skill", ["jump", "vault", "drop-roll"])
def test_single_obstacle_probes(skill):
    """On top of the one obstacle, beside it, and on the floor before (past) it."""
    course = single_obstacle_course(skill)
    (o,) = course.obstacles
    assert o.width is not None
    on = o.x - 0.2 if o.type == "ledge" else o.x + 0.2
    off = o.x + 0.3 if o.type == "ledge" else o.x - 0.3  # past the edge / before the face
    top = f"obstacle_0_{o.type}"
    cases = [
        (on, 0.0, course.top_height(0), top),
        (on, o.width / 2 + 0.3, 0.0, "floor"),
        (off, 0.0, 0.0, "floor"),
    ]
    assert course.ground_height(off) == 0.0
    model, data, probes = drop_probes(course, [(x, y, z) for x, y, z, _ in cases])
    for (x, y, z, name), probe in zip(cases, probes, strict=True):
        assert_rests_on(model, data, probe, z, geom_id(model, name), label=f"{skill} {x} {y}")


def test_jump_height_override_probe():
    course = single_obstacle_course("jump", 0.3)
    model, data, (probe,) = drop_probes(course, [(16.0, 0.0, 0.3)])
    assert_rests_on(model, data, probe, 0.3, geom_id(model, "obstacle_0_step"), label="0.3 m step")


def test_yawed_vault_probe():
    """A vault box turned 30 degrees about its near-face centre."""
    o = Obstacle("vault", 10.0, 0.8, depth=0.4, width=1.6, yaw=30.0)
    course = Course("yawed", obstacles=(o,))
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    centre = (10.0 + 0.2 * c, 0.2 * s)
    # the corner region the unrotated box would cover, but the turned one does not
    corner = (10.05, -0.75)
    lx, ly = (corner[0] - 10.0) * c + corner[1] * s, -(corner[0] - 10.0) * s + corner[1] * c
    assert not (0 <= lx <= 0.4 and abs(ly) <= 0.8)
    model, data, probes = drop_probes(course, [(*centre, 0.8), (*corner, 0.0)])
    box = geom_id(model, "obstacle_0_vault")
    assert_rests_on(model, data, probes[0], 0.8, box, label="yawed top")
    assert_rests_on(model, data, probes[1], 0.0, geom_id(model, "floor"), label="yawed corner")


def test_scene_geoms():
    cfg = HumanoidConfig(friction=0.9)
    course = get_course("default")
    model = compile_scene(course, humanoid_cfg=cfg)
    mapping = scene_obstacle_geoms(model)
    assert sorted(mapping) == [0, 1, 2]
    rgba = {}
    for i, o in enumerate(course.obstacles):
        (g,) = mapping[i]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) == f"obstacle_{i}_{o.type}"
        assert model.geom_bodyid[g] == 0  # static, in the world body
        assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
        assert (model.geom_contype[g], model.geom_conaffinity[g]) == (0, 1)
        assert model.geom_friction[g][0] == pytest.approx(0.9)
        # visible: a material of the type's colour, opaque, in a shown group
        mat = model.geom_matid[g]
        assert mat >= 0
        assert model.mat_rgba[mat] == pytest.approx(OBSTACLE_RGBA[o.type])
        assert model.mat_rgba[mat][3] == 1.0 and model.geom_group[g] < 3
        rgba[o.type] = tuple(model.mat_rgba[mat])
    assert len(set(rgba.values())) == 3  # distinct colours per type
    world = scene_world_geoms(model)
    assert geom_id(model, "floor") in world and geom_id(model, "terrain_0") in world
    assert set(g for ids in mapping.values() for g in ids) <= set(world)
    # the vault box sits on the step top: 1.5 m to 2.3 m
    (v,) = mapping[1]
    assert model.geom_pos[v][2] - model.geom_size[v][2] == pytest.approx(1.5)
    assert model.geom_pos[v][2] + model.geom_size[v][2] == pytest.approx(2.3)


def test_runner_starts_on_start_ground():
    """At x = 0 facing +x, soles on the start platform, touching nothing else."""
    for course in (get_course("default"), get_course("flat"), single_obstacle_course("drop-roll")):
        model = compile_scene(course)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        root = data.xpos[model.body("pelvis").id]
        assert root[:2] == pytest.approx([0.0, 0.0])
        # facing +x: the toes are ahead of the heels
        toe, heel = data.site("right_toe").xpos, data.site("right_heel").xpos
        assert toe[0] > heel[0]
        ground = course.ground_height(0.0)
        assert toe[2] == pytest.approx(ground, abs=1e-6)
        mujoco.mj_step(model, data, nstep=10)
        world = set(scene_world_geoms(model))
        start = course.segments[0]
        expected = geom_id(model, "floor") if ground == 0.0 else None
        touched = set()
        for c in data.contact[: data.ncon]:
            touched |= {c.geom1, c.geom2} & world
        assert len(touched) == 1, course.name
        if expected is not None:
            assert touched == {expected}
        else:
            assert start.height == ground


def test_default_scene_from_none():
    model = compile_scene()
    assert model.nbody > 1 and sorted(scene_obstacle_geoms(model)) == [0, 1, 2]
    assert model.opt.timestep == HumanoidConfig().timestep


def test_obstacles_are_not_the_characters_colours():
    """No obstacle looks like the character's tan-orange or the ghost's blue, nor like another."""
    from terrain_runner.render.video import GHOST_RGBA

    character = (0.85, 0.62, 0.45)
    cols = {k: np.array(v[:3]) for k, v in OBSTACLE_RGBA.items()}
    for kind, c in cols.items():
        for other in (character, GHOST_RGBA[:3]):
            assert np.linalg.norm(c - np.array(other)) > 0.25, kind
    kinds = list(cols)
    for i, a in enumerate(kinds):
        for b in kinds[i + 1 :]:
            assert np.linalg.norm(cols[a] - cols[b]) > 0.2, (a, b)
