"""``terrain-runner bench``: humanoid simulation throughput on this machine.

Measures physics steps per second for the same workload (the humanoid
balancing on the floor under noisy PD targets, with contacts) three ways, in
one run: a plain Python ``mj_step`` loop, the batched rollout on 1 thread, and
the batched rollout on all threads. Reports medians over repeats and the
batched/1-thread ratio, and writes them to JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import mujoco
import numpy as np

from terrain_runner.character.humanoid import build_humanoid_model
from terrain_runner.sim.rollout import BatchRollout, default_threads
from terrain_runner.sim.simulation import make_state, pd_targets


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", metavar="FILE", help="write the results to this JSON file")
    p.add_argument("--nsim", type=int, default=64, help="simulations per batch (default 64)")
    p.add_argument("--nstep", type=int, default=500, help="steps per simulation (default 500)")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats; medians are reported")
    p.add_argument(
        "--threads", type=int, default=None, help="threads for the batched run (default: all cores)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--parallel",
        action="store_true",
        help="also measure the parallel engines on the runner's own work: §7 starts per second "
        "at 1 worker and at --workers, and the runner's real-time factor at 1 thread and at "
        "--threads (all cores by default)",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="--parallel: worker processes (default: all)"
    )
    p.add_argument(
        "--tasks", type=int, default=None, help="--parallel: §7 starts timed (default 2 x workers)"
    )
    p.add_argument(
        "--skills-dir", default="skills", metavar="DIR", help="--parallel: the skill folders"
    )
    p.add_argument(
        "--samcon",
        action="store_true",
        help="also measure SAMCON's sample throughput (all overheads) against raw batched rollouts",
    )


def workload(model: mujoco.MjModel, nsim: int, nstep: int, rng: np.random.Generator):
    """Start states and PD targets: standing, with noisy velocities and targets."""
    q0 = model.qpos0.copy()
    states = np.stack([make_state(model, q0, rng.normal(0.0, 0.2, model.nv)) for _ in range(nsim)])
    base = pd_targets(q0)
    # smooth noise: random targets held for 50 ms each
    hold = 25
    knots = rng.normal(0.0, 0.15, (nsim, -(-nstep // hold), model.nu))
    ctrl = base + np.repeat(knots, hold, axis=1)[:, :nstep]
    return states, ctrl


def _median_rate(fn, steps: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(steps / (time.perf_counter() - t0))
    return float(np.median(rates))


def measure(
    *, nsim: int = 64, nstep: int = 500, repeats: int = 5, threads: int | None = None, seed: int = 0
) -> dict:
    model = build_humanoid_model()
    rng = np.random.default_rng(seed)
    states, ctrl = workload(model, nsim, nstep, rng)
    threads = default_threads() if threads is None else threads
    one = BatchRollout(model, nthread=1)
    many = BatchRollout(model, nthread=threads)
    one.rollout(states[:2], ctrl[:2, :10])  # warm up (allocations)
    many.rollout(states, ctrl[:, :10])

    # plain Python loop over mj_step, on a slice of the workload
    d = mujoco.MjData(model)
    n_py = max(1, nsim // 8)

    def py_loop():
        for i in range(n_py):
            mujoco.mj_setState(model, d, states[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            for k in range(nstep):
                d.ctrl[:] = ctrl[i, k]
                mujoco.mj_step(model, d)

    rate_py = _median_rate(py_loop, n_py * nstep, repeats)
    rate_1 = _median_rate(lambda: one.rollout(states, ctrl), nsim * nstep, repeats)
    rate_n = _median_rate(lambda: many.rollout(states, ctrl), nsim * nstep, repeats)
    return {
        "steps_per_s_1thread": rate_1,
        "steps_per_s_batched": rate_n,
        "threads": threads,
        "ratio": rate_n / rate_1,
        "steps_per_s_python_loop": rate_py,
        "realtime_factor_1thread": rate_1 * model.opt.timestep,
        "timestep_s": model.opt.timestep,
        "nsim": nsim,
        "nstep": nstep,
        "repeats": repeats,
        "statistic": "median",
        "mujoco": mujoco.__version__,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
    }


def measure_samcon(*, n_samples: int = 500, fragments: int = 4, threads: int | None = None) -> dict:
    """SAMCON's simulated steps/s, sampling, scoring and selection included,
    against raw batched rollouts of the same size, measured back to back."""
    from terrain_runner.motion.load import load_clip
    from terrain_runner.tracking.reference import build_reference
    from terrain_runner.tracking.samcon import Samcon, SamconConfig

    model = build_humanoid_model()
    ref = build_reference(load_clip("run").looped(2), n_fragments=fragments + 2)
    cfg = SamconConfig(
        n_samples=n_samples, n_saved=max(1, n_samples // 10), n_passes=1, nthread=threads
    )
    s = Samcon(model, ref, cfg)
    s.step_fragment()  # warm up
    steps0, t0 = s.sim_steps, time.perf_counter()
    for _ in range(fragments):
        s.step_fragment()
    samcon_rate = (s.sim_steps - steps0) / (time.perf_counter() - t0)
    # the raw batched rate for the same batch: states and controls of one fragment
    states = np.repeat(s.current.states, -(-n_samples // len(s.current.states)), axis=0)[:n_samples]
    ctrl = np.broadcast_to(
        ref.ctrl[None, : 2 * ref.fragment_steps], (n_samples, 2 * ref.fragment_steps, model.nu)
    )
    raw = BatchRollout(model, nthread=s.rollout.nthread)
    raw.rollout(states, ctrl)
    t0 = time.perf_counter()
    for _ in range(fragments):
        raw.rollout(states, ctrl)
    raw_rate = fragments * n_samples * ctrl.shape[1] / (time.perf_counter() - t0)
    return {
        "samcon_steps_per_s": samcon_rate,
        "raw_batched_steps_per_s": raw_rate,
        "samcon_fraction_of_raw": samcon_rate / raw_rate,
        "samcon_samples": n_samples,
        "samcon_fragments_timed": fragments,
    }


def measure_parallel(
    skills_dir, *, workers: int | None = None, threads: int | None = None,
    tasks: int | None = None, repeats: int = 3,
) -> dict:  # fmt: skip
    """The parallel engines on the runner's own work, in one run (``bench --parallel``).

    - ``tasks_per_s``: §7 starts (the jump at its clip height from d = 30, 30.5, ... m,
      :func:`~terrain_runner.compose.evaluate.robustness_start`) finished per second of
      wall time by one worker (in this process) and by N worker processes, the same
      starts both times, and whether their results were the same;
    - ``runner_realtime_factor``: the default course crossed on 1 and on N simulation
      threads (``run --threads``), alternating, ``repeats`` times each: medians.
    """
    from pathlib import Path

    from terrain_runner.compose.evaluate import _h0
    from terrain_runner.compose.runner import CourseRunner, RunnerConfig
    from terrain_runner.parallel import Engine, default_workers, map_tasks
    from terrain_runner.world.course import get_course

    skills_dir = Path(skills_dir).resolve()
    n = workers or default_workers()
    nt = threads or default_threads()
    count = tasks or 2 * n
    h = _h0(skills_dir / "jump")
    todo = [
        {"skill": "jump", "height": h, "d": 30.0 + 0.5 * k, "skills_dir": str(skills_dir)}
        for k in range(count)
    ]
    out: dict = {"machine": platform.processor() or platform.machine(), "cores": default_threads()}
    timed = {}
    for w in (1, n):
        r = map_tasks(
            "terrain_runner.compose.evaluate:robustness_start", todo, engine=Engine(workers=w),
            desc=f"§7 starts, {w} worker{'s' * (w > 1)}",
        )  # fmt: skip
        timed[w] = r
    strip = [[{k: v for k, v in row.items() if k != "realtime_factor"} for row in r.results]
             for r in timed.values()]  # fmt: skip
    out["tasks"] = {
        "task": "one §7 start (jump, d = 30 m + 0.5 m k)",
        "count": count,
        "workers": n,
        "wall_s_1worker": timed[1].wall_seconds,
        "wall_s_nworkers": timed[n].wall_seconds,
        "tasks_per_s_1worker": count / timed[1].wall_seconds,
        "tasks_per_s_nworkers": count / timed[n].wall_seconds,
        "speedup": timed[1].wall_seconds / timed[n].wall_seconds,
        "same_results": strip[0] == strip[-1],
    }
    course = get_course("default")
    runners = {t: CourseRunner(course, RunnerConfig(skills_dir=skills_dir, threads=t))
               for t in (1, nt)}  # fmt: skip
    rtf: dict = {1: [], nt: []}
    outcome = {}
    for _ in range(repeats):
        for t, r in runners.items():
            c = r.cross()
            rtf[t].append(c.report.realtime_factor)
            outcome[t] = (c.report.completed, c.report.fall_x, c.qpos.shape)
    out["runner"] = {
        "course": course.name,
        "threads": nt,
        "repeats": repeats,
        "realtime_factor_1thread": float(np.median(rtf[1])),
        "realtime_factor_nthreads": float(np.median(rtf[nt])),
        "realtime_factors_1thread": rtf[1],
        "realtime_factors_nthreads": rtf[nt],
        "speedup": float(np.median(rtf[nt]) / np.median(rtf[1])),
        "same_outcome": outcome[1] == outcome[nt],
    }
    return out


def run(args: argparse.Namespace) -> int:
    if args.nsim < 1 or args.nstep < 1 or args.repeats < 1:
        raise SystemExit("terrain-runner bench: --nsim, --nstep and --repeats must be >= 1")
    res = measure(
        nsim=args.nsim, nstep=args.nstep, repeats=args.repeats, threads=args.threads, seed=args.seed
    )
    print(f"python mj_step loop : {res['steps_per_s_python_loop']:10.0f} steps/s")
    print(
        f"batched, 1 thread   : {res['steps_per_s_1thread']:10.0f} steps/s "
        f"({res['realtime_factor_1thread']:.0f}x real time)"
    )
    print(f"batched, {res['threads']} threads  : {res['steps_per_s_batched']:10.0f} steps/s")
    print(f"ratio batched/1-thread: {res['ratio']:.2f}  (medians of {res['repeats']})")
    if args.samcon:
        res.update(measure_samcon(threads=args.threads))
        print(
            f"SAMCON sampling       : {res['samcon_steps_per_s']:10.0f} steps/s, "
            f"{100 * res['samcon_fraction_of_raw']:.0f} % of raw batched rollouts "
            f"({res['raw_batched_steps_per_s']:.0f} steps/s, same batch)"
        )
    if args.parallel:
        par = measure_parallel(
            args.skills_dir, workers=args.workers, threads=args.threads, tasks=args.tasks
        )
        res["parallel"] = par
        t, r = par["tasks"], par["runner"]
        print(
            f"§7 starts           : {t['tasks_per_s_1worker']:.3f}/s on 1 worker, "
            f"{t['tasks_per_s_nworkers']:.3f}/s on {t['workers']} ({t['speedup']:.2f}x; same "
            f"results: {t['same_results']})"
        )
        print(
            f"runner, default course: {r['realtime_factor_1thread']:.2f}x real time on 1 thread, "
            f"{r['realtime_factor_nthreads']:.2f}x on {r['threads']} ({r['speedup']:.2f}x, "
            f"medians of {r['repeats']}; same outcome: {r['same_outcome']})"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
        print(f"wrote {args.json}")
    return 0
