"""The course runner: its state machine, its report, its command line, and physics."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.cli import main
from terrain_runner.compose.cli import phase_at
from terrain_runner.compose.evaluate import start_distances
from terrain_runner.compose.machine import Phase, View, next_phase
from terrain_runner.compose.report import CourseReport, ObstacleReport
from terrain_runner.world.course import flat_course, get_course


# ---- the state machine --------------------------------------------------------
@pytest.mark.parametrize(
    "phase, view, expect",
    [
        (Phase.RUN, View(obstacle_ahead=True, steps_left=5), Phase.RUN),
        (Phase.RUN, View(obstacle_ahead=True, steps_left=1), Phase.TRANS_IN),
        (Phase.RUN, View(obstacle_ahead=True, steps_left=0), Phase.TRANS_IN),
        (Phase.TRANS_IN, View(obstacle_ahead=True, steps_left=0), Phase.CLEAR),
        (Phase.CLEAR, View(obstacle_ahead=True), Phase.TRANS_OUT),
        (Phase.TRANS_OUT, View(obstacle_ahead=True, steps_left=4), Phase.RUN),
        (Phase.TRANS_OUT, View(obstacle_ahead=True, steps_left=1), Phase.TRANS_IN),
        (Phase.TRANS_OUT, View(obstacle_ahead=False), Phase.RUN),
        (Phase.RUN, View(obstacle_ahead=False, passed_end=False), Phase.RUN),
        (Phase.RUN, View(obstacle_ahead=False, passed_end=True), Phase.DONE),
        (Phase.RUN, View(obstacle_ahead=True, passed_end=True, steps_left=3), Phase.RUN),
        (Phase.CLEAR, View(fell=True), Phase.FELL),
        (Phase.RUN, View(fell=True, passed_end=True), Phase.FELL),
    ],
)
def test_state_machine_transitions(phase, view, expect):
    assert next_phase(phase, view) is expect


@pytest.mark.parametrize("final", [Phase.DONE, Phase.FELL])
def test_nothing_follows_the_end(final):
    with pytest.raises(ValueError, match="ended"):
        next_phase(final, View())


def test_a_course_runs_through_every_phase_in_order():
    """Driving the machine with a plan that counts down visits each phase once per obstacle."""
    phase, seen, obstacles, steps = Phase.RUN, [], 2, 3
    while phase not in (Phase.DONE, Phase.FELL):
        seen.append(phase)
        if phase is Phase.RUN:
            steps -= 1
        elif phase is Phase.TRANS_OUT:
            obstacles, steps = obstacles - 1, 3
        phase = next_phase(
            phase, View(obstacle_ahead=obstacles > 0, steps_left=steps, passed_end=obstacles == 0)
        )
    per = [Phase.RUN, Phase.RUN, Phase.TRANS_IN, Phase.CLEAR, Phase.TRANS_OUT]
    assert seen == per + per
    assert phase is Phase.DONE


# ---- the report ----------------------------------------------------------------
def test_report_is_strict_json_with_the_promised_keys(tmp_path):
    o = ObstacleReport(index=0, type="step", skill="jump", x=15.0, height=0.5, in_range=True)
    o.planned_takeoff_distance, o.actual_takeoff_distance = 3.2, float("nan")
    rep = CourseReport(course="c", completed=False, obstacles=[o], sim_seconds=6.0,
                       wall_seconds=2.0, fall_time=4.5, fall_x=14.8, fall_phase="clear")  # fmt: skip
    path = tmp_path / "r.json"
    rep.write(path)
    d = json.loads(path.read_text())
    assert d["realtime_factor"] == pytest.approx(3.0)
    assert d["completed"] is False
    assert d["fall"] == {"time_s": 4.5, "x_m": 14.8, "phase": "clear"}
    ob = d["obstacles"][0]
    assert {
        "skill",
        "height",
        "success",
        "planned_takeoff_distance",
        "actual_takeoff_speed",
        "handover_in_sigma",
        "handover_out_sigma",
    } <= set(ob)
    assert ob["actual_takeoff_distance"] is None  # NaN is not JSON
    assert (ob["skill"], ob["height"], ob["success"]) == ("jump", 0.5, False)


def test_start_distances_are_the_papers_701():
    d = start_distances(0.1)
    assert len(d) == 701 and d[0] == 30.0 and d[-1] == pytest.approx(100.0)
    assert len(start_distances(10.0)) == 8
    with pytest.raises(ValueError):
        start_distances(0.0)


def test_phase_at_finds_the_phase_of_a_step():
    phases = [(0, "run"), (400, "transIn"), (600, "clear jump")]
    assert [phase_at(phases, i) for i in (0, 399, 400, 599, 600, 10_000)] == [
        "run", "run", "transIn", "transIn", "clear jump", "clear jump",
    ]  # fmt: skip


# ---- the command line ------------------------------------------------------------
def _error(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_run_without_outputs_says_what_to_give(capsys):
    assert "--json" in _error(capsys, "run")


def test_run_names_the_bad_course_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nobstacles:\n  - type: wall\n    x: 3\n    height: 0.5\n")
    line = _error(capsys, "run", str(bad), "--json", str(tmp_path / "r.json"))
    assert "bad.yaml:3" in line


def test_run_names_a_skills_folder_without_skills(tmp_path, capsys):
    line = _error(capsys, "run", "--skills-dir", str(tmp_path), "--json", str(tmp_path / "r.json"))
    assert "run" in line and str(tmp_path) in line


def test_evaluate_without_a_stage_says_so(capsys):
    assert "--stage" in _error(capsys, "evaluate", "jump")


# ---- physics -----------------------------------------------------------------------
def test_runner_crosses_flat_ground_to_the_end():
    from terrain_runner.compose.runner import CourseRunner

    rep = CourseRunner(flat_course(10.0)).cross().report
    assert rep.completed, rep.to_dict()
    assert rep.distance >= 10.0 and rep.fall_time is None
    assert rep.sim_seconds > 2.0 and rep.realtime_factor > 0
    assert all(s["phase"] == "run" for s in rep.steps)
    # the direction tracker keeps it on the track
    assert all(abs(s["turn_deg"]) <= 2.0 for s in rep.steps)


def test_runner_meets_the_first_obstacle_on_its_first_stance_and_reports_it():
    """On the default course the planner's step count lands the jump's first stance on the
    right foot, and the report gives the planned (u_h, v_h) of the family member."""
    from terrain_runner.compose.runner import CourseRunner

    course = get_course("default")
    runner = CourseRunner(course)
    cr = runner.cross()
    rep = cr.report
    assert [(o.skill, o.height) for o in rep.obstacles] == [
        (o.skill, o.height) for o in course.obstacles
    ]
    sk = runner.skill("jump")
    u_h, v_h = sk.uv(course.obstacles[0].height)
    first = rep.obstacles[0]
    assert first.planned_takeoff_distance == pytest.approx(u_h)
    assert first.planned_takeoff_speed == pytest.approx(v_h)
    assert math.isfinite(first.actual_takeoff_distance)
    # the gap at each seam, in σ of the law that takes over: the run hands the jump a
    # state well outside the clear's own noisy starts (about 2 σ)
    assert 2.0 < first.handover_in_sigma < 50.0
    out = [s for s in rep.steps if s["phase"] == "transOut"]
    assert out, "the jump on the default course is cleared and handed back"
    assert first.handover_out_sigma == pytest.approx(out[0]["deviation"], abs=1e-3)
    clear = [s for s in rep.steps if s["phase"] == "clear"]
    assert clear and clear[0]["stance"] == sk.stance0
    # the clear samples harder only where the take-off missed its spot; the transOut
    # and the next recovery_steps run steps sample harder after every clear
    cfg = runner.cfg
    miss = abs(first.actual_takeoff_distance - first.planned_takeoff_distance)
    assert first.escalated == (miss > cfg.escalate_error_m)
    assert clear[0]["sampling"] == ("escalated" if first.escalated else "recipe")
    phases_of = [s["phase"] for s in rep.steps]
    i = phases_of.index("transOut")
    after = rep.steps[i : i + 1 + cfg.recovery_steps]
    assert all(s["sampling"] == "escalated" for s in after if s["phase"] in ("run", "transOut"))
    assert all(s["sampling"] == "recipe" for s in rep.steps[: phases_of.index("clear")])
    # the approach replanned every step, and the transIn step came right before the jump
    phases = [s["phase"] for s in rep.steps]
    assert phases.index("transIn") == phases.index("clear") - 1
    assert np.isfinite(cr.qpos).all() and len(cr.qpos) == round(rep.sim_seconds / cr.dt) + 1


def test_recipe_sampling_never_escalates():
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig

    cfg = RunnerConfig(escalate=False, escalate_error_m=0.0)  # would escalate every clear
    rep = CourseRunner(get_course("default"), cfg).cross().report
    assert any(s["phase"] == "clear" for s in rep.steps)
    assert all(s["sampling"] == "recipe" for s in rep.steps if "sampling" in s)
    assert not any(o.escalated for o in rep.obstacles)


# ---- the transition learner ------------------------------------------------------
class _Bowl:
    """A stand-in problem with the learner's interface: cost |x - 1|² per 'start'."""

    dim = 4

    def evaluate(self, x):
        c = float(np.sum((np.asarray(x) - 1.0) ** 2))
        return np.full(3, c), np.full(3, c < 0.5)


def test_learner_descends_is_seeded_and_resumes(tmp_path):
    from terrain_runner.compose.learn import SearchConfig, TransitionLearner

    cfg = SearchConfig.for_phase("in", {"popsize": 8, "sigma0": 0.5, "seed": 3})
    a = TransitionLearner(_Bowl(), cfg, tmp_path)
    recs = [a.step() for _ in range(12)]
    assert recs[-1]["best_f"] < 0.3 * recs[0]["best_f"]
    b = TransitionLearner(_Bowl(), cfg, None)
    assert [b.step()["best_f"] for _ in range(3)] == [r["best_f"] for r in recs[:3]]  # same seed
    c = TransitionLearner(_Bowl(), cfg, tmp_path)
    assert c.load_checkpoint()
    assert c.generation == 12 and np.array_equal(c.best_x, a.best_x)
    np.testing.assert_allclose(c._es.mean, a._es.mean)
    other = TransitionLearner(_Bowl(), SearchConfig.for_phase("in", {"popsize": 6}), tmp_path)
    assert not other.load_checkpoint()  # other settings: start over


# ---- reference blending -------------------------------------------------------------
def test_transin_blend_leaves_the_step_and_shows_the_clearing_reference_ahead():
    """The transIn controller keeps the run's reference over the step and puts the
    clearing reference in the foresight's look-ahead; the family's own loop is untouched."""
    from pathlib import Path

    from terrain_runner.compose.blend import transin_controller
    from terrain_runner.compose.runner import ClearingSkill
    from terrain_runner.parameterize.train import load_family
    from terrain_runner.world.build import compile_scene
    from terrain_runner.world.course import single_obstacle_course

    scene = compile_scene(single_obstacle_course("jump", 0.31, x=12.0))
    run = load_family(Path("skills/run"), nthread=1, scene=scene)
    sk = ClearingSkill(Path("skills/jump"), scene)
    c_ctl, _ = sk.family.controller(0.31, sk.z(0.31), sk.foresight)
    theta = (0.0, 3.0)
    ctl = run.controller(theta, run.guess(theta))
    before = [v.copy() for v in ctl.loop._s_ref], ctl.loop.ref.ctrl.copy()
    K, half, L = run.K, run.K // 2, ctl.cfg.lookahead
    g = 12  # a transIn step from fragment 4 (stance 0) into the jump's stance 1
    t = transin_controller(ctl, c_ctl.loop, g, half)
    # the run's own loop is not changed
    for v, w in zip(ctl.loop._s_ref, before[0], strict=True):
        np.testing.assert_array_equal(v, w)
    np.testing.assert_array_equal(ctl.loop.ref.ctrl, before[1])
    k0 = g % K
    p = ctl.loop.ref.F // ctl.loop.control_steps
    # over the step: the run's reference
    for f in range(half):
        np.testing.assert_array_equal(t.loop.ref.ctrl[(k0 + f) % K], before[1][(k0 + f) % K])
        np.testing.assert_array_equal(t.loop._s_ref[0][(k0 + f) * p], before[0][0][(k0 + f) * p])
    # ahead: the clearing reference's targets and stance
    jump_ctrl = c_ctl.loop.ref.ctrl
    first = (k0 + half) % K
    np.testing.assert_allclose(t.loop.ref.ctrl[first, 0], jump_ctrl[0, 0])
    assert [t.loop.ref.stance[(k0 + half + f) % K] for f in range(L)] == list(
        c_ctl.loop.ref.stance[:L]
    )
    assert not np.allclose(t.loop._s_ref[0][first * p], before[0][0][first * p])


def test_evaluate_courses_and_compose_reject_bad_input(capsys, tmp_path):
    assert "--count" in _error(capsys, "evaluate", "courses", "--count", "0")
    assert "skill.json" in _error(capsys, "compose", str(tmp_path))
    assert "clearing skill" in _error(capsys, "compose", "run")
    assert "--step" in _error(capsys, "evaluate", "jump", "--stage", "compose", "--step", "0")
    assert "--step" in _error(capsys, "evaluate", "jump", "--stage", "placement", "--step", "-1")
    assert "clearing skill" in _error(capsys, "evaluate", "run", "--stage", "placement")


def test_placement_reports_the_takeoff_miss_per_approach():
    """The placement table: one start per approach here (step = span), each a real runner
    crossing; the errors are the runs' own actual − planned take-off distances."""
    from terrain_runner.compose.evaluate import PLACEMENT_APPROACHES, placement

    out = placement("jump", 3.0, Path("skills"), span=3.0)
    assert [r["start_distance_m"] for r in out["runs"]] == list(PLACEMENT_APPROACHES)
    for a, run in zip(PLACEMENT_APPROACHES, out["runs"], strict=True):
        row = out["by_approach"][f"{a:g}"]
        assert row["starts"] == 1
        if run["actual_takeoff_distance"] is None:
            assert row["reached_takeoff"] == 0 and row["median_abs_error_m"] is None
        else:
            err = abs(run["actual_takeoff_distance"] - run["planned_takeoff_distance"])
            assert row["reached_takeoff"] == 1
            assert row["median_abs_error_m"] == pytest.approx(err)
            assert row["p95_abs_error_m"] == pytest.approx(err)
    # the runner reaches the jump's take-off from 8 m (it clears the default course's step)
    assert out["by_approach"]["8"]["reached_takeoff"] == 1
