"""``evaluate run --stage parameterize``: the run family on the (ϕ, v) grid (§4.1).

The grid is the box every 0.5 m/s × 2° (49 points; ``--fine``: 0.25 m/s × 1°,
169 points). At each point the controller is the family's interpolant (Eq. 7
over the mirrored centres) under the run's foresight, run from ``trials`` noisy
starts (the feedback harness's noise) for ``cycles`` cycles; the same starts
serve every point. A point counts when at least ``POINT_SUCCESS`` of its runs
stay up. Its speed and turn errors are those of the mean over the runs that
stay up (measured after the first cycle); ``speed_error_mps`` and
``turn_error_deg`` are their 95th percentiles over the points that count.

Beside each point the law alone (foresight off) runs from the same starts:
the figures the controller's foresight is measured against.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError

POINT_SUCCESS = 0.9
CYCLES = 10


def run_grid_point(family, folder: str, theta: list, trials: int, cycles: int, seed: int) -> dict:
    """One (ϕ, v) of the run ``family``'s grid (of the skill in ``folder``): the
    interpolated member (Eq. 7) from ``trials`` noisy starts of ``seed``, under its
    foresight and by the law alone. A task of :func:`run_grid_metrics` runs it on a
    worker (:func:`terrain_runner.workers.run_grid_point`)."""
    from terrain_runner.feedback.foresight import ForesightConfig
    from terrain_runner.parameterize.model import family_model, plane_rbf

    cfg = family.cfg
    thetas, Z, _ = family_model(Path(folder), family.dim)
    predict = plane_rbf(thetas, Z, (cfg.grid[1], cfg.grid[0]))
    starts = family.noisy_starts(trials, np.random.default_rng([seed, 7]))
    theta = tuple(theta)
    z = family.clip(predict(np.array(theta))[0], theta)
    st, m = family.run(theta, z, starts, cycles)
    ok = m["survived"]
    _, law = family.run(theta, z, starts, cycles, foresight=ForesightConfig(enabled=False))
    rate = float(ok.mean())
    sp = float(np.nanmean(m["speed"][ok])) if ok.any() else None
    tu = float(np.nanmean(m["turn"][ok])) if ok.any() else None
    return {
        "phi_deg": theta[0],
        "v_mps": theta[1],
        "success": rate,
        "ok": rate >= POINT_SUCCESS,
        "speed_mps": sp,
        "turn_deg_per_step": tu,
        "speed_error_mps": None if sp is None else abs(sp - theta[1]),
        "turn_error_deg": None if tu is None else abs(tu - theta[0]),
        "alpha": float(z[-2]),
        "beta": float(z[-1]),
        "gamma": family.gamma(z),
        "step_frequency": m["step_frequency"],
        "centre": bool(np.isclose(thetas, theta, atol=1e-6).all(axis=1).any()),
        "physics_per_step": st.physics_per_step,
        "law_alone_success": float(law["survived"].mean()),
        "law_alone_median_cycles": float(np.median(law["cycles_run"])),
    }


def run_grid_metrics(
    folder, *, trials: int = 20, cycles: int = CYCLES, seed: int = 0, fine: bool = False,
    progress=None, engine=None,
) -> dict:  # fmt: skip
    """The run family on its (ϕ, v) lattice; each point a task on ``engine``
    (:mod:`terrain_runner.parallel`)."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.parameterize.model import family_model
    from terrain_runner.parameterize.train import load_family

    engine = engine or SERIAL
    folder = Path(folder).resolve()
    family = load_family(folder, nthread=None)
    cfg = family.cfg
    thetas, _Z, _ = family_model(folder, family.dim)
    t_cpu, t_wall = time.process_time(), time.perf_counter()
    lattice = cfg.lattice(fine=fine)
    tasks = [
        {"folder": str(folder), "theta": [float(t) for t in theta], "trials": trials,
         "cycles": cycles, "seed": seed}
        for theta in lattice
    ]  # fmt: skip
    res = map_tasks(
        "terrain_runner.workers:run_grid_point", tasks, engine=engine,
        desc="run family grid", progress=progress is not None,
        label=lambda i, t: f"{i} (ϕ = {t['theta'][0]:g}°, v = {t['theta'][1]:g} m/s)",
    )  # fmt: skip
    pts = res.results
    worker_cpu = res.core_seconds if res.engine["engine"] != "in-process" else 0.0
    good = [p for p in pts if p["ok"]]

    def p95(key):
        vals = [p[key] for p in good if p[key] is not None]
        return float(np.percentile(vals, 95)) if vals else None

    covered = None
    if good:
        covered = {
            "turn_deg": [min(p["phi_deg"] for p in good), max(p["phi_deg"] for p in good)],
            "speed_mps": [min(p["v_mps"] for p in good), max(p["v_mps"] for p in good)],
        }
    return {
        "skill": family.skill,
        "stage": "parameterize",
        "parameter": "turning per step phi (deg) x speed v (m/s)",
        "box": {"turn_deg": list(cfg.turn), "speed_mps": list(cfg.speed)},
        "grid_spacing": {
            "turn_deg": cfg.grid[1] / (2 if fine else 1),
            "speed_mps": cfg.grid[0] / (2 if fine else 1),
        },  # fmt: skip
        "points": len(pts),
        "trials": trials,
        "cycles": cycles,
        "seed": seed,
        "point_success": POINT_SUCCESS,
        "grid_success_rate": float(np.mean([p["ok"] for p in pts])),
        "grid_mean_trial_success": float(np.mean([p["success"] for p in pts])),
        "law_alone_grid_success_rate": float(
            np.mean([p["law_alone_success"] >= POINT_SUCCESS for p in pts])
        ),
        "law_alone_median_cycles": float(np.median([p["law_alone_median_cycles"] for p in pts])),
        "speed_error_mps": p95("speed_error_mps"),
        "turn_error_deg": p95("turn_error_deg"),
        "range": covered,
        "foresight": family.foresight.to_dict(),
        "grid": pts,
        "centres": [list(map(float, t)) for t in thetas],
        "core_seconds_eval": time.process_time() - t_cpu + worker_cpu,
        "wall_seconds_eval": time.perf_counter() - t_wall,
        "parallel": res.engine,
    }


def plot_grid(path, metrics: dict) -> None:
    """Success over the (ϕ, v) grid, the points that count ringed, the centres marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = metrics["grid"]
    x = np.array([p["phi_deg"] for p in pts])
    y = np.array([p["v_mps"] for p in pts])
    s = np.array([p["success"] for p in pts])
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    sc = ax.scatter(x, y, c=100 * s, cmap="RdYlGn", vmin=0, vmax=100, s=160, marker="s")
    ok = np.array([p["ok"] for p in pts])
    ax.scatter(x[~ok], y[~ok], marker="x", color="k", s=40, label="below 90 %")
    c = np.array(metrics["centres"])
    ax.scatter(c[:, 0], c[:, 1], marker="o", facecolor="none", edgecolor="k", s=60,
               label="RBF centre")  # fmt: skip
    fig.colorbar(sc, ax=ax, label=f"runs that stay up {metrics['cycles']} cycles (%)")
    ax.set_xlabel("turning ϕ per step (°)")
    ax.set_ylabel("speed v (m/s)")
    ax.set_title(
        f"run family: {metrics['grid_success_rate']:.0%} of {metrics['points']} points "
        f"({metrics['trials']} noisy starts each)"
    )
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_parameterize_run(args, folder) -> int:
    from terrain_runner.parallel import Engine
    from terrain_runner.tracking import artifact
    from terrain_runner.tracking.evaluate import _write_json

    trials = 20 if args.trials == 200 else args.trials  # 200 is the feedback harness's default
    if trials < 1:
        raise InputError("--trials", "needs at least 1 trial a point")
    metrics = run_grid_metrics(
        folder, trials=trials, seed=args.seed, fine=getattr(args, "fine", False),
        progress=None if args.quiet else print, engine=Engine.from_args(args),
    )  # fmt: skip
    doc = artifact.read_skill_json(folder)
    entry = doc["stages"].get("parameterize", {})
    metrics["core_seconds"] = entry.get("compute", {}).get("core_seconds")
    metrics["continuation"] = entry.get("continuation")
    plots = [args.plot or (str(Path(args.json).with_suffix(".png")) if args.json else None)]
    if args.record:
        artifact.write_stage(folder, "parameterize", {**entry, "metrics": metrics})
        plots.append(folder / "grid.png")
    for p in [p for p in plots if p]:
        plot_grid(p, metrics)
    e = metrics
    print(
        f"run: {e['grid_success_rate']:.0%} of {e['points']} grid points hold "
        f"(>= {e['point_success']:.0%} of {trials} noisy starts for {e['cycles']} cycles; law "
        f"alone {e['law_alone_grid_success_rate']:.0%}, median {e['law_alone_median_cycles']:.1f} "
        f"cycles); speed error p95 {e['speed_error_mps']} m/s, turn error p95 "
        f"{e['turn_error_deg']} °; covered {e['range']}; {e['core_seconds_eval']:.0f} core-s, "
        f"{e['wall_seconds_eval']:.0f} s wall"
    )
    return _write_json(args.json, metrics)
