"""Continuation over a skill parameter θ: the predictor-corrector of §4.1.2, and naive continuation.

Both walk outward from the skill's own θ_0 (where z = its learned controller)
in steps of ``cfg.step``, first one way then the other, alternating, and stop
a direction at its first failure or at ``cfg.explore``:

- **predictor-corrector** (the paper's): fit an RBF, f(θ) = p(θ) + Σ λ_i ‖θ − θ_i‖
  (Eq. 7; ``RBFInterpolator(kernel="linear", degree=1)``), to the solved
  samples, extrapolate it to the next θ, and simulate the prediction. If it
  succeeds (validation ≥ ``cfg.target``) the sample is solved with no
  optimization; if not, CMA-ES starts from the prediction (the corrector);
- **naive**: CMA-ES at every new θ, started from the nearest solved sample.

A search validates the CMA mean every ``check_every`` generations on fixed
noisy starts and stops at ``cfg.target``; the sample is solved if its best
validated z reached ``cfg.accept``. After a failed sample the step is halved
and the walk tries again nearer (at most ``MAX_HALVINGS`` times in a row, then
that direction ends); after a solved one it grows back.

With ``validate_under_controller`` a sample's validation runs the member as
the skill runs it, its law under the recipe's foresight; the search still
scores candidates by the law alone (cheap). A walk judged by the law alone may
go on that way (``--extend``): how samples are judged is not part of the
settings its checkpoint must match.

The walk is resumable: after every sample the samples so far are written to a
JSON checkpoint (plain numbers), and a rerun goes on from there.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import cma
import numpy as np

from terrain_runner.parameterize.model import plane_rbf, rbf_model

METHODS = ("predictor-corrector", "naive")
#: Times the step may be halved in a row after failures before a direction ends.
MAX_HALVINGS = 2


@dataclass
class Sample:
    """One continuation sample: θ, its controller z and how it was found."""

    theta: float
    z: list[float]
    solved: bool
    validation: float  # success rate on the validation starts
    predicted: float | None  # the prediction's validation (predictor-corrector), before any search
    optimized: bool  # a CMA search ran
    generations: int
    core_seconds: float
    sim_steps: int
    order: int = 0
    confirmed: float | None = None  # success on the refine pass's fresh starts

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class Walk:
    """The state of a continuation walk (what the checkpoint holds)."""

    method: str
    samples: list[Sample] = field(default_factory=list)
    finished_dirs: list[int] = field(default_factory=list)  # +1 / -1 once stopped
    steps: dict[str, float] = field(default_factory=dict)  # current step per direction
    #: samples whose member a family change altered (a new stride base,
    #: :func:`migrated_walk`): no longer walked from or around, still paid for
    retired: list[Sample] = field(default_factory=list)

    @property
    def solved(self) -> list[Sample]:
        return sorted((s for s in self.samples if s.solved), key=lambda s: s.theta)

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "samples": [s.to_dict() for s in self.samples],
            "finished_dirs": list(self.finished_dirs),
            "steps": dict(self.steps),
            **({"retired": [s.to_dict() for s in self.retired]} if self.retired else {}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Walk:
        return cls(
            d["method"],
            [Sample(**s) for s in d["samples"]],
            list(d["finished_dirs"]),
            dict(d.get("steps") or {}),
            [Sample(**s) for s in d.get("retired") or []],
        )

    def totals(self) -> dict:
        """Counts of the walk's samples; compute includes the retired ones."""
        paid = self.samples + self.retired
        out = {
            "samples": len(self.samples),
            "solved": len(self.solved),
            "optimizations": sum(s.optimized for s in paid),
            "generations": sum(s.generations for s in paid),
            "core_seconds": sum(s.core_seconds for s in paid),
            "sim_steps": sum(s.sim_steps for s in paid),
        }
        if self.retired:
            out["retired"] = len(self.retired)
        return out


def _walk_config(cfg) -> dict:
    """The settings a checkpointed walk must share to go on. How a new sample is judged
    (``validate_under_controller``) is not among them: a walk judged by the law alone
    may go on (``--extend``) with its new samples judged under the controller."""
    d = cfg.to_dict()
    d.pop("validate_under_controller", None)
    return d


def _save(path: Path, walk: Walk, meta: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"meta": meta, "walk": walk.to_dict()}, indent=1) + "\n")
    os.replace(tmp, path)


def checkpoint_path(folder: Path, method: str, axis: str | None = None) -> Path:
    """A walk's checkpoint in the skill folder (``axis``: a walk along one axis only)."""
    tail = f"_{axis}_axis" if axis else ""
    return Path(folder) / f"parameterize_{method.replace('-', '_')}{tail}.json"


def prepare_checkpoint(path: Path, *, fresh: bool, quiet: bool) -> Path:
    """A walk's checkpoint: removed with ``fresh``, announced when it will be resumed."""
    if fresh and path.exists():
        path.unlink()
    if path.exists() and not quiet:
        print(f"resuming from {path}")
    return path


def _recorder(walk: Walk, checkpoint: Path, meta: dict, say, label):
    """``record(sample)``: append it to the walk, checkpoint, and say what it was."""

    def record(sample: Sample) -> None:
        sample.order = len(walk.samples)
        walk.samples.append(sample)
        _save(checkpoint, walk, meta)
        how = "predicted" if not sample.optimized else f"searched {sample.generations} generations"
        verdict = "solved" if sample.solved else "FAILED"
        say(
            f"{label(sample.theta)}: {verdict}, validation {sample.validation:.0%} ({how}, "
            f"{sample.core_seconds:.0f} core-s)"
        )

    return record


def load_walk(path: Path, meta: dict) -> Walk | None:
    """The checkpointed walk if it was made with the same settings, else None."""
    if not path.is_file():
        return None
    d = json.loads(path.read_text())
    saved = dict(d.get("meta") or {})
    if isinstance(saved.get("config"), dict):  # compared as _walk_config has them
        saved["config"] = {
            k: v for k, v in saved["config"].items() if k != "validate_under_controller"
        }
    if saved != meta:
        return None
    return Walk.from_dict(d["walk"])


def migrated_walk(path: Path, meta: dict, family, say=None) -> Walk | None:
    """The checkpointed plane walk carried over a family change that keeps some of its
    samples' members, else None (then the walk starts afresh).

    The one change handled: stride bases added to the run family
    (``parameterize.strides``). A member at a γ where the same two bases still lie
    around it is the same member (``family.kept_stride_ranges``). A solved sample keeps
    its place where its own γ lies in a kept interval, a failed one where the family's
    prior at its point does (``family.guess``): the new bases do not reach it. Every
    other sample is retired (:attr:`Walk.retired`), its point walked again, and its
    compute stays in the totals.
    """
    if not path.is_file() or not hasattr(family, "kept_stride_ranges"):
        return None
    d = json.loads(path.read_text())
    saved = dict(d.get("meta") or {})
    old = dict(saved.pop("config", None) or {})
    new = dict(meta.get("config") or {})
    old_strides, new_strides = old.pop("strides", []), new.pop("strides", [])
    rest = {k: v for k, v in meta.items() if k != "config"}
    if saved != rest or old != new or old_strides == new_strides:
        return None
    kept = family.kept_stride_ranges(old_strides)
    if kept is None:
        return None
    walk = Walk.from_dict(d["walk"])

    def stays(s: Sample) -> bool:
        g = family.gamma(np.asarray(s.z) if s.solved else family.guess(s.theta))
        return any(lo - 1e-9 <= g <= hi + 1e-9 for lo, hi in kept)

    out = [s for s in walk.samples if not stays(s)]
    walk.retired += out
    walk.samples = [s for s in walk.samples if stays(s)]
    if say:
        span = ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in kept) or "none"
        say(
            f"stride bases {old_strides} -> {new_strides}: members unchanged at γ in {span}; "
            f"{len(walk.samples)} samples kept, {len(out)} retired (their points walked again)"
        )
    return walk


class Searcher:
    """CMA-ES on z at one θ (ask/tell), scored by the family's Eq. 10 cost."""

    def __init__(self, family, theta: float, z0: np.ndarray, rng: np.random.Generator, seed: int):
        cfg = family.cfg
        self.free = family.free(theta)
        lo, hi = (b[self.free] for b in family.bounds())
        self.family, self.theta, self.rng = family, theta, rng
        self.z0 = np.array(z0, float)
        x0 = np.clip(self.z0[self.free], lo + 1e-9, hi - 1e-9)
        opts = {
            "seed": int(seed),
            "popsize": cfg.popsize,
            "CMA_stds": family.steps()[self.free],
            "bounds": [list(lo), list(hi)],
            "verb_log": 0,
            "verbose": -9,
            "verb_disp": 0,
            "tolx": 1e-6,
        }
        self.es = cma.CMAEvolutionStrategy(list(x0), 1.0, opts)
        self.sim_steps = 0

    def _full(self, X: np.ndarray) -> np.ndarray:
        Z = np.repeat(self.z0[None], len(X), 0)
        Z[:, self.free] = X
        return Z

    def step(self) -> float:
        X = np.array(self.es.ask())
        starts = self.family.noisy_starts(self.family.cfg.trials, self.rng)
        r = self.family.simulate(self.theta, self._full(X), starts)
        self.sim_steps += r["sim_steps"]
        cost = r["cost"].mean(axis=1)
        self.es.tell(list(X), list(cost))
        return float(cost.min())

    @property
    def mean(self) -> np.ndarray:
        return self._full(np.array(self.es.mean)[None])[0]


def continue_family(
    family,
    method: str,
    checkpoint: Path,
    *,
    progress=None,
    extend: bool = False,
    finish: bool = False,
) -> Walk:
    """Walk θ outward from θ_0 by ``method`` (see the module docstring), resuming ``checkpoint``.

    ``extend``: reopen the directions that ended at failures (after wider
    bounds, say), and walk on from the solved edges. ``finish``: end every
    direction where it stands (no new samples; ``extend`` reopens them).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cfg = family.cfg
    meta = {"method": method, "config": _walk_config(cfg), "theta0": family.h0, "dim": family.dim}
    walk = load_walk(checkpoint, meta) or Walk(method)
    if extend and walk.samples and walk.samples[0].solved:
        walk.finished_dirs, walk.steps = [], {}
    if finish and walk.samples:
        walk.finished_dirs = [1, -1]
        _save(checkpoint, walk, meta)
    val_rng = np.random.default_rng([cfg.seed, 1])
    val_starts = family.noisy_starts(cfg.validation_trials, val_rng)
    fcfg = family.setup.foresight_config() if cfg.validate_under_controller else None
    if cfg.validate_under_controller and fcfg is None:
        raise ValueError("validate_under_controller needs the recipe's feedback.foresight")

    def validate(theta: float, z: np.ndarray) -> tuple[float, int]:
        if fcfg is not None:  # the sample as the skill runs it: its law under foresight
            ok, st = family.run_foresight(theta, z, val_starts, fcfg)
            return float(ok.mean()), st.sim_steps
        r = family.simulate(theta, z[None], val_starts)
        return float(r["ok"].mean()), r["sim_steps"]

    def say(msg: str) -> None:
        if progress:
            progress(msg)

    def solve(theta: float, z0: np.ndarray, try_first: bool) -> Sample:
        t0 = time.process_time()
        steps = 0
        predicted = None
        best_z, best_v = np.array(z0), -1.0
        if try_first:
            predicted, n = validate(theta, z0)
            steps += n
            best_v = predicted
            if predicted >= cfg.target:
                return Sample(
                    theta, list(map(float, z0)), True, predicted, predicted, False, 0,
                    time.process_time() - t0, steps,
                )  # fmt: skip
        index = len(walk.samples)
        rng = np.random.default_rng([cfg.seed, 2, index])
        s = Searcher(family, theta, z0, rng, seed=cfg.seed * 1000 + index + 1)
        gens = 0
        while gens < cfg.max_generations:
            s.step()
            gens += 1
            if gens % cfg.check_every == 0 or gens == cfg.max_generations:
                z = family.clip(s.mean)
                v, n = validate(theta, z)
                steps += n
                say(f"  θ={theta:.3f} gen {gens}: validation {v:.0%}")
                if v > best_v:
                    best_z, best_v = z, v
                if v >= cfg.target:
                    break
        steps += s.sim_steps
        return Sample(
            theta, list(map(float, best_z)), best_v >= cfg.accept, best_v, predicted, True, gens,
            time.process_time() - t0, steps,
        )  # fmt: skip

    record = _recorder(walk, checkpoint, meta, say, lambda th: f"θ={th:.3f}")

    theta0 = family.h0
    if not walk.samples:
        record(solve(theta0, family.zero(), try_first=True))
        if not walk.samples[0].solved:
            walk.finished_dirs = [1, -1]
            _save(checkpoint, walk, meta)
    lo, hi = cfg.explore
    while len(walk.finished_dirs) < 2:
        for d in (1, -1):
            if d in walk.finished_dirs:
                continue
            solved = walk.solved
            edge = max(s.theta for s in solved) if d > 0 else min(s.theta for s in solved)
            step = walk.steps.get(str(d), cfg.step)
            theta = round(edge + d * step, 6)
            if theta > hi + 1e-9 or theta < lo - 1e-9:
                walk.finished_dirs.append(d)
                _save(checkpoint, walk, meta)
                continue
            if method == "predictor-corrector":
                th = np.array([s.theta for s in solved])
                Z = np.array([s.z for s in solved])
                z0 = family.clip(rbf_model(th, Z, cfg.step)(theta)[0])
                sample = solve(theta, z0, try_first=True)
            else:
                near = min(solved, key=lambda s: abs(s.theta - theta))
                sample = solve(theta, np.array(near.z), try_first=False)
            # adaptive step: halve it after a failure (at most MAX_HALVINGS times
            # in a row, then the direction ends), grow it back after a success
            if sample.solved:
                walk.steps[str(d)] = min(cfg.step, 2 * step)
            elif step / 2 >= cfg.step / 2**MAX_HALVINGS - 1e-9:
                walk.steps[str(d)] = step / 2
            else:
                walk.finished_dirs.append(d)
            record(sample)
    return walk


def refine_family(family, checkpoint: Path, *, target: float = 0.95, progress=None) -> Walk:
    """Search the solved centres again until they reach ``target`` (§4.1.2's corrector, once more).

    A walk accepts a centre as soon as its validation starts reach
    ``cfg.accept``, so its validation overstates it (the search stopped on a
    lucky check). Each centre in the family's range is first confirmed on
    fresh starts; one below ``target`` is searched again from its z (up to
    ``cfg.max_generations``, stopping at ``target`` on the validation starts),
    and the new z replaces the old only if it does better on the fresh starts.
    The refined walk is saved to the same checkpoint.
    """
    cfg = family.cfg
    meta = {"method": "predictor-corrector", "config": _walk_config(cfg), "theta0": family.h0}
    meta["dim"] = family.dim
    walk = load_walk(checkpoint, meta)
    if walk is None:
        raise ValueError(f"{checkpoint}: no predictor-corrector walk with these settings")
    val = family.noisy_starts(cfg.validation_trials, np.random.default_rng([cfg.seed, 1]))
    fresh = family.noisy_starts(cfg.validation_trials, np.random.default_rng([cfg.seed, 3]))

    def rate(theta, z, starts):
        r = family.simulate(theta, np.asarray(z)[None], starts)
        return float(r["ok"].mean()), r["sim_steps"]

    lo, hi = cfg.range
    for s in walk.solved:
        if s.confirmed is not None or not lo - cfg.step <= s.theta <= hi + cfg.step:
            continue
        t0 = time.process_time()
        old, steps = rate(s.theta, s.z, fresh)
        new_z, new = s.z, old
        gens = 0
        if old < target:
            rng = np.random.default_rng([cfg.seed, 4, s.order])
            search = Searcher(
                family, s.theta, np.array(s.z), rng, seed=cfg.seed * 1000 + 500 + s.order
            )
            while gens < cfg.max_generations:
                search.step()
                gens += 1
                if gens % cfg.check_every == 0:
                    v, n = rate(s.theta, family.clip(search.mean), val)
                    steps += n
                    if v >= target:
                        break
            steps += search.sim_steps
            cand = list(map(float, family.clip(search.mean)))
            c, n = rate(s.theta, cand, fresh)
            steps += n
            if c > old:
                new_z, new = cand, c
        s.z, s.confirmed = new_z, new
        s.generations += gens
        s.core_seconds += time.process_time() - t0
        s.sim_steps += steps
        _save(checkpoint, walk, meta)
        if progress:
            progress(
                f"θ={s.theta:.3f}: fresh starts {old:.0%} -> {new:.0%}"
                + (f" ({gens} generations)" if gens else " (kept)")
            )
    return walk


# ---- two dimensions: the run over (ϕ, v) (§4.1.2) ------------------------------


def mirrored_centres(family, samples) -> tuple[np.ndarray, np.ndarray]:
    """The solved left turns and their mirror images (right turns), ϕ = 0 once."""
    from terrain_runner.parameterize.run_family import mirror_z

    th, Z = [], []
    for s in samples:
        th.append(s.theta)
        Z.append(s.z)
        if abs(s.theta[0]) > 1e-9:
            th.append([-s.theta[0], s.theta[1]])
            Z.append(list(mirror_z(np.array(s.z), family.m)))
    return np.array(th, float), np.array(Z, float)


def continue_plane(
    family,
    method: str,
    checkpoint: Path,
    *,
    lattice: list[tuple[float, float]] | None = None,
    progress=None,
    finish: bool = False,
) -> Walk:
    """Walk the (ϕ ≥ 0, v) lattice outward from θ_0 (§4.1.2), resuming ``checkpoint``.

    The walk goes to the untried lattice point next to a solved one (at most
    one lattice step away) that is nearest θ_0, in lattice units (the paper's
    Fig. 3d: outward in the plane). There:

    - **predictor-corrector**: the RBF of every solved sample and its mirror
      image (:func:`plane_rbf`) predicts z; the prediction is simulated on
      fresh noisy starts, and solves the point if it reaches ``cfg.target``.
      Otherwise CMA-ES starts from it;
    - **naive**: CMA-ES from the nearest solved sample's z.

    A searched z is confirmed on another set of fresh starts, and that rate
    decides (``cfg.accept``): the search's own checks pick the best of
    several, which overstates it. Right turns are the mirror images (ϕ < 0 is
    never walked). A point that fails is not walked from; the step to it is
    halved once (the midpoint towards its nearest solved sample), and if the
    midpoint is solved the point is tried once more, predicted from there.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cfg = family.cfg
    theta0 = list(family.theta0)
    scale = np.array([cfg.grid[1], cfg.grid[0]])  # (ϕ, v)
    points = [p for p in (lattice or cfg.lattice()) if p[0] >= -1e-9]
    meta = {
        "method": method,
        "config": cfg.to_dict(),
        "theta0": theta0,
        "dim": family.dim,
        "lattice": [list(p) for p in points],
    }

    def say(msg: str) -> None:
        if progress:
            progress(msg)

    walk = load_walk(checkpoint, meta) or migrated_walk(checkpoint, meta, family, say)
    walk = walk or Walk(method)
    if finish and walk.samples:  # end the walk where it stands
        return walk

    def fresh(index: int, kind: int) -> np.ndarray:
        return family.noisy_starts(
            cfg.validation_trials, np.random.default_rng([cfg.seed, kind, index])
        )

    def solve(theta, z0: np.ndarray, try_first: bool) -> Sample:
        t0 = time.process_time()
        index = len(walk.samples)
        steps = 0
        predicted = None
        z0 = family.clip(z0, theta)
        start = getattr(family, "search_start", None)  # a family's own prior on where to search
        z_s = z0 if start is None else family.clip(start(theta, z0), theta)
        if try_first:
            # the prediction, then the family's prior where it has another: the first that
            # holds is the sample, without a search
            for z_try in [z0] + ([z_s] if not np.array_equal(z_s, z0) else []):
                rate, n = family.validate(theta, z_try, fresh(index, 1))
                steps += n
                predicted = rate if predicted is None else max(predicted, rate)
                if rate >= cfg.target:
                    return Sample(
                        list(theta), list(map(float, z_try)), True, rate, rate, False, 0,
                        time.process_time() - t0, steps,
                    )  # fmt: skip
        rng = np.random.default_rng([cfg.seed, 2, index])
        s = Searcher(family, theta, z_s, rng, seed=cfg.seed * 1000 + index + 1)
        check = fresh(index, 3)
        best_z, best_v = z0, -1.0 if predicted is None else predicted
        gens = 0
        while gens < cfg.max_generations:
            s.step()
            gens += 1
            if gens % cfg.check_every == 0 or gens == cfg.max_generations:
                z = family.clip(s.mean, theta)
                v, n = family.validate(theta, z, check)
                steps += n
                say(f"  θ=({theta[0]:g}°, {theta[1]:g} m/s) gen {gens}: check {v:.0%}")
                if v > best_v:
                    best_z, best_v = z, v
                if v >= cfg.target:
                    break
        steps += s.sim_steps
        confirmed, n = family.validate(theta, best_z, fresh(index, 4))
        steps += n
        return Sample(
            list(theta), list(map(float, best_z)), confirmed >= cfg.accept, confirmed, predicted,
            True, gens, time.process_time() - t0, steps, confirmed=confirmed,
        )  # fmt: skip

    record = _recorder(walk, checkpoint, meta, say, lambda th: f"θ=({th[0]:g}°, {th[1]:g} m/s)")

    if not walk.samples:
        record(solve(theta0, family.zero(), try_first=True))
    unit = 1.0 + 1e-6

    def dist(a, b) -> float:
        return float(np.linalg.norm((np.asarray(a) - np.asarray(b)) / scale))

    def key(p) -> tuple:
        return tuple(np.round(np.asarray(p, float), 6))

    while True:
        solved = walk.solved
        if not solved:
            break
        tries: dict = {}
        for smp in walk.samples:
            tries.setdefault(key(smp.theta), []).append(smp.solved)
        cands = []
        for p in points:
            k = key(p)
            if k not in tries:
                cands.append(p)
                continue
            if tries[k] != [False]:
                continue
            # a lattice point that failed once: halve the step to it (§4.1.2's
            # continuation in smaller increments), then try it once more from there
            if any(dist(p, s.theta) <= 0.5 + 1e-6 for s in solved):
                cands.append(tuple(p))  # a solved sample half a step away: once more
                continue
            near = min(solved, key=lambda s: dist(p, s.theta))
            mid = tuple(float(x) for x in np.round((np.asarray(p) + near.theta) / 2, 6))
            if key(mid) not in tries:
                cands.append(mid)
        frontier = [p for p in cands if any(dist(p, s.theta) <= unit for s in solved)]
        if not frontier:
            break
        # nearest θ_0 first (in lattice units), the straighter and slower on ties
        theta = min(frontier, key=lambda p: (round(dist(p, theta0), 6), abs(p[0]), p[1]))
        theta = (float(theta[0]), float(theta[1]))
        if method == "predictor-corrector":
            th, Z = mirrored_centres(family, solved)
            z0 = plane_rbf(th, Z, scale)(np.array(theta))[0]
            sample = solve(theta, z0, try_first=True)
        else:
            near = min(solved, key=lambda s: dist(theta, s.theta))
            sample = solve(theta, np.array(near.z), try_first=False)
        record(sample)
    return walk
