"""The parallel engines (terrain_runner.parallel): the same results for every engine and
worker count, clear errors for a failing task and a dead worker, and each stage that has
independent work (the §7 test, the feedback harness, the parameterize grids, the
composition search) giving the same results on 1 and 2 workers."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.parallel import Engine, TaskError, map_tasks

SKILLS = Path(__file__).resolve().parents[1] / "skills"
PROBE = "terrain_runner.parallel:probe"
TASKS = [{"seed": s} for s in range(7)]


def _probe_results(engine):
    return map_tasks(PROBE, TASKS, engine=engine, progress=False)


def test_results_are_the_same_and_in_order_for_every_worker_count():
    one = _probe_results(Engine(workers=1))
    two = _probe_results(Engine(workers=2))
    want = [float(np.random.default_rng(s).standard_normal(1000).sum()) for s in range(7)]
    assert one.results == want and two.results == want
    assert one.engine == {"engine": "in-process", "workers": 1}
    assert two.engine == {"engine": "processes", "workers": 2}
    assert two.core_seconds > 0


def test_ray_local_gives_the_same_results():
    pytest.importorskip("ray")
    ray_res = _probe_results(Engine(workers=2, ray="local"))
    assert ray_res.results == _probe_results(Engine(workers=1)).results
    assert ray_res.engine["engine"] == "ray"


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_is_named_and_what_finished_was_reported(workers):
    seen = []
    tasks = TASKS[:2] + [{"seed": 9, "fail": True}] + TASKS[2:]
    with pytest.raises(TaskError) as e:
        map_tasks(
            PROBE, tasks, engine=Engine(workers=workers), progress=False,
            on_result=lambda i, r: seen.append(i),
        )  # fmt: skip
    msg = str(e.value)
    assert msg.startswith("task 2 (seed=9, fail=True) failed: ValueError: probe 9 was asked")
    assert "\n" not in msg
    if workers == 1:  # in order: the two before it had finished, and were told
        assert seen == [0, 1]


def test_a_worker_that_dies_stops_the_map_with_a_clear_error_and_no_hang():
    t0 = time.perf_counter()
    tasks = TASKS[:3] + [{"seed": 1, "die": True}] + TASKS[3:]
    with pytest.raises(TaskError, match="a worker process died .* while running one of tasks"):
        map_tasks(PROBE, tasks, engine=Engine(workers=2), progress=False)
    assert time.perf_counter() - t0 < 60


def test_ray_names_a_failing_task():
    pytest.importorskip("ray")
    tasks = [{"seed": 1}, {"seed": 2, "fail": True}]
    with pytest.raises(TaskError, match=r"task 1 \(seed=2, fail=True\) failed on Ray: ValueError"):
        map_tasks(PROBE, tasks, engine=Engine(workers=2, ray="local"), progress=False)


def test_a_bad_task_name_fails_before_any_worker_starts():
    with pytest.raises(AttributeError):
        map_tasks("terrain_runner.parallel:no_such_task", TASKS, engine=Engine(workers=2))


def test_worker_count_flag_is_checked(capsys):
    from terrain_runner.cli import main

    assert main(["evaluate", "jump", "--stage", "compose", "--workers", "0"]) == 2
    assert "--workers: expected at least 1 worker, got 0" in capsys.readouterr().err


# ---- the stages on workers -------------------------------------------------------
def test_robustness_starts_are_the_same_on_one_and_two_workers():
    from terrain_runner.compose.evaluate import _h0

    h = _h0(SKILLS / "jump")
    tasks = [{"skill": "jump", "height": h, "d": d, "skills_dir": str(SKILLS)} for d in (30, 31)]
    fn = "terrain_runner.compose.evaluate:robustness_start"
    a = map_tasks(fn, tasks, engine=Engine(workers=1), progress=False).results
    b = map_tasks(fn, tasks, engine=Engine(workers=2), progress=False).results
    for r in a + b:
        r.pop("realtime_factor")
    assert a == b
    assert all(r["planned_takeoff_distance"] is not None for r in a)


def test_harness_parts_run_as_the_whole_batch_does():
    """The foresight's samples follow each trial's row, so a condition split into parts
    (as the workers run it) is the same trials as the whole batch."""
    from terrain_runner.feedback.evaluate import _noisy_starts
    from terrain_runner.loader import load_skill
    from terrain_runner.workers import harness_part

    sk = load_skill(SKILLS / "jump")
    starts = _noisy_starts(sk.model, sk.reference, 6, np.random.default_rng(4), 1.0)
    G = sk.reference.K
    whole = harness_part(str(sk.folder), starts, 0, G)
    parts = [harness_part(str(sk.folder), starts[lo:hi], lo, G) for lo, hi in ((0, 2), (2, 6))]
    assert np.array_equal(whole["ok"], np.concatenate([p["ok"] for p in parts]))
    assert np.array_equal(
        whole["survival_steps"], np.concatenate([p["survival_steps"] for p in parts])
    )
    for k in whole["criteria"]:
        assert np.array_equal(
            whole["criteria"][k], np.concatenate([p["criteria"][k] for p in parts])
        )
    assert whole["sim_steps"] == sum(p["sim_steps"] for p in parts)


def test_feedback_harness_is_the_same_on_one_and_two_workers():
    from terrain_runner.feedback.evaluate import feedback_metrics

    def measure(workers):
        m = feedback_metrics(
            SKILLS / "jump", trials=8, push_trials=2, seed=3, engine=Engine(workers=workers)
        )
        for k in [k for k in m if "seconds" in k or k.startswith("realtime") or k == "parallel"]:
            m.pop(k)
        return m

    a, b = measure(1), measure(2)
    assert a == b
    assert 0.0 <= a["success_rate_noise"] <= 1.0 and len(a["push_success"]) == 5


def test_height_grid_points_are_the_same_on_one_and_two_workers():
    fn = "terrain_runner.workers:height_point"
    tasks = [{"folder": str(SKILLS / "jump"), "h": h, "trials": 20, "seed": 1} for h in (0.3, 0.35)]
    a = map_tasks(fn, tasks, engine=Engine(workers=1), progress=False).results
    b = map_tasks(fn, tasks, engine=Engine(workers=2), progress=False).results
    assert a == b
    assert [p["h"] for p in a] == [0.3, 0.35] and all(p["_physics"][1] > 0 for p in a)


def test_run_grid_points_are_the_same_on_one_and_two_workers():
    fn = "terrain_runner.workers:run_grid_point"
    tasks = [
        {"folder": str(SKILLS / "run"), "theta": th, "trials": 2, "cycles": 1, "seed": 0}
        for th in ([0.0, 3.5], [2.0, 4.0])
    ]
    a = map_tasks(fn, tasks, engine=Engine(workers=1), progress=False).results
    b = map_tasks(fn, tasks, engine=Engine(workers=2), progress=False).results
    # NaN where a run held no full step: compared as text, where NaN equals NaN
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert [p["v_mps"] for p in a] == [3.5, 4.0]


def test_composition_search_is_the_same_on_two_workers_and_resumes(tmp_path):
    """Each CMA candidate a task: the same generations as in this process; a search
    stopped after one generation and resumed on workers goes on from its checkpoint."""
    from terrain_runner.compose.learn import SearchConfig, TransitionLearner
    from terrain_runner.compose.transition import Transition

    cfg = SearchConfig.for_phase("in", {"popsize": 2, "seed": 5, "problem": {"starts": 2}})
    source = {"phase": "in", "skills_dir": str(SKILLS), "skill": "jump"}
    problem = Transition(SKILLS, "jump", cfg.problem)
    serial = TransitionLearner(problem, cfg, None)
    want = [serial.step()["best_f"] for _ in range(2)]
    first = TransitionLearner(problem, cfg, tmp_path, engine=Engine(workers=2), source=source)
    got = [first.step()["best_f"]]
    assert got[0] == want[0]
    # resumed from that checkpoint on 2 workers and in this process: the same generation
    resumed = TransitionLearner(problem, cfg, tmp_path, engine=Engine(workers=2), source=source)
    again = TransitionLearner(problem, cfg, tmp_path)
    assert resumed.load_checkpoint() and again.load_checkpoint() and resumed.generation == 1
    r2, a2 = resumed.step(), again.step()
    assert r2["best_f"] == a2["best_f"] and r2["median_f"] == a2["median_f"]
    assert len(resumed.history) == 2 and resumed.core_seconds > first.core_seconds
