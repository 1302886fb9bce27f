"""``terrain-runner compose SKILL``: learn the skill's transIn by CMA-ES (paper §5.2).

The problem is :class:`~terrain_runner.compose.transition.Transition`: θ_in
(v_in), the take-off distance the planner aims for (u_in) and the transIn step's
time-scaling and action offsets (the affine part of M'_θin, Eq. 12), scored by
the clearing skill's Eq. 10 cost over perturbed running states.

:class:`TransitionLearner` is ask/tell and checkpoints to
``compose_checkpoint.npz`` in the skill folder after every generation (CMA's
mean, step size and covariance, the best candidate, the history); a resumed run
restarts CMA's evolution paths, nothing more. At the end the best candidate is
measured on running states of another seed and written to ``compose.npz`` with
its record in ``skill.json`` (``stages.compose``: config, metrics, compute).

Not learned here (the paper's other composition parameters): the clearing
maneuver's M'_h (Eq. 13), the second round from re-simulated references, and
S_θout (Eq. 14).
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cma
import mujoco
import numpy as np

from terrain_runner import __version__
from terrain_runner.compose.artifact import FILES, FORMAT_VERSION
from terrain_runner.compose.transition import TransitionConfig, TransOutConfig

CHECKPOINT = FILES["in"][0]


#: phase -> (its problem's settings, the search's defaults)
PHASES = {
    "in": (TransitionConfig, {"popsize": 10, "generations": 25, "validation_starts": 24}),
    "out": (TransOutConfig, {"popsize": 8, "generations": 15, "validation_starts": 16}),
}


@dataclass(frozen=True)
class SearchConfig:
    """CMA-ES settings of one transition search (the recipe's ``compose: {in: ...}`` or
    ``{out: ...}``), with its problem's settings."""

    problem: TransitionConfig | TransOutConfig
    popsize: int
    generations: int
    validation_starts: int
    sigma0: float = 1.0
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_phase(cls, phase: str, d: dict | None = None) -> SearchConfig:
        """The settings of ``phase`` ("in" or "out"): its defaults, updated by ``d``."""
        problem_cls, defaults = PHASES[phase]
        d = {**defaults, **dict(d or {})}
        problem = problem_cls(**dict(d.pop("problem", None) or {}))
        return cls(problem=problem, **d)


class TransitionLearner:
    """CMA-ES over a transition problem's x (:class:`~.transition.Transition` or
    :class:`~.transition.TransOut`), ask/tell, checkpointed (module docstring)."""

    def __init__(
        self, problem, cfg, out_dir: Path | None = None, checkpoint: str = CHECKPOINT, *,
        engine=None, source: dict | None = None,
    ):  # fmt: skip
        """``engine`` (:mod:`terrain_runner.parallel`) runs each candidate as a task where
        it has more than one worker; a worker rebuilds the problem from ``source``
        (``{"phase", "skills_dir", "skill"}``) and the search's problem settings."""
        from terrain_runner.parallel import SERIAL

        self.problem, self.cfg, self.out_dir = problem, cfg, out_dir
        self.checkpoint = checkpoint
        self.engine = engine or SERIAL
        self.source = source
        if (self.engine.ray or self.engine.n > 1) and source is None:
            raise ValueError("a parallel search needs the problem's source to rebuild it")
        self.generation = 0
        self.best_x: np.ndarray | None = None
        self.best_f = np.inf
        self.history: list[dict] = []
        self.core_seconds = 0.0
        self._gen_rng = np.random.default_rng([cfg.seed, 1, 0])
        self._es = self._new_es(np.zeros(problem.dim), cfg.sigma0)

    def _new_es(self, x0, sigma) -> cma.CMAEvolutionStrategy:
        opts = {
            "seed": self.cfg.seed + 1 + self.generation,
            "verb_log": 0,
            "verbose": -9,
            "popsize": self.cfg.popsize,
            # each generation's samples from its own generator, not numpy's global one
            # (which pycma seeds and draws from): two searches in one process, or one
            # resumed beside another, draw what each would alone
            "randn": lambda *shape: self._gen_rng.standard_normal(shape),
        }
        return cma.CMAEvolutionStrategy(np.asarray(x0, float), sigma, opts)

    def ask(self) -> np.ndarray:
        self._gen_rng = np.random.default_rng([self.cfg.seed, 1, self.generation])
        return np.array(self._es.ask())

    def tell(self, X: np.ndarray, f: np.ndarray, success: np.ndarray) -> dict:
        self._es.tell(list(X), list(f))
        i = int(np.argmin(f))
        if f[i] < self.best_f:
            self.best_f, self.best_x = float(f[i]), X[i].copy()
        rec = {
            "generation": self.generation,
            "best_f": float(f[i]),
            "median_f": float(np.median(f)),
            "best_success": float(success[i]),
            "sigma": float(self._es.sigma),
        }
        self.generation += 1
        self.history.append(rec)
        return rec

    def step(self) -> dict:
        t = time.process_time()
        X = self.ask()
        f, ok = np.zeros(len(X)), np.zeros(len(X))
        worker_cpu = 0.0
        if self.engine.ray is None and self.engine.n <= 1:
            scored = [self.problem.evaluate(x) for x in X]
        else:  # each candidate a task, rebuilt in its worker from the folder
            from terrain_runner.parallel import map_tasks

            tasks = [
                {**self.source, "problem": asdict(self.cfg.problem), "x": np.asarray(x, float)}
                for x in X
            ]
            res = map_tasks(
                "terrain_runner.compose.learn:evaluate_candidate", tasks, engine=self.engine,
                desc=f"generation {self.generation}", progress=False,
                label=lambda i, _t: f"candidate {i} of generation {self.generation}",
            )  # fmt: skip
            scored, worker_cpu = res.results, res.core_seconds
        for k, (c, s) in enumerate(scored):
            f[k], ok[k] = float(np.mean(c)), float(np.mean(s))
        rec = self.tell(X, f, ok)
        self.core_seconds += time.process_time() - t + worker_cpu
        rec["core_seconds"] = self.core_seconds
        if self.out_dir is not None:
            self.save_checkpoint()
        return rec

    # ---- checkpoint ----------------------------------------------------------
    def save_checkpoint(self) -> None:
        es = self._es
        arrays = {
            "version": np.array(FORMAT_VERSION),
            "generation": np.array(self.generation),
            "best_f": np.array(self.best_f),
            "core_seconds": np.array(self.core_seconds),
            "history": np.array(json.dumps(self.history)),
            "config": np.array(json.dumps(self.cfg.to_dict())),
            "es_mean": np.asarray(es.mean),
            "es_sigma": np.array(es.sigma),
            "es_C": np.asarray(es.sm.C),
        }
        if self.best_x is not None:
            arrays["best_x"] = self.best_x
        tmp = self.out_dir / (self.checkpoint + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(self.out_dir / self.checkpoint)

    def load_checkpoint(self) -> bool:
        """Resume from the checkpoint; False if there is none or its settings differ."""
        path = self.out_dir / self.checkpoint
        if not path.is_file():
            return False
        with np.load(path, allow_pickle=False) as z:
            if int(z["version"]) != FORMAT_VERSION:
                return False
            if json.loads(str(z["config"])) != json.loads(json.dumps(self.cfg.to_dict())):
                return False
            self.generation = int(z["generation"])
            self.best_f = float(z["best_f"])
            self.core_seconds = float(z["core_seconds"])
            self.history = json.loads(str(z["history"]))
            self.best_x = np.array(z["best_x"]) if "best_x" in z else None
            es = self._new_es(np.array(z["es_mean"]), float(z["es_sigma"]))
            es.sm.C = np.array(z["es_C"])
            es.sm._decompose_C()
            self._es = es
        return True


def evaluate_candidate(phase: str, skills_dir: str, skill: str, problem: dict, x) -> tuple:
    """One CMA candidate's ``(costs, successes)`` (a task of :meth:`TransitionLearner.step`),
    on the problem rebuilt in this worker from the skill folders (once per worker)."""
    c, s = _problem(phase, skills_dir, skill, json.dumps(problem, sort_keys=True)).evaluate(
        np.asarray(x, float)
    )
    return np.asarray(c), np.asarray(s)


@functools.lru_cache(maxsize=4)
def _problem(phase: str, skills_dir: str, skill: str, problem_json: str):
    from terrain_runner.compose.transition import Transition, TransOut

    problem_cls, cfg_cls = (Transition, TransitionConfig) if phase == "in" else (
        TransOut, TransOutConfig)  # fmt: skip
    return problem_cls(Path(skills_dir), skill, cfg_cls(**json.loads(problem_json)))


# ---- the artifact ----------------------------------------------------------------
def save_transition(folder: Path, problem, x: np.ndarray, phase: str = "in") -> None:
    p = problem.decode(x)
    extra = (
        {"v_in": np.array(p["v_in"]), "u_in": np.array(p["u_in"]), "dz_clear": p["dz_clear"],
         "blend": np.array(bool(problem.cfg.blend))}
        if phase == "in"
        else {"v_out": np.array(p["v_out"])}
    )  # fmt: skip
    np.savez_compressed(
        folder / FILES[phase][1],
        version=np.array(FORMAT_VERSION),
        height=np.array(problem.h),
        x=np.asarray(x, float),
        names=np.array(problem.names),
        scale=problem.scale,
        dz=np.asarray(p["dz"], float),
        **extra,
    )


def validate(problem_cls, problem_cfg, skills_dir: Path, skill: str, x, n: int) -> dict:
    """Success of x on ``n`` starts of a seed the search never saw, beside x = 0 (the
    direct switch)."""
    from dataclasses import replace

    held = problem_cls(
        skills_dir, skill, replace(problem_cfg, starts=n, seed=problem_cfg.seed + 1000)
    )
    c0, s0 = held.evaluate(np.zeros(held.dim))
    c, s = held.evaluate(x)
    return {
        "validation_starts": int(len(s)),
        "validation_seed": problem_cfg.seed + 1000,
        "success": float(s.mean()),
        "cost": float(c.mean()),
        "success_direct_switch": float(s0.mean()),
        "cost_direct_switch": float(c0.mean()),
    }


# ---- command line ------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("skill", help="clearing skill name (jump, vault, drop-roll) or folder")
    p.add_argument(
        "--phase",
        choices=("in", "out"),
        default="in",
        help="in: transIn (θ_in, u_in, the last run step's offsets); out: transOut (default in)",
    )
    p.add_argument("--generations", type=int, help="CMA generations (default: the recipe's)")
    p.add_argument("--fresh", action="store_true", help="ignore a checkpoint and start over")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from terrain_runner import parallel

    parallel.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from terrain_runner.errors import InputError
    from terrain_runner.tracking import artifact
    from terrain_runner.tracking.recipe import load_recipe

    folder = artifact.skill_folder(args.skill)
    if not (folder / "skill.json").is_file():
        raise InputError(folder, "no skill folder here (expected skill.json)")
    recipe = load_recipe(folder / "recipe.yaml")
    if recipe.skill not in ("jump", "vault", "drop-roll"):
        raise InputError(
            folder, f"compose learns a clearing skill's transitions, not {recipe.skill!r}"
        )
    from terrain_runner.compose.transition import Transition, TransOut

    section = dict(recipe.compose or {})
    phase = args.phase
    problem_cls = Transition if phase == "in" else TransOut
    try:
        cfg = SearchConfig.for_phase(phase, section.get(phase))
    except TypeError as e:
        raise InputError(folder / "recipe.yaml", f"compose: {phase}: {e}") from None
    gens = args.generations or cfg.generations
    t0 = time.process_time()
    problem = problem_cls(folder.parent, folder.name, cfg.problem)
    from terrain_runner.parallel import Engine

    source = {"phase": phase, "skills_dir": str(folder.parent.resolve()), "skill": folder.name}
    learner = TransitionLearner(
        problem, cfg, folder, FILES[phase][0], engine=Engine.from_args(args), source=source
    )
    if not args.fresh and learner.load_checkpoint():
        print(f"resumed at generation {learner.generation}", file=sys.stderr)
    bar = tqdm(total=gens, initial=min(learner.generation, gens),
               desc=f"compose {folder.name} ({phase})", file=sys.stderr,
               disable=args.quiet)  # fmt: skip
    while learner.generation < gens:
        rec = learner.step()
        bar.set_postfix(best=f"{rec['best_f']:.2f}", success=f"{rec['best_success']:.2f}")
        bar.update(1)
    bar.close()
    x = learner.best_x if learner.best_x is not None else np.zeros(problem.dim)
    metrics = validate(
        problem_cls, cfg.problem, folder.parent, folder.name, x, cfg.validation_starts
    )
    if metrics["success"] <= metrics["success_direct_switch"]:
        # the search did not beat the direct switch on unseen starts: keep the switch
        metrics["kept"] = (
            "direct switch (x = 0): the search's best did not beat it on unseen starts"
        )
        metrics["search_best_success"] = metrics["success"]
        x = np.zeros(problem.dim)
        metrics["success"] = metrics["success_direct_switch"]
        metrics["cost"] = metrics["cost_direct_switch"]
    else:
        metrics["kept"] = "the search's best"
    save_transition(folder, problem, x, phase)
    d = problem.decode(x)
    record = {
        "config": cfg.to_dict(),
        "height_m": problem.h,
        "parameters": {k: v for k, v in d.items() if not k.startswith("dz")},
        "x": [float(v) for v in x],
        "x_names": list(problem.names),
        "generations": learner.generation,
        "history": learner.history,
        "metrics": metrics,
        "compute": {"core_seconds": learner.core_seconds + (time.process_time() - t0)},
        "provenance": {
            "terrain_runner": __version__,
            "mujoco": mujoco.__version__,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": f"terrain-runner compose {folder.name} --phase {phase}",
        },
    }
    if phase == "in":
        record.update(u_h=problem.u_h, v_h=problem.v_h)
    doc = artifact.read_skill_json(folder)
    stage = dict(doc["stages"].get("compose", {}))
    stage["transIn" if phase == "in" else "transOut"] = record
    stage["compute"] = {
        "core_seconds": sum(
            stage[k]["compute"]["core_seconds"] for k in ("transIn", "transOut") if k in stage
        )
    }
    artifact.write_stage(folder, "compose", stage)
    print(
        f"{folder.name} {'transIn' if phase == 'in' else 'transOut'} at {problem.h:g} m: "
        f"{ {k: round(v, 3) for k, v in record['parameters'].items()} }; success "
        f"{metrics['success']:.2f} on {metrics['validation_starts']} unseen starts "
        f"(direct switch {metrics['success_direct_switch']:.2f})",
        file=sys.stderr,
    )
    return 0
