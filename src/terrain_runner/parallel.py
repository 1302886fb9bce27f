"""Independent work on every core, and on a cluster: one way, used by every stage.

A *task* is a module-level function named by its import path and a dict of plain
data (a skill folder's path, a seed, a height, a few arrays): never a pickled
controller. A worker rebuilds what the task needs from the folder
(:class:`terrain_runner.skill.Skill`, loaded once per worker process) and returns
plain data. Three engines run the same tasks:

- **in process** (``--workers 1``): one after another, as before;
- **worker processes** (``--workers N``, all cores by default): a
  :class:`concurrent.futures.ProcessPoolExecutor` of ``spawn``-ed processes, each
  simulating on one thread;
- **Ray** (``--ray ADDRESS``): the same tasks as Ray tasks. ``--ray local`` starts a
  private Ray instance inside the command (``ray.init(num_cpus=N)``), ``--ray auto``
  joins a running cluster (``ray start --head`` on the head node), any other value
  is a cluster address. Ray is an optional extra (``pip install -e ".[cluster]"``),
  imported only when asked for.

**Results are identical for every engine and every N.** Each task carries its own
seed (or the rows of the draws it uses), no task reads another's state, physics is
bit-identical at any thread count (``sim/rollout.py``), and results are gathered in
task order. A task that raises, or a worker that dies, stops the map with a
:class:`TaskError` that names the task; nothing hangs, and ``on_result`` has already
been told every task that finished, so a caller that checkpoints keeps them.

Each result comes back with the worker's CPU seconds (:attr:`MapResult.core_seconds`),
so that a stage's ``skill.json`` counts the compute its workers spent.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import importlib
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from terrain_runner.errors import TerrainRunnerError


class TaskError(TerrainRunnerError):
    """A task raised, or the worker running it died; the message names the task."""


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class Engine:
    """Where tasks run.

    Attributes:
      workers: worker processes (1: in this process, one task after another; None:
        every core this process may use). With ``ray``, the CPUs of a private local
        instance (``--ray local``).
      ray: None (local processes), ``"local"`` (a private Ray instance started here),
        ``"auto"`` (a running cluster) or a cluster address.
    """

    workers: int | None = None
    ray: str | None = None

    @property
    def n(self) -> int:
        return default_workers() if self.workers is None else int(self.workers)

    def describe(self) -> dict:
        """What ran the tasks, for a report."""
        if self.ray is not None:
            return {"engine": "ray", "ray": self.ray, "workers": self.workers}
        return {"engine": "processes" if self.n > 1 else "in-process", "workers": self.n}

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> Engine:
        from terrain_runner.errors import InputError

        w = getattr(args, "workers", None)
        if w is not None and w < 1:
            raise InputError("--workers", f"expected at least 1 worker, got {w}")
        return cls(workers=w, ray=getattr(args, "ray", None))


SERIAL = Engine(workers=1)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--ray ADDRESS``, for every command that has independent work."""
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes for independent trials (default: every core; 1: this process)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run the trials as Ray tasks: `local` (a private instance here), `auto` (a "
        "running cluster, after `ray start --head`) or a cluster address; needs "
        'pip install -e ".[cluster]"',
    )


@dataclass
class MapResult:
    """The results of :func:`map_tasks`, in task order, and what they cost."""

    results: list
    core_seconds: float
    wall_seconds: float
    engine: dict = field(default_factory=dict)


# ---- in the worker ---------------------------------------------------------------
def _resolve(name: str) -> Callable:
    module, _, fn = name.partition(":")
    return getattr(importlib.import_module(module), fn)


class TaskFailed(Exception):
    """A task's exception, as one line of text (what crosses back from a worker)."""


def call(name: str, task: dict):
    """Run task ``name`` (``"module:function"``) on ``task``: ``(result, cpu seconds)``.

    Any exception becomes a :class:`TaskFailed` carrying its type, message and the line
    it was raised at, so that it crosses a process boundary whole."""
    t = time.process_time()
    try:
        out = _resolve(name)(**task)
    except Exception as e:
        raise TaskFailed(_one_line(e)) from None
    return out, time.process_time() - t


def _worker_init() -> None:
    # one simulation thread per worker: the workers are the parallelism
    os.environ.setdefault("TERRAIN_RUNNER_THREADS", "1")


# ---- the map ---------------------------------------------------------------------
def map_tasks(
    fn: str,
    tasks: Sequence[dict],
    *,
    engine: Engine = SERIAL,
    desc: str | None = None,
    label: Callable[[int, dict], str] | None = None,
    on_result: Callable[[int, object], None] | None = None,
    progress: bool = True,
    cost: Callable[[dict], float] | None = None,
) -> MapResult:
    """Run ``fn`` (``"module:function"``) on every task; the results in task order.

    ``cost(task)``: how long a task is expected to take, relative to the others. The
    workers take the longest first, so that no long task is left to run alone at the
    end (it changes the order tasks run in, never their results or the order those
    come back in).

    ``on_result(i, result)`` is called as each task finishes (in finishing order), so
    that a caller can checkpoint. ``label(i, task)`` names a task in an error (default:
    its index and its keys' scalar values). The progress bar (stderr, with an ETA)
    counts finished tasks.
    """
    from tqdm import tqdm

    _resolve(fn)  # a bad name fails here, before any worker starts
    label = label or _default_label
    bar = tqdm(
        total=len(tasks), desc=desc or fn.rpartition(":")[2], unit="task", file=sys.stderr,
        disable=not progress or not tasks, dynamic_ncols=True,
    )  # fmt: skip
    t0 = time.perf_counter()
    results: list = [None] * len(tasks)
    cpu = [0.0]

    def done(i, out, c):
        results[i] = out
        cpu[0] += c
        if on_result is not None:
            on_result(i, out)
        bar.update(1)

    try:
        if engine.ray is not None:
            _map_ray(fn, tasks, engine, label, done, _order(tasks, cost))
        elif engine.n <= 1 or len(tasks) <= 1:
            for i, task in enumerate(tasks):
                try:
                    out, c = call(fn, task)
                except TaskFailed as e:
                    raise TaskError(f"task {label(i, task)} failed: {e}") from None
                done(i, out, c)
        else:
            _map_processes(fn, tasks, engine.n, label, done, _order(tasks, cost))
    finally:
        bar.close()
    return MapResult(results, cpu[0], time.perf_counter() - t0, engine.describe())


def _order(tasks, cost) -> list[int]:
    """The order to start tasks in: the costliest first (stable), or as given."""
    if cost is None:
        return list(range(len(tasks)))
    return sorted(range(len(tasks)), key=lambda i: -float(cost(tasks[i])))


def _map_processes(fn, tasks, n, label, done, order) -> None:
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")
    ex = cf.ProcessPoolExecutor(
        max_workers=min(n, len(tasks)), mp_context=ctx, initializer=_worker_init
    )
    futures = {ex.submit(call, fn, tasks[i]): i for i in order}
    finished: set[int] = set()
    try:
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                out, c = fut.result()
            except BrokenProcessPool:
                # the pool cannot say which task its dead worker held: one of the first
                # unfinished ones (tasks start in order, n at a time)
                todo = [j for j in order if j not in finished][: n + 1]
                who = ", ".join(label(j, tasks[j]) for j in todo)
                raise TaskError(
                    f"a worker process died (killed, or out of memory) while running one of "
                    f"tasks {who}; {len(finished)} of {len(tasks)} tasks had finished"
                ) from None
            except TaskFailed as e:
                raise TaskError(f"task {label(i, tasks[i])} failed: {e}") from None
            finished.add(i)
            done(i, out, c)
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def _ray_init(engine: Engine):
    try:
        import ray
    except ImportError:
        raise TerrainRunnerError(
            '--ray needs Ray: pip install -e ".[cluster]" (or pip install "ray>=2.9")'
        ) from None
    if not ray.is_initialized():
        kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if engine.ray == "local":
            # a private instance: its own head, never a running cluster's
            ray.init(address="local", num_cpus=engine.n, **kw)
        else:
            try:
                ray.init(address=engine.ray, **kw)
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise TerrainRunnerError(
                    f"--ray {engine.ray}: no Ray cluster there ({_one_line(e)}); start one "
                    "with `ray start --head`, or use --ray local"
                ) from None
    return ray


def _map_ray(fn, tasks, engine, label, done, order) -> None:
    ray = _ray_init(engine)
    remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
    refs = {remote.remote(fn, tasks[i]): i for i in order}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                i = refs[r]
                try:
                    out, c = ray.get(r)
                except ray.exceptions.RayTaskError as e:
                    cause = getattr(e, "cause", None)
                    text = str(cause) if isinstance(cause, TaskFailed) else _one_line(e)
                    raise TaskError(f"task {label(i, tasks[i])} failed on Ray: {text}") from None
                except ray.exceptions.RayError as e:
                    raise TaskError(
                        f"task {label(i, tasks[i])}: its Ray worker died ({_one_line(e)})"
                    ) from None
                done(i, out, c)
    finally:
        for r in pending:
            ray.cancel(r, force=True)
        if engine.ray == "local":
            ray.shutdown()


def _ray_call(name: str, task: dict):
    os.environ.setdefault("TERRAIN_RUNNER_THREADS", "1")
    return call(name, task)


def _default_label(i: int, task: dict) -> str:
    keys = ", ".join(
        f"{k}={v}" for k, v in task.items() if isinstance(v, str | int | float) and len(str(v)) < 60
    )
    return f"{i}" + (f" ({keys})" if keys else "")


def _one_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    text = f"{type(e).__name__}: {msg[-1] if msg else ''}"
    tb = traceback.extract_tb(e.__traceback__)
    if tb:
        f = tb[-1]
        text += f" (at {os.path.basename(f.filename)}:{f.lineno})"
    return text


def worker_threads() -> int | None:
    """Simulation threads for a batched rollout in this process: 1 inside a worker (the
    workers are the parallelism), else None (every core)."""
    v = os.environ.get("TERRAIN_RUNNER_THREADS")
    return int(v) if v else None


def probe(seed: int, n: int = 1000, fail: bool = False, die: bool = False) -> float:
    """The engines' self-test task: the sum of ``n`` normal draws of ``seed``; ``fail``
    raises, ``die`` ends the worker process at once (as a crash or the OOM killer would)."""
    import numpy as np

    if die:
        os._exit(3)
    if fail:
        raise ValueError(f"probe {seed} was asked to fail")
    return float(np.random.default_rng(seed).standard_normal(n).sum())
