"""``evaluate SKILL --stage parameterize``: the family on a dense grid of its parameter.

For a clearing skill the grid is the issue's height range every 0.05 m; most
of its points are not RBF centres. At each height the controller is the
family's interpolant (Eq. 7) there, run from ``trials`` noisy starts (the
feedback harness's noise: joints σ = 0.05 rad, root velocity σ = 0.2 m/s).
A grid point succeeds when at least ``POINT_SUCCESS`` of its trials do the
skill's task (:class:`~terrain_runner.feedback.clearing.ClearingTask`).

A skill whose recipe sets ``feedback.foresight`` is measured as its controller
runs: each member's law under that foresight
(:meth:`~terrain_runner.parameterize.family.HeightFamily.run_foresight`); the
law alone runs beside it from the same starts (``success_law_only``).

Beyond the range the grid goes on, a step at a time, up and down to the
continuation's ``explore`` limits, until a point fails: how far the family
reaches.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError
from terrain_runner.parameterize.model import rbf_model
from terrain_runner.tracking import artifact
from terrain_runner.tracking.evaluate import _write_json

#: Fraction of a grid point's noisy trials that must succeed for the point to count.
POINT_SUCCESS = 0.9
GRID_STEP = 0.05


def grid(lo: float, hi: float, step: float = GRID_STEP) -> np.ndarray:
    n = int(round((hi - lo) / step))
    return np.round(lo + step * np.arange(n + 1), 6)


def height_point(family, folder: str, h: float, trials: int, seed: int) -> dict:
    """One grid height of ``family`` (of the skill in ``folder``): its interpolated member
    (Eq. 7) from ``trials`` noisy starts of ``seed``, under the recipe's foresight and by
    the law alone. A task of :func:`parameterize_metrics` runs it on a worker
    (:func:`terrain_runner.workers.height_point`)."""
    from terrain_runner.parameterize.model import family_model

    thetas, Z, _ = family_model(Path(folder), family.dim)
    predict = rbf_model(thetas, Z, family.cfg.step)
    starts = family.noisy_starts(trials, np.random.default_rng([seed, 7]))
    fcfg = family.setup.foresight_config()
    z = family.clip(predict(h)[0])
    r = family.simulate(h, z[None], starts)
    law_rate = float(r["ok"].mean())
    rate, sim, applied = law_rate, 0, 0
    if fcfg is not None:
        ok, st = family.run_foresight(h, z, starts, fcfg)
        rate, sim, applied = float(ok.mean()), int(st.sim_steps), int(st.applied_steps)
    u, v = family.uv(z)
    inside = thetas.min() - 1e-9 <= h <= thetas.max() + 1e-9
    return {
        "h": float(h), "success": rate, "success_law_only": law_rate,
        "ok": rate >= POINT_SUCCESS,
        "centre": bool(np.isclose(thetas, h, atol=1e-6).any()),
        "extrapolated": not inside, "u_h": u, "v_h": v,
        "_physics": [sim, applied],
    }  # fmt: skip


def parameterize_metrics(
    folder, *, trials: int = 100, seed: int = 0, progress=None, engine=None
) -> dict:
    """The grid (module docstring); each height a task on ``engine``
    (:mod:`terrain_runner.parallel`). Beyond the range the heights go out in waves of as
    many as there are workers, and stop at the first that fails: the same points for
    every engine."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.parameterize.model import family_model
    from terrain_runner.parameterize.train import load_family

    engine = engine or SERIAL
    folder = Path(folder).resolve()
    family = load_family(folder, nthread=None)
    thetas, _Z, _ = family_model(folder, family.dim)
    cfg = family.cfg
    fcfg = family.setup.foresight_config()
    t0 = time.process_time()
    physics = {"sim": 0, "applied": 0}
    worker_cpu = [0.0]

    def points(hs, desc):
        tasks = [{"folder": str(folder), "h": float(h), "trials": trials, "seed": seed}
                 for h in hs]  # fmt: skip
        res = map_tasks(
            "terrain_runner.workers:height_point", tasks, engine=engine,
            desc=desc, label=lambda i, t: f"{i} (h = {t['h']:g} m)",
            progress=progress is not None,
        )  # fmt: skip
        if res.engine["engine"] != "in-process":
            worker_cpu[0] += res.core_seconds
        out = []
        for p in res.results:
            sim, applied = p.pop("_physics")
            physics["sim"] += sim
            physics["applied"] += applied
            if progress:
                law = f" (law alone {p['success_law_only']:.0%})" if fcfg is not None else ""
                ext = " (extrapolated)" if p["extrapolated"] else ""
                progress(f"h = {p['h']:.2f} m: {p['success']:.0%}{law}{ext}")
            out.append(p)
        return out

    pts = points(grid(*cfg.range), f"{family.skill} grid")
    beyond = {"above": [], "below": []}
    wave = max(1, engine.n)
    for side, direction, limit in (("above", 1, cfg.explore[1]), ("below", -1, cfg.explore[0])):
        h = (cfg.range[1] if direction > 0 else cfg.range[0]) + direction * GRID_STEP
        hs = []
        while (direction > 0 and h <= limit + 1e-9) or (direction < 0 and h >= limit - 1e-9):
            hs.append(round(h, 6))
            h += direction * GRID_STEP
        for k in range(0, len(hs), wave):
            got = points(hs[k : k + wave], f"{family.skill} {side}")
            failed = next((i for i, p in enumerate(got) if not p["ok"]), None)
            beyond[side].extend(got if failed is None else got[: failed + 1])
            if failed is not None:
                break
    ok = [p["ok"] for p in pts]
    everything = sorted(pts + beyond["above"] + beyond["below"], key=lambda p: p["h"])
    up = [p for p in everything if p["h"] >= family.h0 - 1e-9]
    down = [p for p in everything if p["h"] <= family.h0 + 1e-9][::-1]
    # how far the family reaches: from its own height, the first grid point
    # that fails going up, and going down (None: none within the explore limits)
    first_fail_above = next((p["h"] for p in up if not p["ok"]), None)
    first_fail_below = next((p["h"] for p in down if not p["ok"]), None)
    reach_hi = max(
        [p["h"] for p in up if first_fail_above is None or p["h"] < first_fail_above],
        default=None,
    )
    reach_lo = min(
        [p["h"] for p in down if first_fail_below is None or p["h"] > first_fail_below],
        default=None,
    )
    return {
        "skill": family.skill,
        "stage": "parameterize",
        "parameter": "obstacle height h (m)",
        "range": list(cfg.range),
        "grid_step": GRID_STEP,
        "trials": trials,
        "seed": seed,
        "point_success": POINT_SUCCESS,
        "grid_success_rate": float(np.mean(ok)),
        "grid_mean_trial_success": float(np.mean([p["success"] for p in pts])),
        "controller": {
            "law": family.setup.method,
            "foresight": None if fcfg is None else fcfg.to_dict(),
        },
        "grid_success_rate_law_only": float(
            np.mean([p["success_law_only"] >= POINT_SUCCESS for p in pts])
        ),
        "physics_per_step": (physics["sim"] / physics["applied"] if physics["applied"] else 1.0),
        "grid": pts,
        "beyond": beyond,
        "solved_centres": [float(t) for t in thetas],
        "reach": {
            "lowest_ok_from_h0": reach_lo,
            "highest_ok_from_h0": reach_hi,
            "first_fail_above": first_fail_above,
            "first_fail_below": first_fail_below,
        },
        "core_seconds_eval": time.process_time() - t0,
    }


def plot_coverage(path, metrics: dict, walk_samples: list[dict]) -> None:
    """The coverage map (cf. the paper's Fig. 3): samples and the grid's success over h."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    pts = sorted(
        metrics["grid"] + metrics["beyond"]["above"] + metrics["beyond"]["below"],
        key=lambda p: p["h"],
    )
    h = [p["h"] for p in pts]
    under = metrics.get("controller", {}).get("foresight") is not None
    ax.plot(
        h,
        [100 * p["success"] for p in pts],
        "-",
        color="0.4",
        zorder=1,
        label="law + foresight" if under else "law",
    )
    if under and all("success_law_only" in p for p in pts):
        ax.plot(
            h,
            [100 * p["success_law_only"] for p in pts],
            ":",
            color="0.55",
            zorder=1,
            label="law alone",
        )
    for p in pts:
        ax.scatter(
            p["h"],
            100 * p["success"],
            marker="o" if p["ok"] else "x",
            color="tab:green" if p["ok"] else "tab:red",
            s=30,
            zorder=3,
        )
    ax.axhline(100 * metrics["point_success"], color="tab:red", lw=0.8, ls="--")
    ax.axvspan(*metrics["range"], color="0.93", zorder=0, label="required range")
    y = 3.0
    kinds = {
        "searched": dict(marker="^", color="tab:blue"),
        "extrapolated-OK": dict(marker="D", color="tab:cyan"),
        "failed": dict(marker="X", color="tab:red"),
    }
    seen = set()
    for s in walk_samples:
        kind = (
            "failed" if not s["solved"] else ("searched" if s["optimized"] else "extrapolated-OK")
        )
        ax.scatter(
            s["theta"],
            y,
            s=60,
            zorder=4,
            label=f"sample: {kind}" if kind not in seen else None,
            **kinds[kind],
        )
        seen.add(kind)
    ax.scatter(
        [], [], marker="o", color="tab:green", label=f"grid point ≥ {metrics['point_success']:.0%}"
    )
    ax.scatter([], [], marker="x", color="tab:red", label="grid point below")
    ax.set_xlabel("obstacle height h (m)")
    ax.set_ylabel("success from noisy starts (%)")
    ax.set_ylim(-2, 104)
    ax.set_title(
        f"{metrics['skill']}: {metrics['grid_success_rate']:.0%} of the grid over "
        f"{metrics['range'][0]}-{metrics['range'][1]} m succeeds ({metrics['trials']} trials a point)"
    )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_parameterize(args: argparse.Namespace) -> int:
    from terrain_runner.parameterize.train import checkpoint_path

    folder = artifact.skill_folder(args.skill)
    from terrain_runner.skills import is_cyclic
    from terrain_runner.tracking.recipe import load_recipe

    if is_cyclic(load_recipe(folder / "recipe.yaml").skill):
        from terrain_runner.parameterize.run_evaluate import run_parameterize_run

        return run_parameterize_run(args, folder)
    trials = 100 if args.trials == 200 else args.trials  # 200 is the feedback harness's default
    if trials < 20:
        raise InputError("--trials", "the parameterize grid needs at least 20 trials a point")
    from terrain_runner.parallel import Engine

    metrics = parameterize_metrics(
        folder, trials=trials, seed=args.seed, progress=None if args.quiet else print,
        engine=Engine.from_args(args),
    )  # fmt: skip
    doc = artifact.read_skill_json(folder)
    entry = doc["stages"].get("parameterize", {})
    metrics["core_seconds"] = entry.get("compute", {}).get("core_seconds")
    metrics["continuation"] = entry.get("continuation")
    ckpt = checkpoint_path(folder, "predictor-corrector")
    samples = json.loads(ckpt.read_text())["walk"]["samples"] if ckpt.is_file() else []
    plots = [args.plot or (str(Path(args.json).with_suffix(".png")) if args.json else None)]
    if args.record:
        artifact.write_stage(folder, "parameterize", {**entry, "metrics": metrics})
        plots.append(folder / "coverage.png")
    plots = [p for p in plots if p]
    for p in plots:
        plot_coverage(p, metrics, samples)
    r = metrics["reach"]
    print(
        f"{metrics['skill']}: {metrics['grid_success_rate']:.0%} of the grid over "
        f"{metrics['range'][0]}-{metrics['range'][1]} m succeeds (a point: >= "
        f"{metrics['point_success']:.0%} of {trials} noisy trials); mean trial success "
        f"{metrics['grid_mean_trial_success']:.0%}; from its own height it works "
        f"{r['lowest_ok_from_h0']}-{r['highest_ok_from_h0']} m, first failing height above "
        f"{r['first_fail_above']}, below {r['first_fail_below']} (None: none up to the "
        "explore limits)"
        + (
            f"; wrote {', '.join(map(str, plots))}"
            if plots
            else "; no plot (give --plot or --json)"
        )
    )
    if args.record:
        print(f"recorded in {folder / artifact.SKILL_FILE}")
    return _write_json(args.json, metrics)
