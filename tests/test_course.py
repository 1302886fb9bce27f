"""Course schema: loading, validation errors (message and line), terrain queries."""

from __future__ import annotations

import dataclasses
import itertools
import textwrap
from pathlib import Path

import pytest

from terrain_runner.errors import CourseError
from terrain_runner.world import (
    Course,
    Obstacle,
    course_path,
    courses_dir,
    flat_course,
    get_course,
    list_courses,
    load_course,
    single_obstacle_course,
)

SHIPPED = ("default", "drop-roll", "flat", "jump", "vault")


def write(tmp_path: Path, text: str, name: str = "course.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"))
    return p


def load_error(tmp_path: Path, text: str) -> CourseError:
    p = write(tmp_path, text)
    with pytest.raises(CourseError) as e:
        load_course(p)
    err = e.value
    # one line, naming the file (and the line, when known)
    assert "\n" not in str(err)
    assert str(err).startswith(f"{p}:")
    assert err.path == str(p)
    return err


# --- round trip ----------------------------------------------------------------


def test_round_trip_every_field(tmp_path):
    course = Course(
        "mixed",
        description="every field",
        start_height=0.75,
        length=90.0,
        width=5.0,
        obstacles=(
            Obstacle("step", 10.0, 0.4, depth=8.0, width=3.0, y=0.5),
            Obstacle("vault", 30.0, 0.9, depth=0.5, width=1.2, y=-0.3, yaw=20.0),
            Obstacle("step", 45.0, 0.6),
            Obstacle("ledge", 60.0, 1.2, depth=3.0),
        ),
    )
    again = load_course(course.save(tmp_path / "mixed.yaml"))
    assert again == course
    assert Course.from_dict(course.to_dict()) == course
    # defaults are made explicit, and survive a second trip
    assert again.to_dict() == course.to_dict()
    assert again.obstacles[1].yaw == 20.0 and again.obstacles[2].depth is None


def test_round_trip_shipped(tmp_path):
    for name in SHIPPED:
        course = get_course(name)
        assert load_course(course.save(tmp_path / f"{name}.yaml")) == course


def test_defaults_resolved():
    o = Obstacle("vault", 5, 1)
    assert (o.x, o.height, o.depth, o.width) == (5.0, 1.0, 0.4, 1.6)
    assert isinstance(o.x, float)
    assert Obstacle("step", 5, 0.3).depth is None
    assert Obstacle("ledge", 5, 1.0).depth == 2.0
    # a lone ledge starts on a platform tall enough to drop onto the floor
    c = Course("c", obstacles=[Obstacle("ledge", 10, 1.2)])
    assert isinstance(c.obstacles, tuple)
    assert c.start_height == 1.2 and c.length == 30.0
    assert c.ground_height(0.0) == 1.2 and c.ground_height(10.0) == 0.0


def test_frozen():
    o = Obstacle("step", 5, 0.3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.height = 1.0  # type: ignore[misc]


# --- validation errors: message and line -----------------------------------------

GOOD_HEAD = """
name: test
obstacles:
  - type: step
    x: 10.0
    height: 0.5
"""


@pytest.mark.parametrize(
    ("tail", "line", "message"),
    [
        # negative and zero sizes
        (
            "  - type: vault\n    x: 20\n    height: -0.8\n",
            6,
            "obstacle 1 (vault): height must be positive (m), got -0.8",
        ),
        (
            "  - type: vault\n    x: 20\n    height: 0.8\n    depth: 0\n",
            6,
            "obstacle 1 (vault): depth must be positive (m), got 0",
        ),
        (
            "  - type: vault\n    x: 20\n    height: 0.8\n    width: -1.6\n",
            6,
            "obstacle 1 (vault): width must be positive (m), got -1.6",
        ),
        # overlapping obstacles
        (
            "  - type: vault\n    x: 20\n    height: 0.8\n  - type: vault\n    x: 20.2\n    height: 0.8\n",
            9,
            "obstacle 2 (vault): spans x = 20.2..20.6 m and overlaps obstacle 1 (vault) "
            "at x = 20..20.4 m; expected obstacles apart along x",
        ),
        (
            "  - type: ledge\n    x: 11.0\n    height: 0.5\n",
            6,
            "obstacle 1 (ledge): spans x = 9..11 m and overlaps obstacle 0 (step) at x = 10..10 m",
        ),
        # unknown type
        (
            "  - type: wall\n    x: 20\n    height: 0.8\n",
            6,
            "obstacle 1: unknown type 'wall'; expected one of step, vault, ledge",
        ),
        # missing field
        (
            "  - type: vault\n    x: 20\n",
            6,
            "obstacle 1 (vault): missing field 'height' (m)",
        ),
        (
            "  - x: 20\n    height: 0.8\n",
            6,
            "obstacle 1: missing field 'type'",
        ),
        # wrong value type
        (
            "  - type: vault\n    x: 20\n    height: high\n",
            6,
            "obstacle 1 (vault): height must be a number (m), got 'high'",
        ),
        (
            "  - type: vault\n    x: [20]\n    height: 0.8\n",
            6,
            "obstacle 1 (vault): x must be a number (m), got [20]",
        ),
        (
            "  - type: vault\n    x: 20\n    height: true\n",
            6,
            "obstacle 1 (vault): height must be a number (m), got True",
        ),
        (
            "  - [vault, 20, 0.8]\n",
            6,
            "obstacle 1: expected a mapping with type, x, height, got list",
        ),
        # unknown field
        (
            "  - type: vault\n    x: 20\n    hieght: 0.8\n",
            6,
            "obstacle 1 (vault): unknown field 'hieght'; expected some of type, x, height",
        ),
        # heights outside a sane range
        (
            "  - type: vault\n    x: 20\n    height: 2.5\n",
            6,
            "obstacle 1 (vault): height must be between 0.1 and 2 m for a vault, got 2.5",
        ),
        (
            "  - type: step\n    x: 20\n    height: 0.01\n",
            6,
            "obstacle 1 (step): height must be between 0.05 and 1.5 m for a step, got 0.01",
        ),
        (
            "  - type: ledge\n    x: 20\n    height: 7\n",
            6,
            "obstacle 1 (ledge): height must be between 0.1 and 5 m for a ledge, got 7",
        ),
        # other checks
        (
            "  - type: vault\n    x: 5\n    height: 0.8\n",
            6,
            "obstacle 1 (vault): x = 5 m comes before obstacle 0; list obstacles in order of x",
        ),
        (
            "  - type: step\n    x: 20\n    height: 0.5\n    yaw: 10\n",
            6,
            "obstacle 1 (step): yaw is only supported for a vault",
        ),
        (
            "  - type: vault\n    x: 20\n    height: 0.8\n    yaw: 60\n",
            6,
            "obstacle 1 (vault): yaw must be within +-45 degrees, got 60",
        ),
    ],
)
def test_obstacle_errors(tmp_path, tail, line, message):
    err = load_error(tmp_path, GOOD_HEAD.lstrip("\n") + tail)
    assert err.line == line
    assert message in err.message
    assert str(err).startswith(f"{err.path}:{line}: obstacle ")


def test_error_line_of_first_obstacle(tmp_path):
    err = load_error(
        tmp_path,
        """
        # a comment
        name: test

        obstacles:
          - type: vault
            x: 0.5
            height: 0.8
        """,
    )
    assert err.line == 5
    assert err.message == (
        "obstacle 0 (vault): x must be at least 1 m (the runner starts at x = 0), got 0.5"
    )


def test_drop_below_floor(tmp_path):
    err = load_error(
        tmp_path,
        """
        name: test
        start_height: 0.0
        obstacles:
          - type: step
            x: 10
            height: 0.5
          - type: ledge
            x: 30
            height: 1.5
        """,
    )
    assert err.line == 7
    assert err.message == (
        "obstacle 1 (ledge): drops 1.5 m from ground at 0.5 m to -1 m, below the floor; "
        "expected start_height of at least 1 m or a smaller drop"
    )


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        (
            "name: test\nlength: 5\nobstacles:\n  - {type: step, x: 10, height: 0.5}\n",
            2,
            "length must be beyond the last obstacle (x = 10 m)",
        ),
        ("name: test\nstart_height: -1\n", 2, "start_height must be between 0 and 10 m, got -1"),
        ("name: test\nstart_height: 12\n", 2, "start_height must be between 0 and 10 m, got 12"),
        ("name: test\nwidth: 0\n", 2, "width must be in (0, 200] m, got 0"),
        ("name: test\nlenght: 50\n", 2, "unknown top-level key 'lenght'; expected some of name"),
        (
            "name: test\nobstacles: {type: step}\n",
            2,
            "obstacles must be a list of mappings, got dict",
        ),
        ("name: 3\n", 1, "name must be a non-empty string, got 3"),
        ("obstacles: []\n", 1, "missing top-level key 'name'"),
        ("- name: test\n", 1, "expected a mapping with 'name' and 'obstacles', got list"),
        ("name: a\nname: b\n", 2, "duplicate top-level key 'name'"),
    ],
)
def test_course_errors(tmp_path, text, line, message):
    err = load_error(tmp_path, text)
    assert err.line == line
    assert message in err.message


def test_malformed_yaml(tmp_path):
    err = load_error(
        tmp_path,
        """
        name: test
        obstacles:
          - type: step
            x: 10
           height: 0.5
        """,
    )
    assert err.line == 5
    assert err.message.startswith("malformed YAML: ")
    err = load_error(tmp_path, "name: [unclosed\n")
    assert err.message.startswith("malformed YAML: ") and err.line == 2


def test_empty_file(tmp_path):
    err = load_error(tmp_path, "# nothing\n")
    assert "empty file" in err.message


def test_missing_file(tmp_path):
    p = tmp_path / "nope.yaml"
    with pytest.raises(CourseError) as e:
        load_course(p)
    assert str(e.value) == f"{p}: no such course file"
    assert e.value.line is None
    with pytest.raises(CourseError, match="is not a file"):
        load_course(tmp_path)


def test_errors_from_code():
    with pytest.raises(CourseError, match=r"^<input>: height must be positive \(m\), got -1$"):
        Obstacle("step", 5, -1)
    with pytest.raises(CourseError, match="unknown type 'wall'"):
        Obstacle("wall", 5, 1)
    with pytest.raises(CourseError, match="x must be a number"):
        Obstacle("step", "5", 0.5)  # type: ignore[arg-type]
    with pytest.raises(CourseError, match="overlaps obstacle 0"):
        Course("c", obstacles=[Obstacle("vault", 5, 1), Obstacle("vault", 5.1, 1)])
    with pytest.raises(CourseError, match="expected an Obstacle"):
        Course("c", obstacles=[{"type": "step"}])  # type: ignore[list-item]
    with pytest.raises(CourseError, match="unknown skill 'swim'"):
        single_obstacle_course("swim")
    with pytest.raises(CourseError, match="height must be between 0.05 and 1.5 m"):
        single_obstacle_course("jump", 3.0)


# --- the default course ---------------------------------------------------------------


def test_default_course_obstacles():
    c = get_course("default")
    assert [(o.type, o.height, o.skill) for o in c.obstacles] == [
        ("step", 0.5, "jump"),
        ("vault", 0.8, "vault"),
        ("ledge", 1.5, "drop-roll"),
    ]
    # realistic run-ups between obstacles (paper §6: several running steps)
    gaps = [b.x_min - a.x_max for a, b in itertools.pairwise(c.obstacles)]
    gaps = [c.obstacles[0].x, *gaps, c.length - c.obstacles[-1].x_max]
    assert all(15.0 <= g <= 20.0 for g in gaps), gaps


def test_default_course_ground_height():
    c = get_course("default")
    # what the file says: start on 1.0 m, step to 1.5 m at x = 15, vault box
    # (0.8 m, 0.4 m deep) at x = 33 on the step top, drop to the floor at x = 52
    expected = [
        (-2.9, 1.0), (0.0, 1.0), (14.99, 1.0), (15.0, 1.5), (30.0, 1.5), (33.2, 1.5),
        (49.0, 1.5), (51.99, 1.5), (52.0, 0.0), (71.9, 0.0), (72.0, 0.0), (-3.5, 0.0), (90, 0.0),
    ]  # fmt: skip
    for x, h in expected:
        assert c.ground_height(x) == pytest.approx(h), x
    assert c.surface_height(33.2) == pytest.approx(2.3)
    assert c.surface_height(33.5) == pytest.approx(1.5)
    assert [c.base_height(i) for i in range(3)] == pytest.approx([1.0, 1.5, 1.5])
    assert [c.top_height(i) for i in range(3)] == pytest.approx([1.5, 2.3, 1.5])
    assert [c.landing_height(i) for i in range(3)] == pytest.approx([1.5, 1.5, 0.0])
    # every level change is one of the file's obstacles
    assert [(s.x0, s.x1, s.height, s.owner) for s in c.segments] == [
        (-3.0, 15.0, 1.0, None),
        (15.0, 50.0, 1.5, 0),
        (50.0, 52.0, 1.5, 2),
        (52.0, 72.0, 0.0, None),
    ]


def test_finite_step_falls_back():
    c = Course("c", obstacles=[Obstacle("step", 10, 0.4, depth=5)])
    assert c.start_height == 0.0
    assert Course("c", obstacles=[*c.obstacles, Obstacle("ledge", 30, 1)]).start_height == 1.0
    assert [c.ground_height(x) for x in (9.9, 10, 14.9, 15, 20)] == pytest.approx(
        [0, 0.4, 0.4, 0, 0]
    )


def test_obstacles_ahead_and_next():
    c = get_course("default")
    step, vault, ledge = c.obstacles
    assert c.obstacles_ahead(0.0) == (step, vault, ledge)
    assert c.next_obstacle(0.0) is step
    assert c.next_obstacle(15.0) is vault  # at the riser: the step is behind
    assert c.obstacles_ahead(40.0) == (ledge,)
    assert c.next_obstacle(52.0) is None
    assert c.index_of(vault) == 1


# --- shipped courses and single-obstacle courses -------------------------------------------------


def test_shipped_courses():
    assert set(SHIPPED) <= set(list_courses())
    for name in SHIPPED:
        p = course_path(name)
        assert p.parent == courses_dir() and p.is_file()
        assert get_course(name).name == name
    # they ship as package data, inside the package
    assert courses_dir().parts[-3:] == ("terrain_runner", "data", "courses")
    # a path is taken as a path
    assert course_path("some/where.yaml") == Path("some/where.yaml")
    with pytest.raises(CourseError, match="no shipped course of that name; expected one of"):
        course_path("nonesuch")


@pytest.mark.parametrize("skill", ["jump", "vault", "drop-roll"])
def test_single_obstacle_course_matches_file(skill):
    made, shipped = single_obstacle_course(skill), get_course(skill)
    assert made == shipped
    (o,) = shipped.obstacles
    assert o.skill == skill and o.x == 15.0


def test_single_obstacle_course_height():
    c = single_obstacle_course("jump", 0.3)
    assert c.ground_height(20.0) == pytest.approx(0.3)
    v = single_obstacle_course("vault")
    assert (v.obstacles[0].height, v.obstacles[0].depth, v.obstacles[0].width) == (0.7, 0.4, 1.6)
    d = single_obstacle_course("drop-roll", 1.0)
    assert d.start_height == 1.0 and d.ground_height(0.0) == 1.0 and d.ground_height(16.0) == 0.0
    assert flat_course() == get_course("flat")


def test_exponent_numbers_are_numbers(tmp_path):
    """YAML 1.1 reads ``1e12`` and ``2e1`` as text; the course takes them as the numbers they
    are, and still refuses a length that is too long."""
    ok = load_course(write(tmp_path, GOOD_HEAD.lstrip("\n") + "length: 2e1\n"))
    assert ok.length == 20.0
    err = load_error(tmp_path, GOOD_HEAD.lstrip("\n") + "length: 1e12\n")
    assert "length must be at most" in str(err) and "1e+12" in str(err)
    err = load_error(tmp_path, GOOD_HEAD.lstrip("\n") + "length: 1e1x\n")
    assert "length must be a number (m), got '1e1x'" in str(err)
