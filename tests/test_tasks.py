"""Each clearing skill's task checks, on plain arrays (no simulation)."""

import numpy as np
import pytest

from terrain_runner.character import skeleton
from terrain_runner.skills import SKILL_RULES
from terrain_runner.tasks import (
    TASKS,
    ClosedLoopEnd,
    DropRollTask,
    JumpTask,
    TrackedClip,
    ground_under,
    task_for,
)


def test_every_clearing_skill_has_one_task_and_the_run_none():
    clearing = {n for n, r in SKILL_RULES.items() if not r.cyclic}
    assert set(TASKS) == clearing and all(TASKS[n].name == n for n in clearing)
    with pytest.raises(ValueError, match="unknown skill 'run'"):
        task_for("run")


def test_ground_under_follows_the_skills_rules():
    x = np.array([-1.0, 0.5, 2.0])
    box = {"x0": 0.0, "x1": 1.0, "top": 0.7}
    np.testing.assert_array_equal(ground_under(SKILL_RULES["jump"], x, **box), [0.0, 0.7, 0.7])
    np.testing.assert_array_equal(ground_under(SKILL_RULES["drop-roll"], x, **box), [0.7, 0.7, 0.0])
    np.testing.assert_array_equal(ground_under(SKILL_RULES["vault"], x, **box), [0.0, 0.0, 0.0])


def test_jump_checks_read_their_own_windows():
    foot = skeleton.FOOT_BODIES[0]
    touches = [set()] * 39 + [{(foot, "obstacle_0_step", 0.52)}]
    clip = TrackedClip(touches, ["obstacle_0_step"], 0.5, 0.0, 3.0, 0.9, 0.7, False, 0.01)
    assert JumpTask.track(clip) == (True, {"step_top_m": 0.5, "feet_on_step_top_at_end": True})
    nb, dt = len(skeleton.BODY_NAMES), 0.01
    contacts = np.zeros((2, 100, nb), bool)
    contacts[:, -5:, skeleton.BODY_NAMES.index(foot)] = True
    sole_z = np.full((2, 100, 4), 0.53)
    sole_z[1, -30:] = 0.6  # trial 1's soles are 10 cm over the top in the last 0.3 s
    end = ClosedLoopEnd(
        contacts, sole_z, sole_z[..., :2], None, np.ones(2), np.ones(2, bool), dt, 0.0, 1.0, 0.5
    )
    ok, d = JumpTask.closed_loop(end)
    assert ok.tolist() == [True, False] and list(d) == ["foot_on_step_top"]


def test_drop_roll_ends_on_its_feet():
    e = ClosedLoopEnd(
        np.zeros((1, 50, len(skeleton.BODY_NAMES)), bool),
        np.zeros((1, 50, 4)),
        np.zeros((1, 50, 2)),
        None,
        np.ones(1),
        np.ones(1, bool),
        0.01,
        0.0,
        1.0,
        1.0,
    )
    e.contacts[0, -10, skeleton.BODY_NAMES.index("pelvis")] = True
    assert not DropRollTask.closed_loop(e)[0][0]
    assert DropRollTask.sole_clearance(None, None, x0=0.0, x1=1.0, top=1.0) is None
