"""Random courses for `terrain-runner evaluate courses` (issue 6)."""

import numpy as np
import pytest

from terrain_runner.errors import CourseError
from terrain_runner.world.course import SKILL_OF_TYPE, random_course

RANGES = {"jump": (0.1, 0.7), "vault": (0.6, 1.0), "drop-roll": (0.9, 2.0)}


def test_random_courses_follow_their_spec():
    seen = set()
    for seed in range(40):
        c = random_course(np.random.default_rng(seed), RANGES)
        assert 3 <= len(c.obstacles) <= 6
        far = 0.0
        for o in c.obstacles:
            skill = SKILL_OF_TYPE[o.type]
            seen.add(skill)
            lo, hi = RANGES[skill]
            assert lo - 1e-3 <= o.height <= hi + 1e-3
            assert 8.0 - 0.01 <= o.x_min - far <= 30.0 + 0.01
            far = o.x_max
        assert c.length == pytest.approx(far + 20.0)
        # every level of the ground is on or above the floor
        assert min(s.height for s in c.segments) >= -1e-9
    assert seen == set(RANGES)


def test_same_seed_same_course_and_bad_input():
    a = random_course(np.random.default_rng(7), RANGES)
    b = random_course(np.random.default_rng(7), RANGES)
    assert a == b
    assert a != random_course(np.random.default_rng(8), RANGES)
    with pytest.raises(CourseError, match="unknown skill"):
        random_course(np.random.default_rng(0), {"run": (1.0, 2.0)})
    with pytest.raises(CourseError, match="height range"):
        random_course(np.random.default_rng(0), {"jump": (0.5, 0.2)})
