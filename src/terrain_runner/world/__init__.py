"""The world: parkour courses (:mod:`.course`) and the MuJoCo scene built from them (:mod:`.build`)."""

from terrain_runner.world.build import (
    OBSTACLE_RGBA,
    build_scene,
    compile_scene,
    obstacle_geom_name,
    scene_obstacle_geoms,
    scene_world_geoms,
)
from terrain_runner.world.course import (
    OBSTACLE_TYPES,
    SKILL_OF_TYPE,
    TYPE_OF_SKILL,
    Course,
    Obstacle,
    Segment,
    course_path,
    courses_dir,
    flat_course,
    get_course,
    list_courses,
    load_course,
    single_obstacle_course,
)

__all__ = [
    "OBSTACLE_RGBA",
    "OBSTACLE_TYPES",
    "SKILL_OF_TYPE",
    "TYPE_OF_SKILL",
    "Course",
    "Obstacle",
    "Segment",
    "build_scene",
    "compile_scene",
    "course_path",
    "courses_dir",
    "flat_course",
    "get_course",
    "list_courses",
    "load_course",
    "obstacle_geom_name",
    "scene_obstacle_geoms",
    "scene_world_geoms",
    "single_obstacle_course",
]
