"""Parkour courses: what the runner meets along the course, read from YAML.

A course is a straight track along +x. The runner starts at x = 0 facing +x;
the course begins ``BACK_MARGIN`` (3 m) behind it and ends at ``length``.
Beneath everything is the infinite floor, z = 0.

The terrain is a piecewise-constant **ground level** along x, plus boxes that
stand on it:

- ``step``: a box step-up. From its ``x`` on, the ground is ``height`` higher;
  it stays raised until the next level change (a ledge, another step) or the
  course end, or, if ``depth`` is given, for ``depth`` metres, after which it
  falls back by ``height``. Skill: ``jump``.
- ``vault``: a box of ``height`` x ``depth`` x ``width`` standing on the ground
  level at its ``x``; the ground level does not change. Skill: ``vault``.
- ``ledge``: the end of a raised platform. Its ``x`` is the edge; the platform
  top (the current ground level) runs back ``depth`` metres from it, and ahead
  of the edge the ground is ``height`` lower. Skill: ``drop-roll``.

``x`` is always where the skill happens: a step's riser, a vault box's near
face, a ledge's edge. So heights compose: a vault after a step stands on the
step top, and a drop must land on or above the floor. The ground at the start
is ``start_height``; left out, it is the lowest height that keeps the ground
on or above the floor (a course whose only obstacle is a 1.5 m ledge starts on
a 1.5 m platform).

YAML schema (lengths in metres, ``yaw`` in degrees)::

    name: default                 # required, a string
    description: ...              # optional
    start_height: 1.0             # optional: ground level at the start
    length: 72.0                  # optional: x of the course end (default:
                                  #   20 m past the last obstacle)
    width: 4.0                    # optional: width of the running track
    obstacles:                    # optional, listed in order of x
      - type: step                # step | vault | ledge   (required)
        x: 15.0                   # required
        height: 0.5               # required, > 0
        depth: 10.0               # optional (step: to the next level change)
        width: 4.0                # optional
        y: 0.0                    # optional: lateral offset of the centre
      - type: vault
        x: 33.0
        height: 0.8
        depth: 0.4                # default 0.4 (the paper's boxes)
        width: 1.6                # default 1.6
        yaw: 0.0                  # optional, vault only, about (x, y), |yaw| <= 45

A bad file raises :class:`~terrain_runner.errors.CourseError`, whose message
is ``"<file>:<line>: <what was expected>"``; the line is that of the
offending obstacle (its ``- type:`` line) or top-level key, counted from 1.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import KW_ONLY, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from terrain_runner.errors import CourseError

#: Obstacle types, in the order the paper introduces their skills.
OBSTACLE_TYPES = ("step", "vault", "ledge")
#: The skill that clears each obstacle type (paper §3).
SKILL_OF_TYPE = {"step": "jump", "vault": "vault", "ledge": "drop-roll"}
#: The obstacle type that each skill clears.
TYPE_OF_SKILL = {v: k for k, v in SKILL_OF_TYPE.items()}
#: Sane obstacle heights (m), per type: wider than the paper's parameter
#: ranges (Table 1: jump 0.1-0.7, vault 0.6-1.0, drop-roll 0.9-2.0 m).
HEIGHT_RANGE = {"step": (0.05, 1.5), "vault": (0.1, 2.0), "ledge": (0.1, 5.0)}
#: Default obstacle depth along x (m); a step's ``None`` means "to the next
#: level change or the course end".
DEFAULT_DEPTH: dict[str, float | None] = {"step": None, "vault": 0.4, "ledge": 2.0}
#: Default obstacle width along y (m): the vault clip's box is 1.6 m wide.
DEFAULT_WIDTH = {"step": 4.0, "vault": 1.6, "ledge": 4.0}
#: Largest size of any obstacle (m) and largest ground level (m).
MAX_SIZE = 200.0
MAX_LEVEL = 10.0
#: Largest vault yaw (degrees): the paper's runner approaches perpendicularly.
MAX_YAW = 45.0
#: The course begins this far behind the runner's start (m).
BACK_MARGIN = 3.0
#: Obstacles start at least this far ahead of the runner's start, x = 0 (m).
MIN_X = 1.0
#: Default run-out past the last obstacle (m).
RUN_OUT = 20.0
#: Default track width (m).
TRACK_WIDTH = 4.0

_OBSTACLE_KEYS = ("type", "x", "height", "depth", "width", "y", "yaw")
_REQUIRED_KEYS = ("type", "x", "height")
_COURSE_KEYS = ("name", "description", "start_height", "length", "width", "obstacles")
_EPS = 1e-9


class _LocatedError(CourseError):
    """A :class:`CourseError` that knows which obstacle or top-level key it is about.

    :func:`load_course` turns it into a plain ``CourseError`` with the file's line.
    """

    def __init__(self, message: str, *, index: int | None = None, key: str | None = None):
        super().__init__(None, message)
        self.index = index
        self.key = key


#: A number in exponent form that YAML 1.1 reads as text (``1e12``, ``-25E-3``: no dot in
#: the mantissa, or no sign in the exponent); other text stays text.
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _number(what: str, value: Any, unit: str = "m") -> float:
    """``value`` as a finite float, or a CourseError naming ``what``."""
    if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        # YAML 1.1 reads 1e12 (no dot in the mantissa) as text; a person means the number
        value = float(value.strip())
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CourseError(None, f"{what} must be a number ({unit}), got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CourseError(None, f"{what} must be finite ({unit}), got {value!r}")
    return v


def _fmt(v: float) -> str:
    return f"{v:g}"


@dataclass(frozen=True)
class Obstacle:
    """One obstacle (see the module docstring for how it shapes the ground).

    Attributes:
        type: ``"step"``, ``"vault"`` or ``"ledge"``.
        x: distance along the course (m) of where the skill happens: a step's
            riser, a vault box's near face, a ledge's edge. At least 1 m.
        height: step-up, box height above its ground, or drop (m, > 0).
        depth: size along x (m). ``None`` takes the type's default
            (:data:`DEFAULT_DEPTH`); a step's ``None`` runs to the next level
            change or the course end. For a ledge, the platform length before
            the edge.
        width: size along y (m); ``None`` takes :data:`DEFAULT_WIDTH`.
        y: lateral offset of the obstacle's centre line (m).
        yaw: rotation about the vertical through (x, y), degrees; vault only.
    """

    type: str
    x: float
    height: float
    _: KW_ONLY
    depth: float | None = None
    width: float | None = None
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.type, str) or self.type not in OBSTACLE_TYPES:
            raise CourseError(
                None, f"unknown type {self.type!r}; expected one of {', '.join(OBSTACLE_TYPES)}"
            )
        t = self.type
        x = _number("x", self.x)
        height = _number("height", self.height)
        y = _number("y", self.y)
        yaw = _number("yaw", self.yaw, "degrees")
        depth = DEFAULT_DEPTH[t] if self.depth is None else _number("depth", self.depth)
        width = DEFAULT_WIDTH[t] if self.width is None else _number("width", self.width)
        for name, v in (("height", height), ("depth", depth), ("width", width)):
            if v is not None and not v > 0:
                raise CourseError(None, f"{name} must be positive (m), got {_fmt(v)}")
            if v is not None and v > MAX_SIZE:
                raise CourseError(None, f"{name} must be at most {_fmt(MAX_SIZE)} m, got {_fmt(v)}")
        lo, hi = HEIGHT_RANGE[t]
        if not lo <= height <= hi:
            raise CourseError(
                None,
                f"height must be between {_fmt(lo)} and {_fmt(hi)} m for a {t}, got {_fmt(height)}",
            )
        if x < MIN_X:
            raise CourseError(
                None,
                f"x must be at least {_fmt(MIN_X)} m (the runner starts at x = 0), got {_fmt(x)}",
            )
        if yaw != 0.0 and t != "vault":
            raise CourseError(
                None, f"yaw is only supported for a vault, got yaw {_fmt(yaw)} on a {t}"
            )
        if abs(yaw) > MAX_YAW:
            raise CourseError(
                None, f"yaw must be within +-{_fmt(MAX_YAW)} degrees, got {_fmt(yaw)}"
            )
        for name, v in (("x", x), ("height", height), ("depth", depth), ("width", width)):
            object.__setattr__(self, name, v)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "yaw", yaw)

    @property
    def skill(self) -> str:
        """The skill that clears this obstacle: ``jump``, ``vault`` or ``drop-roll``."""
        return SKILL_OF_TYPE[self.type]

    @property
    def x_min(self) -> float:
        """Nearest x (m) of the obstacle's footprint."""
        return self._x_extent()[0]

    @property
    def x_max(self) -> float:
        """Farthest x (m) of the obstacle's footprint (a step without depth: its riser)."""
        return self._x_extent()[1]

    def _x_extent(self) -> tuple[float, float]:
        if self.type == "step":
            return self.x, self.x + (self.depth or 0.0)
        if self.type == "ledge":
            assert self.depth is not None
            return self.x - self.depth, self.x
        # vault: the rotated footprint's corners, about the near-face centre
        assert self.depth is not None and self.width is not None
        c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        xs = [
            self.x + u * c - v * s
            for u in (0.0, self.depth)
            for v in (-self.width / 2, self.width / 2)
        ]
        return min(xs), max(xs)

    def to_dict(self) -> dict[str, Any]:
        """The obstacle as its YAML mapping (``y``/``yaw`` only when non-zero)."""
        d: dict[str, Any] = {"type": self.type, "x": self.x, "height": self.height}
        if self.depth is not None:
            d["depth"] = self.depth
        d["width"] = self.width
        if self.y != 0.0:
            d["y"] = self.y
        if self.yaw != 0.0:
            d["yaw"] = self.yaw
        return d

    @classmethod
    def from_dict(cls, data: Any) -> Obstacle:
        """Build an obstacle from its YAML mapping; a bad one raises CourseError."""
        if not isinstance(data, dict):
            raise CourseError(
                None,
                f"expected a mapping with {', '.join(_REQUIRED_KEYS)}, got {type(data).__name__}",
            )
        for key in data:
            if key not in _OBSTACLE_KEYS:
                raise CourseError(
                    None, f"unknown field {key!r}; expected some of {', '.join(_OBSTACLE_KEYS)}"
                )
        for key in _REQUIRED_KEYS:
            if key not in data:
                unit = "" if key == "type" else " (m)"
                raise CourseError(None, f"missing field {key!r}{unit}")
        return cls(
            data["type"],
            data["x"],
            data["height"],
            depth=data.get("depth"),
            width=data.get("width"),
            y=data.get("y", 0.0),
            yaw=data.get("yaw", 0.0),
        )


@dataclass(frozen=True)
class Segment:
    """A stretch of constant ground level: x in ``[x0, x1)`` at ``height`` (m).

    ``owner`` is the index of the step or ledge whose box this stretch is, or
    ``None`` for plain terrain (the start platform, ground after a drop).
    """

    x0: float
    x1: float
    height: float
    owner: int | None = None


@dataclass(frozen=True)
class Course:
    """A parkour course: obstacles along +x, validated on construction.

    Attributes:
        name: the course's name (``"default"``, ``"jump"``, ...).
        obstacles: in order of x; footprints must not overlap.
        description: free text.
        start_height: ground level at the start (m); ``None`` picks the lowest
            that keeps the ground on or above the floor.
        length: x of the course end (m); ``None`` is 20 m past the last obstacle.
        width: width of the running track (m), for terrain that no step or
            ledge owns (the start platform, raised ground after a drop).
    """

    name: str
    _: KW_ONLY
    obstacles: tuple[Obstacle, ...] = ()
    description: str = ""
    start_height: float | None = None
    length: float | None = None
    width: float = TRACK_WIDTH
    _segments: tuple[Segment, ...] = field(init=False, repr=False, compare=False)
    _levels: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise _LocatedError(f"name must be a non-empty string, got {self.name!r}", key="name")
        if not isinstance(self.description, str):
            raise _LocatedError(
                f"description must be a string, got {self.description!r}", key="description"
            )
        if isinstance(self.obstacles, str | bytes) or not hasattr(self.obstacles, "__iter__"):
            raise _LocatedError("obstacles must be a list", key="obstacles")
        obstacles = tuple(self.obstacles)
        for i, o in enumerate(obstacles):
            if not isinstance(o, Obstacle):
                raise _LocatedError(f"obstacle {i}: expected an Obstacle, got {o!r}", index=i)
        object.__setattr__(self, "obstacles", obstacles)
        try:
            width = _number("width", self.width)
            if not 0 < width <= MAX_SIZE:
                raise CourseError(
                    None, f"width must be in (0, {_fmt(MAX_SIZE)}] m, got {_fmt(width)}"
                )
        except CourseError as e:
            raise _LocatedError(e.message, key="width") from None
        object.__setattr__(self, "width", width)

        def fail(i: int, message: str) -> None:
            o = obstacles[i]
            raise _LocatedError(f"obstacle {i} ({o.type}): {message}", index=i)

        # Footprints may not overlap, and the list runs in order of x.
        for i, o in enumerate(obstacles):
            for j in range(i):
                p = obstacles[j]
                if o.x_min <= p.x_max and p.x_min <= o.x_max:
                    fail(
                        i,
                        f"spans x = {_fmt(o.x_min)}..{_fmt(o.x_max)} m and overlaps obstacle {j} "
                        f"({p.type}) at x = {_fmt(p.x_min)}..{_fmt(p.x_max)} m; "
                        "expected obstacles apart along x",
                    )
            if i and o.x < obstacles[i - 1].x:
                fail(
                    i,
                    f"x = {_fmt(o.x)} m comes before obstacle {i - 1}; list obstacles in order of x",
                )
            if o.x_min < -BACK_MARGIN:
                fail(
                    i,
                    f"reaches back to x = {_fmt(o.x_min)} m, behind the course start "
                    f"x = {_fmt(-BACK_MARGIN)} m",
                )

        # Ground levels relative to the start, and the start height.
        rel, low = 0.0, 0.0
        for o in obstacles:
            if o.type == "step" and o.depth is None:
                rel += o.height
            elif o.type == "ledge":
                rel -= o.height
                low = min(low, rel)
        if self.start_height is None:
            start = max(0.0, -low)
        else:
            try:
                start = _number("start_height", self.start_height)
            except CourseError as e:
                raise _LocatedError(e.message, key="start_height") from None
            if not 0.0 <= start <= MAX_LEVEL:
                raise _LocatedError(
                    f"start_height must be between 0 and {_fmt(MAX_LEVEL)} m, got {_fmt(start)}",
                    key="start_height",
                )
        object.__setattr__(self, "start_height", start)

        # Walk the course: the ground level under and after each obstacle.
        level = start
        levels: list[tuple[float, float]] = []  # (ground before, ground after), per obstacle
        breaks: list[tuple[float, float, int | None]] = [(-BACK_MARGIN, start, None)]
        for i, o in enumerate(obstacles):
            before = level
            if o.type == "step":
                level = before + o.height
                if level > MAX_LEVEL + _EPS:
                    fail(
                        i,
                        f"raises the ground to {_fmt(level)} m, above the {_fmt(MAX_LEVEL)} m limit",
                    )
                breaks.append((o.x, level, i))
                levels.append((before, level))
                if o.depth is not None:
                    # a step of given depth falls back at its far end
                    breaks.append((o.x + o.depth, before, None))
                    level = before
            elif o.type == "ledge":
                after = before - o.height
                if after < -_EPS:
                    fail(
                        i,
                        f"drops {_fmt(o.height)} m from ground at {_fmt(before)} m to "
                        f"{_fmt(after)} m, below the floor; expected start_height of at least "
                        f"{_fmt(start - after)} m or a smaller drop",
                    )
                after = max(after, 0.0)
                breaks.append((o.x_min, before, i))
                breaks.append((o.x, after, None))
                levels.append((before, after))
                level = after
            else:
                levels.append((before, before))
        object.__setattr__(self, "_levels", tuple(levels))

        # The course end.
        last = max((o.x_max for o in obstacles), default=0.0)
        if self.length is None:
            length = last + RUN_OUT
        else:
            try:
                length = _number("length", self.length)
            except CourseError as e:
                raise _LocatedError(e.message, key="length") from None
            if length > 10 * MAX_SIZE:
                raise _LocatedError(
                    f"length must be at most {_fmt(10 * MAX_SIZE)} m, got {_fmt(length)}",
                    key="length",
                )
            if not length > last:
                raise _LocatedError(
                    f"length must be beyond the last obstacle (x = {_fmt(last)} m) and the "
                    f"start (x = 0), got {_fmt(length)}",
                    key="length",
                )
        object.__setattr__(self, "length", length)

        # Constant-level stretches, from the level changes.
        breaks.append((length, 0.0, None))
        segments = [
            Segment(a[0], b[0], a[1], a[2])
            for a, b in zip(breaks[:-1], breaks[1:], strict=True)
            if b[0] - a[0] > _EPS
        ]
        object.__setattr__(self, "_segments", tuple(segments))

    # --- terrain queries ---------------------------------------------------

    @property
    def segments(self) -> tuple[Segment, ...]:
        """The ground profile: constant-level stretches from x = -3 m to ``length``."""
        return self._segments

    @property
    def x_start(self) -> float:
        """x of the course's back end (m): ``-BACK_MARGIN``."""
        return -BACK_MARGIN

    def ground_height(self, x: float) -> float:
        """Ground level (m) at distance ``x`` (m) along the course.

        Steps and ledges shape it; vault boxes stand on it and do not count
        (see :meth:`surface_height`). Off the course it is the floor, 0.
        At a level change ``x`` belongs to the stretch that starts there.
        """
        for s in self._segments:
            if s.x0 <= x < s.x1:
                return s.height
        return 0.0

    def surface_height(self, x: float) -> float:
        """Height (m) of the top surface at ``x`` (m): the ground, or a vault box on it.

        Along the course's centre line, ignoring each obstacle's ``y``.
        """
        h = self.ground_height(x)
        for i, o in enumerate(self.obstacles):
            if o.type == "vault" and o.x_min <= x <= o.x_max:
                h = max(h, self.top_height(i))
        return h

    def base_height(self, index: int) -> float:
        """Ground level (m) just before obstacle ``index``: what a vault box stands on."""
        return self._levels[index][0]

    def top_height(self, index: int) -> float:
        """Height (m) of obstacle ``index``'s top: step top, box top, or ledge platform."""
        o = self.obstacles[index]
        before, after = self._levels[index]
        if o.type == "step":
            return after
        if o.type == "vault":
            return before + o.height
        return before

    def landing_height(self, index: int) -> float:
        """Ground level (m) just past obstacle ``index``'s ``x``: where its skill lands."""
        return self._levels[index][1]

    def obstacles_ahead(self, x: float) -> tuple[Obstacle, ...]:
        """Obstacles whose ``x`` (riser, near face, edge) is ahead of ``x`` (m), nearest first."""
        return tuple(o for o in self.obstacles if o.x > x)

    def next_obstacle(self, x: float) -> Obstacle | None:
        """The next obstacle ahead of ``x`` (m), or ``None``: the planner looks only
        at the next impending obstacle (§6)."""
        ahead = self.obstacles_ahead(x)
        return ahead[0] if ahead else None

    def index_of(self, obstacle: Obstacle) -> int:
        """Index of ``obstacle`` in :attr:`obstacles` (as in geom names ``obstacle_<i>_<type>``)."""
        return self.obstacles.index(obstacle)

    # --- serialization -------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The course as its YAML mapping, every default made explicit."""
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d["start_height"] = self.start_height
        d["length"] = self.length
        d["width"] = self.width
        d["obstacles"] = [o.to_dict() for o in self.obstacles]
        return d

    @classmethod
    def from_dict(cls, data: Any) -> Course:
        """Build a course from its YAML mapping; a bad one raises CourseError."""
        return _course_from_dict(data)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the course to ``path`` as YAML; return the path."""
        p = Path(path)
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)
        p.write_text(f"# Terrain Runner course (lengths in m, yaw in degrees)\n{text}")
        return p


def _course_from_dict(data: Any) -> Course:
    if not isinstance(data, dict):
        raise CourseError(
            None, f"expected a mapping with 'name' and 'obstacles', got {type(data).__name__}"
        )
    for key in data:
        if key not in _COURSE_KEYS:
            raise _LocatedError(
                f"unknown top-level key {key!r}; expected some of {', '.join(_COURSE_KEYS)}",
                key=str(key),
            )
    if "name" not in data:
        raise CourseError(None, "missing top-level key 'name'")
    raw = data.get("obstacles")
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise _LocatedError(
            f"obstacles must be a list of mappings, got {type(raw).__name__}", key="obstacles"
        )
    obstacles = []
    for i, item in enumerate(raw):
        try:
            obstacles.append(Obstacle.from_dict(item))
        except CourseError as e:
            kind = (
                f" ({item['type']})"
                if isinstance(item, dict) and item.get("type") in OBSTACLE_TYPES
                else ""
            )
            raise _LocatedError(f"obstacle {i}{kind}: {e.message}", index=i) from None
    return Course(
        data["name"],
        obstacles=tuple(obstacles),
        description="" if data.get("description") is None else data["description"],
        start_height=data.get("start_height"),
        length=data.get("length"),
        width=data.get("width", TRACK_WIDTH),
    )


def _node_lines(root: yaml.Node) -> tuple[dict[str, int], list[int], list[tuple[str, int]]]:
    """Lines (from 1) of the top-level keys and of each obstacle, and duplicate keys."""
    keys: dict[str, int] = {}
    obstacles: list[int] = []
    dups: list[tuple[str, int]] = []
    if isinstance(root, yaml.MappingNode):
        for k, v in root.value:
            name = str(k.value)
            if name in keys:
                dups.append((name, k.start_mark.line + 1))
            keys.setdefault(name, k.start_mark.line + 1)
            if name == "obstacles" and isinstance(v, yaml.SequenceNode):
                obstacles = [item.start_mark.line + 1 for item in v.value]
    return keys, obstacles, dups


def load_course(path: str | os.PathLike) -> Course:
    """Read a course from a YAML file.

    Raises :class:`CourseError` ``"<path>:<line>: <message>"`` for a missing
    file, malformed YAML, or a course that fails validation; the line is the
    offending obstacle's or top-level key's, counted from 1.
    """
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise CourseError(p, "no such course file" if not os.path.exists(p) else "is not a file")
    try:
        with open(p, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise CourseError(p, f"cannot read: {e}") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        problem = getattr(e, "problem", None) or str(e)
        line = None if mark is None else mark.line + 1
        raise CourseError(p, f"malformed YAML: {problem}", line=line) from None
    if root is None:
        raise CourseError(p, "empty file; expected a mapping with 'name' and 'obstacles'")
    keys, obstacle_lines, dups = _node_lines(root)
    if dups:
        name, line = dups[0]
        raise CourseError(p, f"duplicate top-level key {name!r}", line=line)
    try:
        return _course_from_dict(data)
    except _LocatedError as e:
        if e.index is not None and e.index < len(obstacle_lines):
            line = obstacle_lines[e.index]
        else:
            line = keys.get(e.key or "", root.start_mark.line + 1)
        raise CourseError(p, e.message, line=line) from None
    except CourseError as e:
        raise CourseError(p, e.message, line=root.start_mark.line + 1) from None


# --- shipped courses ---------------------------------------------------------


def courses_dir() -> Path:
    """The folder of the shipped courses (``terrain_runner/data/courses``)."""
    return Path(str(resources.files("terrain_runner").joinpath("data", "courses")))


def list_courses() -> tuple[str, ...]:
    """Names of the shipped courses (``"default"``, ``"jump"``, ...), sorted."""
    return tuple(sorted(p.stem for p in courses_dir().glob("*.yaml")))


def course_path(name_or_path: str | os.PathLike) -> Path:
    """Resolve a shipped course's name (``"default"``) or a file path to a path.

    A bare name (no ``/``, no ``.yaml``/``.yml`` suffix) is a shipped course;
    anything else is a path, returned as is (:func:`load_course` checks it).
    """
    s = os.fspath(name_or_path)
    if os.sep in s or "/" in s or s.endswith((".yaml", ".yml")):
        return Path(s)
    p = courses_dir() / f"{s}.yaml"
    if not p.is_file():
        raise CourseError(
            s,
            f"no shipped course of that name; expected one of {', '.join(list_courses())} or a path",
        )
    return p


def get_course(name_or_path: str | os.PathLike) -> Course:
    """Load a shipped course by name (``"default"``) or a course file by path."""
    return load_course(course_path(name_or_path))


# --- courses built in code ---------------------------------------------------

#: Each skill's default obstacle height (m): the paper's defaults and the clips'.
DEFAULT_HEIGHT = {"jump": 0.5, "vault": 0.7, "drop-roll": 1.5}
#: Run-up from the start to a single obstacle (m).
RUN_UP = 15.0


def single_obstacle_course(
    skill: str, height: float | None = None, *, x: float = RUN_UP, run_out: float = RUN_OUT
) -> Course:
    """A course with one obstacle for ``skill`` (``jump``, ``vault``, ``drop-roll``).

    Args:
        skill: the skill whose obstacle to place.
        height: the obstacle's height (m); ``None`` is :data:`DEFAULT_HEIGHT`.
        x: where the skill happens (m): the riser, the box's near face, the edge.
        run_out: flat ground past the obstacle (m).

    The vault box is 0.4 m deep and 1.6 m wide, like the vault clip's. The
    ledge's platform runs from the course start to its edge: the runner starts
    on top. Equal to the shipped ``<skill>.yaml`` at the defaults.
    """
    if skill not in TYPE_OF_SKILL:
        raise CourseError(
            None, f"unknown skill {skill!r}; expected one of {', '.join(TYPE_OF_SKILL)}"
        )
    h = DEFAULT_HEIGHT[skill] if height is None else height
    kind = TYPE_OF_SKILL[skill]
    if kind == "step":
        o = Obstacle("step", x, h)
        text = f"one {_fmt(h)} m step-up at x = {_fmt(x)} m (jump)"
    elif kind == "vault":
        o = Obstacle("vault", x, h, depth=0.4, width=1.6)
        text = f"one {_fmt(h)} m x 0.4 m x 1.6 m vault box at x = {_fmt(x)} m (vault)"
    else:
        o = Obstacle("ledge", x, h, depth=x + BACK_MARGIN)
        text = f"start on a platform that drops {_fmt(h)} m at x = {_fmt(x)} m (drop-roll)"
    return Course(
        skill, obstacles=(o,), description=text[0].upper() + text[1:], length=o.x_max + run_out
    )


def flat_course(length: float = 50.0) -> Course:
    """A flat course of ``length`` (m) with no obstacles (running)."""
    return Course("flat", description="Flat ground for running", length=length)


def random_course(
    rng: np.random.Generator,
    ranges: dict[str, tuple[float, float]],
    *,
    count: tuple[int, int] = (3, 6),
    gap: tuple[float, float] = (8.0, 30.0),
    name: str = "random",
) -> Course:
    """A random course for ``terrain-runner evaluate courses`` (issue 6).

    Between ``count[0]`` and ``count[1]`` obstacles (inclusive), each for a
    skill drawn uniformly from ``ranges`` with a height drawn uniformly from
    that skill's range (m), separated by flat gaps drawn from ``gap`` (m,
    from one obstacle's far end to the next one's near end; the first gap is
    the run-up from x = 0). Obstacles take their type's default depth and
    width (:data:`DEFAULT_DEPTH`, :data:`DEFAULT_WIDTH`): the vault clip's
    0.4 m x 1.6 m box, a ledge platform of 2 m before its edge.
    """
    if not ranges:
        raise CourseError(None, "random_course needs at least one skill")
    for skill, (lo, hi) in ranges.items():
        if skill not in TYPE_OF_SKILL:
            raise CourseError(
                None, f"unknown skill {skill!r}; expected one of {', '.join(TYPE_OF_SKILL)}"
            )
        if not 0 < lo <= hi:
            raise CourseError(
                None, f"height range of {skill} must satisfy 0 < lo <= hi, got {lo}, {hi}"
            )
    if not 1 <= count[0] <= count[1] or not 0 < gap[0] <= gap[1]:
        raise CourseError(None, f"bad count {count} or gap {gap}")
    skills = sorted(ranges)
    n = int(rng.integers(count[0], count[1] + 1))
    obstacles: list[Obstacle] = []
    far = 0.0
    for _ in range(n):
        skill = skills[int(rng.integers(len(skills)))]
        lo, hi = ranges[skill]
        h = round(float(rng.uniform(lo, hi)), 3)
        near = far + float(rng.uniform(*gap))
        kind = TYPE_OF_SKILL[skill]
        # a ledge's x is its edge, the far end of its platform
        x = near + (DEFAULT_DEPTH["ledge"] if kind == "ledge" else 0.0)
        o = Obstacle(kind, round(x, 2), h)  # the type's default depth and width
        obstacles.append(o)
        far = o.x_max
    text = ", ".join(
        f"{SKILL_OF_TYPE[o.type]} {_fmt(o.height)} m at {_fmt(o.x)} m" for o in obstacles
    )
    return Course(name, obstacles=tuple(obstacles), description=text, length=far + RUN_OUT)
