"""Build a course into the MuJoCo scene, with ``MjSpec``.

The scene is the floor (:func:`~terrain_runner.character.humanoid.add_floor`),
the humanoid (:func:`~terrain_runner.character.humanoid.build_humanoid_spec`),
standing at x = 0 facing +x on the course's start ground, and one static box
geom per stretch of raised ground and per vault box. World geoms collide with
the character only (contype=0, conaffinity=1; the character's geoms are
contype=1, conaffinity=0), with the humanoid config's friction.

Geom names:

- ``obstacle_<i>_<type>``: obstacle ``i`` of the course (``i`` from 0): a
  step's raised ground from its riser on, a vault box, a ledge's platform
  (the last ``depth`` metres before its edge);
- ``terrain_<k>``: raised ground that no obstacle owns (a start platform,
  ground that stays raised after a drop);
- ``floor``: the plane z = 0.

Each type has its own material (:data:`OBSTACLE_RGBA`), so a renderer shows
them apart.
"""

from __future__ import annotations

import math
import os
import re

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig, add_floor, build_humanoid_spec
from terrain_runner.world.course import OBSTACLE_TYPES, Course, get_course

#: Colour of each obstacle type and of plain raised terrain (RGBA).
#: Muted green, violet and teal, told apart by hue (a picture shows which
#: obstacle is which), and none of them the character's tan-orange or the
#: ghost's blue.
OBSTACLE_RGBA: dict[str, tuple[float, float, float, float]] = {
    "step": (0.40, 0.62, 0.38, 1.0),
    "vault": (0.58, 0.44, 0.68, 1.0),
    "ledge": (0.28, 0.56, 0.54, 1.0),
    "terrain": (0.62, 0.62, 0.58, 1.0),
}
#: Name of the course shipped as the default.
DEFAULT_COURSE = "default"

_OBSTACLE_NAME = re.compile(r"obstacle_(\d+)_(" + "|".join(OBSTACLE_TYPES) + r")")


def obstacle_geom_name(index: int, type_: str) -> str:
    """The geom name of obstacle ``index`` of type ``type_``: ``obstacle_<i>_<type>``."""
    return f"obstacle_{index}_{type_}"


def _resolve(course: Course | str | os.PathLike | None) -> Course:
    if course is None:
        return get_course(DEFAULT_COURSE)
    if isinstance(course, Course):
        return course
    return get_course(course)


def _materials(spec: mujoco.MjSpec) -> None:
    for kind, rgba in OBSTACLE_RGBA.items():
        spec.add_material(
            name=f"obstacle_{kind}",
            rgba=np.array(rgba),
            specular=0.2,
            shininess=0.3,
            reflectance=0.0,
        )


def _box(
    spec: mujoco.MjSpec,
    *,
    name: str,
    kind: str,
    centre: tuple[float, float, float],
    half: tuple[float, float, float],
    yaw_deg: float = 0.0,
    friction: float,
) -> None:
    """Add a static world box: centre and half sizes in m, yaw in degrees about z."""
    a = math.radians(yaw_deg) / 2
    g = spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=np.array(centre, float),
        quat=np.array([math.cos(a), 0.0, 0.0, math.sin(a)]),
        size=np.array(half, float),
        contype=0,
        conaffinity=1,
        condim=3,
        material=f"obstacle_{kind}",
    )
    g.friction = np.array([friction, 0.005, 0.0001])
    g.rgba = np.array(OBSTACLE_RGBA[kind])


def build_scene(
    course: Course | str | os.PathLike | None = None,
    *,
    humanoid_cfg: HumanoidConfig | None = None,
) -> mujoco.MjSpec:
    """Return the ``MjSpec`` of the humanoid on ``course``.

    Args:
        course: a :class:`Course`, a shipped course's name, a course file's
            path, or ``None`` for the shipped ``default`` course.
        humanoid_cfg: the character; its ``friction`` is the obstacles' too.

    The humanoid's root is lifted by the ground height at x = 0, so that it
    stands on the course's start ground. Add probes or sensors to the spec
    before compiling it.
    """
    course = _resolve(course)
    cfg = humanoid_cfg or HumanoidConfig()
    spec = build_humanoid_spec(cfg)
    spec.modelname = f"terrain_runner_{course.name}"
    add_floor(spec, friction=cfg.friction)
    _materials(spec)

    # Raised ground: one full-height box per stretch, named after its owner.
    k = 0
    for seg in course.segments:
        if seg.height <= 0.0:
            continue
        if seg.owner is None:
            name, kind, y, width = f"terrain_{k}", "terrain", 0.0, course.width
            k += 1
        else:
            o = course.obstacles[seg.owner]
            name, kind, y, width = obstacle_geom_name(seg.owner, o.type), o.type, o.y, o.width
        assert width is not None
        _box(
            spec,
            name=name,
            kind=kind,
            centre=((seg.x0 + seg.x1) / 2, y, seg.height / 2),
            half=((seg.x1 - seg.x0) / 2, width / 2, seg.height / 2),
            friction=cfg.friction,
        )

    # Vault boxes: standing on the ground, rotated about their near-face centre.
    for i, o in enumerate(course.obstacles):
        if o.type != "vault":
            continue
        assert o.depth is not None and o.width is not None
        c, s = math.cos(math.radians(o.yaw)), math.sin(math.radians(o.yaw))
        base = course.base_height(i)
        _box(
            spec,
            name=obstacle_geom_name(i, "vault"),
            kind="vault",
            centre=(o.x + c * o.depth / 2, o.y + s * o.depth / 2, base + o.height / 2),
            half=(o.depth / 2, o.width / 2, o.height / 2),
            yaw_deg=o.yaw,
            friction=cfg.friction,
        )

    # The hand-box joint of the vault (§4.2; the one exception to "only the
    # servos move the character"): a ball-and-socket (connect) constraint per
    # hand to the world, inactive until the feedback stage switches it on at
    # the hand's first contact with the box, with its anchor at that point,
    # and off once the CoM has passed it.
    if any(o.type == "vault" for o in course.obstacles):
        for hand in skeleton.HAND_BODIES:
            spec.add_equality(
                name=f"grip_{hand}",
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=hand,
                name2="world",
                active=False,
                data=np.zeros(12),  # anchor: the hand body origin; set per trial
                solref=[0.008, 1.0],  # stiff: a held hand, not a spring (>= 2 steps)
            )

    # Touch sensors: does a character body touch a vault box (the tracking
    # cost and the vault's success criterion ask which body touches it).
    for i, o in enumerate(course.obstacles):
        if o.type != "vault":
            continue
        for body in skeleton.BODY_NAMES:
            spec.add_sensor(
                name=f"touch_{i}_{body}",
                type=mujoco.mjtSensor.mjSENS_CONTACT,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                objname=body,
                reftype=mujoco.mjtObj.mjOBJ_GEOM,
                refname=obstacle_geom_name(i, "vault"),
                intprm=[1, 0, 1],  # data = found, reduce = none, num = 1
            )

    # The runner starts at x = 0 facing +x, on the start ground.
    pelvis = spec.body("pelvis")
    pelvis.pos = np.array(pelvis.pos) + np.array([0.0, 0.0, course.ground_height(0.0)])
    return spec


def compile_scene(
    course: Course | str | os.PathLike | None = None,
    *,
    humanoid_cfg: HumanoidConfig | None = None,
) -> mujoco.MjModel:
    """Compile :func:`build_scene` (same arguments) into an ``MjModel``."""
    return build_scene(course, humanoid_cfg=humanoid_cfg).compile()


def scene_obstacle_geoms(model: mujoco.MjModel) -> dict[int, tuple[int, ...]]:
    """Map each obstacle index to its geom ids, found by the names ``obstacle_<i>_<type>``.

    E.g. ``scene_obstacle_geoms(model)[1]`` are the geoms of the vault box of
    the default course: did the hand touch them?
    """
    out: dict[int, list[int]] = {}
    for g in range(model.ngeom):
        m = _OBSTACLE_NAME.fullmatch(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "")
        if m:
            out.setdefault(int(m.group(1)), []).append(g)
    return {i: tuple(ids) for i, ids in sorted(out.items())}


def scene_world_geoms(model: mujoco.MjModel) -> tuple[int, ...]:
    """Ids of every static world geom the character can touch: floor, terrain, obstacles."""
    return tuple(
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == 0 and model.geom_conaffinity[g] and not model.geom_contype[g]
    )


def scene_model(course: str) -> mujoco.MjModel:
    """The compiled scene of a course (name or file), as the stages simulate it."""
    return compile_scene(get_course(course))
