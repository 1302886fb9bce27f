"""``evaluate SKILL --stage feedback``: the robustness harness of the feedback issue.

For the run, a trial succeeds when the character runs 20 cycles without a fall
(root below 0.5 m, or a body other than the feet touching the ground). Each
condition is run open loop (M = 0, the tracked reference alone) and closed loop:

- start-state noise: joint angles σ = 0.05 rad per axis, root velocity σ = 0.2 m/s;
- pushes: a horizontal force on the pelvis for 0.1 s, in a random direction,
  starting at a random time in cycles 2–4 (a clearing skill: anywhere in its
  clip), at 50, 100, 150, 200 and 300 N, from the clean start.

The force at which closed-loop success falls to 50 % is interpolated between
the measured forces.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.feedback.closedloop import Push, perturb_states
from terrain_runner.feedback.policy import FeedbackPolicy
from terrain_runner.feedback.setup import (
    POLICY_FILE,
    load_setup,
    make_loop,
    require_policy,
    skill_folder,
)
from terrain_runner.parallel import worker_threads
from terrain_runner.tracking import artifact
from terrain_runner.tracking.evaluate import _write_json

PUSH_FORCES = (50.0, 100.0, 150.0, 200.0, 300.0)
JOINT_SIGMA = 0.05  # rad per joint axis (the start noise)
ROOT_VEL_SIGMA = 0.2  # m/s per axis
RUN_CYCLES = 20


def _noisy_starts(model, ref, trials: int, rng, noise_scale: float) -> np.ndarray:
    """The harness's start states: the reference start with the issue's noise, scaled."""
    return perturb_states(
        model,
        ref.start_state,
        trials,
        rng,
        joint_sigma=JOINT_SIGMA * noise_scale,
        root_vel_sigma=ROOT_VEL_SIGMA * noise_scale,
    )


def _modes(policy: FeedbackPolicy):
    """``(name, M, a_hat)`` of the open loop (no feedback) and of the closed loop."""
    return [
        ("open_loop", None, None),
        ("closed_loop", [Mk[None] for Mk in policy.M], policy.a_hat[None]),
    ]


def half_force(forces, rates) -> float | None:
    """The force (N) where success crosses 50 %, linearly between measured points.

    None if success never falls to 50 % over the forces tried; 0 if it is
    already below at the smallest.
    """
    f = np.asarray(forces, float)
    r = np.asarray(rates, float)
    if r[0] < 0.5:
        return 0.0
    for i in range(1, len(f)):
        if r[i] < 0.5:
            return float(f[i - 1] + (r[i - 1] - 0.5) / (r[i - 1] - r[i]) * (f[i] - f[i - 1]))
    return None


def _pushes(rng, trials: int, lo: int, hi: int) -> dict:
    """Per force, a :class:`Push` of the harness for each trial: random direction, start in [lo, hi)."""
    out = {}
    for f in PUSH_FORCES:
        ang = rng.uniform(0, 2 * np.pi, trials)
        start = rng.integers(lo, hi, trials)
        out[f] = Push(start=start, force=f * np.stack([np.cos(ang), np.sin(ang)], 1))
    return out


def _push_summary(res: dict, rates: list[float]) -> None:
    res["push_success"] = {f"{f:.0f}": r for f, r in zip(PUSH_FORCES, rates, strict=True)}
    res["push_50pct_force_n"] = half_force(PUSH_FORCES, rates)


def _interface(out: dict) -> dict:
    """The flat keys the feedback issue's checks read, from the closed- and open-loop results."""
    closed, opened = out["closed_loop"], out["open_loop"]
    out["success_rate_noise"] = closed["start_noise_success"]
    out["success_rate_noise_open_loop"] = opened["start_noise_success"]
    out["push_success"] = closed["push_success"]
    out["push_success_open_loop"] = opened["push_success"]
    out["push_force_50pct_n"] = closed["push_50pct_force_n"]
    return out


def _run_quality(loop, ref, states: np.ndarray, ok: np.ndarray) -> dict:
    """How the surviving runs look: mean joint error against s̃ and speed, at fragment starts.

    ``states``: ``(b, G + 1, nstate)`` at the fragment boundaries. The joint
    error compares each boundary with the reference at the same phase; the
    speed is the root's horizontal distance over the run, per second.
    """
    from terrain_runner.sim.simulation import split_state
    from terrain_runner.tracking.metrics import joint_errors

    if not ok.any():
        return {"mean_joint_error_deg": None, "speed_mps": None}
    S = states[ok]
    b, G1, _ = S.shape
    _, q, _ = split_state(loop.model, S.reshape(b * G1, -1))
    k = np.arange(G1) % ref.K
    _, qr, _ = split_state(loop.model, ref.states[k * ref.F])
    je = np.degrees(joint_errors(q, np.tile(qr, (b, 1))))
    q = q.reshape(b, G1, -1)
    dist = np.linalg.norm(q[:, -1, :2] - q[:, 0, :2], axis=1)
    return {
        "mean_joint_error_deg": float(je.mean()),
        "speed_mps": float(np.median(dist / ((G1 - 1) * ref.fragment_duration))),
    }


def reference_speed(loop, ref) -> float:
    """The reference cycle's horizontal root speed (m/s)."""
    from terrain_runner.sim.simulation import split_state

    _, q, _ = split_state(loop.model, ref.states[[0, -1]])
    return float(np.linalg.norm(q[1, :2] - q[0, :2]) / ref.duration)


def realtime_factor_1core(folder, starts: np.ndarray, n_fragments: int) -> dict:
    """Simulated seconds per wall second of the skill's controller, one run at a time, one thread.

    Controller, foresight and physics all count; each start is run alone
    (batch of one) on one simulation thread.
    """
    from terrain_runner.feedback.foresight import ForesightConfig, ForesightController

    skill, _track, model, ref, setup = load_setup(folder)
    policy = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
    loop = make_loop(skill, model, ref, setup, nthread=1)
    fcfg = setup.foresight_config() or ForesightConfig(enabled=False)
    ctl = ForesightController(loop, policy, fcfg)
    sim_s, wall_s, cpu_s = 0.0, 0.0, 0.0
    for s in starts:
        st = ctl.run(s[None], n_fragments)
        sim_s += float(st.survival_steps()[0]) * ref.dt
        wall_s += st.wall_seconds
        cpu_s += st.cpu_seconds
    return {
        "realtime_factor_1core": sim_s / wall_s,
        "realtime_runs": len(starts),
        "realtime_simulated_s": sim_s,
        "realtime_wall_s": wall_s,
        "realtime_cpu_s": cpu_s,
    }


def feedback_metrics(
    folder,
    *,
    trials: int = 200,
    seed: int = 0,
    progress=None,
    noise_scale: float = 1.0,
    push_trials: int | None = None,
    engine=None,
) -> dict:
    """The harness; ``noise_scale`` scales the start noise (1: the issue's σ).

    The run succeeds by surviving 20 cycles, pushed in cycles 2-4; a clearing
    skill by its task check (with posture), pushed at a random time of its
    clip (the push ends before the clip does). A skill whose recipe sets
    ``feedback.foresight`` is measured as its controller runs, the law under
    foresight (closed loop), beside the law alone and the open loop; its trials run
    as tasks on ``engine`` (:mod:`terrain_runner.parallel`).
    """
    skill, _track, model, ref, setup = load_setup(folder)
    if setup.foresight_config() is not None:
        return _foresight_metrics(
            folder,
            trials=trials,
            seed=seed,
            progress=progress,
            noise_scale=noise_scale,
            push_trials=push_trials,
            engine=engine,
        )
    policy = FeedbackPolicy.load(folder / POLICY_FILE, setup.structure)
    loop = make_loop(skill, model, ref, setup)
    cycle_steps = ref.K * ref.F
    G, window, task = _harness_task(skill, loop)
    simulate = _law_runner(loop, G, task)

    rng = np.random.default_rng(seed)
    noisy = _noisy_starts(model, ref, trials, rng, noise_scale)
    pt = trials if push_trials is None else push_trials
    clean = np.repeat(ref.start_state[None], pt, axis=0)
    pushes = _pushes(rng, pt, *window)
    out: dict = {
        "skill": skill,
        "stage": "feedback",
        "trials": trials,
        "seed": seed,
        "noise_scale": noise_scale,
    }
    if task is None:
        out["cycles_goal"] = RUN_CYCLES
    t0 = time.process_time()
    for mode, M, a_hat in _modes(policy):
        res = _noise_result(*simulate(noisy, M, a_hat), cycle_steps)
        if progress:
            progress(f"{mode}: start noise {res['start_noise_success']:.1%}")
        rates = []
        for f in PUSH_FORCES:
            rates.append(float(simulate(clean, M, a_hat, pushes[f])[1].mean()))
            if progress:
                progress(f"{mode}: push {f:.0f} N {rates[-1]:.1%}")
        _push_summary(res, rates)
        out[mode] = res
    out["core_seconds_eval"] = time.process_time() - t0
    return _interface(out)


def _harness_task(skill: str, loop):
    """``(fragments, push window (steps), task check)`` of the harness: the run for
    ``RUN_CYCLES`` cycles, pushed in cycles 2-4, judged by survival (no task check); a
    clearing skill over its clip, pushed at any time that ends within it, judged by its
    :class:`~terrain_runner.feedback.clearing.ClearingTask`."""
    ref = loop.ref
    cycle_steps = ref.K * ref.F
    if ref.cyclic:
        return RUN_CYCLES * ref.K, (cycle_steps, 4 * cycle_steps), None
    from terrain_runner.feedback.clearing import ClearingTask

    return ref.K, (0, cycle_steps - Push.steps), ClearingTask(skill, loop)


def _law_runner(loop, G: int, task):
    """A function ``(starts, M, a_hat, push=None) -> (episode, success, criteria)`` running
    a law (or the open loop, with ``M = None``) for ``G`` fragments; criteria is None for
    the run."""

    def run(starts, M, a_hat, push=None):
        ep = loop.simulate(starts, G, M=M, a_hat=a_hat, push=push, record_steps=task is not None)
        if task is None:
            return ep, ep.survived, None
        ok, crit = task.check(ep)
        return ep, ok, crit

    return run


def _noise_result(ep, ok, crit, cycle_steps: int) -> dict:
    """A law's noisy-start result: its success and, for the run, median cycles run, or,
    for a clearing skill, each task criterion's rate."""
    res = {"start_noise_success": float(ok.mean())}
    if crit is None:
        res["start_noise_median_cycles"] = float(np.median(ep.survival_steps() / cycle_steps))
    else:
        res["criteria"] = {k: float(np.mean(v)) for k, v in crit.items()}
    return res


#: trials per task of the foresight harness (fixed, so that every engine runs the same parts)
HARNESS_CHUNK = 25


def harness_part(sk, starts, row0: int, fragments: int, push_start=None, push_force=None) -> dict:
    """Some trials of one harness condition under the skill's controller: rows ``row0 ...``
    of the condition's batch, with their own samples (``row0``). ``sk`` is the skill
    (:class:`terrain_runner.loader.Skill`); the task that runs this on a worker is
    :func:`terrain_runner.workers.harness_part`."""
    loop = sk.loop(nthread=worker_threads())
    ctl = sk.controller(loop=loop)
    _G, _window, task = _harness_task(sk.name, loop)
    push = None if push_start is None else Push(start=push_start, force=push_force)
    st = ctl.run(starts, fragments, push=push, record_steps=task is not None, row0=row0)
    out = {
        "sim_steps": int(st.sim_steps), "applied_steps": int(st.applied_steps),
        "sampled": int(st.sampled.sum()), "fragments_run": int(st.fragments.sum()),
        "survival_steps": st.survival_steps(),
    }  # fmt: skip
    if task is None:
        out["ok"] = st.survived
        out["joint_error_deg"], out["speed_mps"] = _run_quality_rows(
            loop, sk.reference, st.boundary_states, st.survived
        )
    else:
        ok, crit = task.check(st.episode())
        out["ok"] = np.asarray(ok, bool)
        out["criteria"] = {k: np.asarray(v) for k, v in crit.items()}
    return out


def _run_quality_rows(loop, ref, states: np.ndarray, ok: np.ndarray):
    """Per surviving run: its mean joint error (°) against s̃ at the fragment starts, and its
    speed (m/s) (see :func:`_run_quality`)."""
    from terrain_runner.sim.simulation import split_state
    from terrain_runner.tracking.metrics import joint_errors

    S = states[ok]
    if not len(S):
        return np.zeros(0), np.zeros(0)
    b, G1, _ = S.shape
    _, q, _ = split_state(loop.model, S.reshape(b * G1, -1))
    k = np.arange(G1) % ref.K
    _, qr, _ = split_state(loop.model, ref.states[k * ref.F])
    je = np.degrees(joint_errors(q, np.tile(qr, (b, 1)))).reshape(b, -1).mean(axis=1)
    q = q.reshape(b, G1, -1)
    dist = np.linalg.norm(q[:, -1, :2] - q[:, 0, :2], axis=1)
    return je, dist / ((G1 - 1) * ref.fragment_duration)


def _foresight_metrics(
    folder, *, trials: int, seed: int, progress, noise_scale: float, push_trials: int | None,
    engine=None,
) -> dict:  # fmt: skip
    """The harness for a law under foresight: open loop, law alone, controller.

    The run succeeds by surviving 20 cycles; a clearing skill by its task check
    over its clip (:class:`~terrain_runner.feedback.clearing.ClearingTask`).
    """
    skill, _track, model, ref, setup = load_setup(Path(folder))
    policy = FeedbackPolicy.load(Path(folder) / POLICY_FILE, setup.structure)
    fcfg = setup.foresight_config()  # not None: feedback_metrics sends only such skills here
    loop = make_loop(skill, model, ref, setup, nthread=worker_threads())
    cycle_steps = ref.K * ref.F
    G, window, task = _harness_task(skill, loop)
    rng = np.random.default_rng(seed)
    noisy = _noisy_starts(model, ref, trials, rng, noise_scale)
    pt = trials if push_trials is None else push_trials
    clean = np.repeat(ref.start_state[None], pt, axis=0)
    pushes = _pushes(rng, pt, *window)
    out: dict = {
        "skill": skill,
        "stage": "feedback",
        "trials": trials,
        "push_trials": pt,
        "seed": seed,
        "noise_scale": noise_scale,
        "controller": {"law": setup.method, "foresight": fcfg.to_dict()},
    }
    if task is None:
        out["cycles_goal"] = RUN_CYCLES
    # first, while nothing else of this harness runs: one run at a time on one thread
    out.update(realtime_factor_1core(folder, noisy[: min(4, trials)], G))
    if progress:
        progress(f"real-time factor on one core: {out['realtime_factor_1core']:.2f}")
    t0 = time.process_time()

    law_success = _law_runner(loop, G, task)
    M, a_hat = [Mk[None] for Mk in policy.M], policy.a_hat[None]
    for mode, MM, aa in (("open_loop", None, None), ("law_only", M, a_hat)):
        res = _noise_result(*law_success(noisy, MM, aa), cycle_steps)
        rates = [float(law_success(clean, MM, aa, pushes[f])[1].mean()) for f in PUSH_FORCES]
        _push_summary(res, rates)
        out[mode] = res
        if progress:
            progress(f"{mode}: start noise {res['start_noise_success']:.1%}")
    conditions = [("start noise", noisy, None)] + [
        (f"push {f:.0f} N", clean, pushes[f]) for f in PUSH_FORCES
    ]
    # each condition's trials in parts of HARNESS_CHUNK, each part a task: the same
    # parts (and so the same results) for every engine and worker count
    tasks, where = [], []
    for c, (_name, starts, push) in enumerate(conditions):
        for lo in range(0, len(starts), HARNESS_CHUNK):
            hi = min(lo + HARNESS_CHUNK, len(starts))
            tasks.append({
                "folder": str(Path(folder).resolve()), "starts": starts[lo:hi], "row0": lo,
                "fragments": G,
                "push_start": None if push is None else push.start[lo:hi],
                "push_force": None if push is None else push.force[lo:hi],
            })  # fmt: skip
            where.append(c)
    from terrain_runner.parallel import SERIAL, map_tasks

    mapped = map_tasks(
        "terrain_runner.workers:harness_part", tasks, engine=engine or SERIAL,
        desc=f"{skill}: law + foresight", progress=progress is not None,
        label=lambda i, t: f"{i} ({conditions[where[i]][0]}, trials {t['row0']}+)",
    )  # fmt: skip
    worker_cpu = mapped.core_seconds if mapped.engine["engine"] != "in-process" else 0.0
    goal = f"ran {RUN_CYCLES} cycles" if task is None else "did the task"
    res, rates, parts = {}, [], []
    for c, (name, _starts, push) in enumerate(conditions):
        got = [r for r, w in zip(mapped.results, where, strict=True) if w == c]
        parts.extend(got)
        ok = np.concatenate([r["ok"] for r in got])
        if push is None:
            res["start_noise_success"] = float(ok.mean())
            if task is None:
                cyc = np.concatenate([r["survival_steps"] for r in got]) / cycle_steps
                res["start_noise_median_cycles"] = float(np.median(cyc))
                je = np.concatenate([r["joint_error_deg"] for r in got])
                sp = np.concatenate([r["speed_mps"] for r in got])
                res["mean_joint_error_deg"] = float(np.mean(je)) if ok.any() else None
                res["speed_mps"] = float(np.median(sp)) if ok.any() else None
            else:
                res["criteria"] = {
                    k: float(np.mean(np.concatenate([r["criteria"][k] for r in got])))
                    for k in got[0]["criteria"]
                }
        else:
            rates.append(float(ok.mean()))
        if progress:
            progress(f"law + foresight, {name}: {ok.mean():.1%} {goal}")
    _push_summary(res, rates)
    res["physics_per_step"] = float(
        sum(r["sim_steps"] for r in parts) / max(sum(r["applied_steps"] for r in parts), 1)
    )
    res["sample_fraction"] = float(
        sum(r["sampled"] for r in parts) / max(sum(r["fragments_run"] for r in parts), 1)
    )
    out["closed_loop"] = res
    out["core_seconds_eval"] = time.process_time() - t0 + worker_cpu
    out["parallel"] = mapped.engine
    out = _interface(out)
    out["success_rate_noise_law_only"] = out["law_only"]["start_noise_success"]
    if task is None:
        out["median_cycles"] = res["start_noise_median_cycles"]
        out["median_cycles_law_only"] = out["law_only"]["start_noise_median_cycles"]
        out["mean_joint_error_deg"] = res["mean_joint_error_deg"]
        out["speed_mps"] = res["speed_mps"]
        out["reference_speed_mps"] = reference_speed(loop, ref)
    return out


def run_feedback(args: argparse.Namespace) -> int:
    """``evaluate --stage feedback``: the harness's noisy starts and pushes, open and closed loop."""
    from terrain_runner.parallel import Engine

    folder = skill_folder(args.skill)
    require_policy(folder)
    if args.trials < 1:
        raise InputError("--trials", "must be at least 1")
    if args.push_trials is not None and args.push_trials < 1:
        raise InputError("--push-trials", "must be at least 1")
    if args.noise_scale < 0:
        raise InputError("--noise-scale", "must be >= 0")
    if args.record and args.noise_scale != 1.0:
        raise InputError("--record", "the skill's record holds the harness at --noise-scale 1 only")
    metrics = feedback_metrics(
        folder,
        trials=args.trials,
        push_trials=args.push_trials,
        seed=args.seed,
        progress=None if args.quiet else print,
        noise_scale=args.noise_scale,
        engine=Engine.from_args(args),
    )
    doc = artifact.read_skill_json(folder)
    entry = doc["stages"].get("feedback", {})
    metrics["core_seconds"] = entry.get("compute", {}).get("core_seconds")
    metrics["complete"] = entry.get("complete")
    if args.record:  # the skill's record holds the test only (--noise-scale 1)
        artifact.write_stage(folder, "feedback", {**entry, "metrics": metrics})
        print(f"recorded in {folder / artifact.SKILL_FILE}")
    for mode in ("open_loop", "closed_loop"):
        r = metrics[mode]
        if "criteria" in r:  # a clearing skill: its task criteria
            crit = ", ".join(f"{k} {v:.0%}" for k, v in r["criteria"].items())
            noise = f"start noise {r['start_noise_success']:.1%} ({crit})"
        else:
            noise = (
                f"start noise {r['start_noise_success']:.1%} "
                f"(median {r['start_noise_median_cycles']:.1f} cycles)"
            )
        pushes = ", ".join(f"{f} N {v:.0%}" for f, v in r["push_success"].items())
        half = r["push_50pct_force_n"]
        print(
            f"{mode:12s} {noise}; pushes: {pushes}; "
            f"50% at {'> 300' if half is None else f'{half:.0f}'} N"
        )
    return _write_json(args.json, metrics)
