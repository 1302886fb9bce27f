"""``terrain-runner parameterize run``: the run family over (ϕ, v) (§4.1) and its outputs.

The walk (:func:`~terrain_runner.parameterize.continuation.continue_plane`) is
checkpointed after every sample in ``parameterize_<method>.json``; a rerun
resumes it. When it ends, the predictor-corrector walk's solved centres and
their mirror images are the family (``family.npz``: θ = (ϕ°, v), z, and the
rate each was confirmed at), and the skill folder gets its coverage map
(``coverage.png``, paper Figs. 3 and 6) and the step-length model l(v) = a·v + b
(§6) fitted from the centres' simulated steps, with its R², in ``skill.json``.
``--method naive`` only records what naive continuation cost, for the comparison.
"""

from __future__ import annotations

import datetime
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from terrain_runner import __version__
from terrain_runner.parameterize.model import FAMILY_FILE
from terrain_runner.tracking import artifact

COVERAGE_PLOT = "coverage.png"


def run_plane(args, folder: Path, family) -> int:
    from terrain_runner.parameterize.continuation import (
        checkpoint_path,
        continue_plane,
        mirrored_centres,
        prepare_checkpoint,
    )

    if getattr(args, "member_laws", False):
        return learn_laws(args, folder, family)
    family.member_laws = None  # the walk searches z around the stride bases' own laws
    axis = getattr(args, "axis", None)
    ckpt = prepare_checkpoint(
        checkpoint_path(folder, args.method, axis), fresh=args.fresh, quiet=args.quiet
    )
    t_wall = time.perf_counter()
    say = None if args.quiet else (lambda m: print(m, flush=True))
    lattice = None
    if axis == "speed":
        lattice = [p for p in family.cfg.lattice() if abs(p[0]) < 1e-9]
    walk = continue_plane(
        family, args.method, ckpt, lattice=lattice, progress=say, finish=args.finish
    )
    totals = walk.totals()
    doc = artifact.read_skill_json(folder)
    entry = dict(doc["stages"].get("parameterize") or {})
    walks = dict(entry.get("continuation") or {})
    walks[args.method + (f" ({axis} axis)" if axis else "")] = {**totals, "checkpoint": ckpt.name}
    entry["continuation"] = walks
    solved = walk.solved
    if args.method == "predictor-corrector" and solved and not axis:
        th, Z = mirrored_centres(family, solved)
        rate = {tuple(np.round(s.theta, 6)): s.validation for s in solved}
        val = np.array([rate[(round(abs(t[0]), 6), round(t[1], 6))] for t in th])
        np.savez_compressed(folder / FAMILY_FILE, theta=th, z=Z, validation=val)
        steps = step_length_model(family, solved)
        entry.update(
            {
                "complete": True,
                "parameter": "turning per step phi (deg) x speed v (m/s)",
                "config": family.cfg.to_dict(),
                "z_names": family.names,
                "step_length": steps,
                "provenance": {
                    "terrain_runner": __version__,
                    "mujoco": mujoco.__version__,
                    "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                    "command": "terrain-runner parameterize run",
                    "theta0": list(family.theta0),
                    "c_v_mps": family.c_v,
                    "c_f_steps_per_s": family.c_f,
                },
                "stride_bases": family.stride_bases_record(),
                "centres": [
                    {
                        "phi_deg": s.theta[0],
                        "v_mps": s.theta[1],
                        "validation": s.validation,
                        "predicted": s.predicted,
                        "optimized": s.optimized,
                        "alpha": s.z[-2],
                        "beta": s.z[-1],
                        "gamma": family.gamma(np.asarray(s.z)),
                    }
                    for s in solved
                ],  # fmt: skip
                "compute": {
                    "core_seconds": totals["core_seconds"] + steps["core_seconds"],
                    "wall_seconds_this_call": time.perf_counter() - t_wall,
                    "sim_steps": totals["sim_steps"],
                    "machine": f"{platform.machine()} {os.cpu_count()} cpus",
                },
            }
        )
        plot_coverage(folder / COVERAGE_PLOT, family, walk)
        print(
            f"step length l(v) = {steps['a']:.3f} v + {steps['b']:.3f} m "
            f"(R² {steps['r2']:.3f}, {steps['n']} centres; the paper's: 0.2 v + 0.17)"
        )
    artifact.write_stage(folder, "parameterize", entry)
    print(
        f"run ({args.method}): solved {totals['solved']} of {totals['samples']} samples "
        f"(ϕ ≥ 0; mirrored for right turns), {totals['optimizations']} optimizations, "
        f"{totals['core_seconds']:.0f} core-s"
    )
    return 0 if solved else 1


def learn_laws(args, folder: Path, family) -> int:
    """``--member-laws``: a correction of the law at every centre of the walked family."""
    from terrain_runner.errors import InputError
    from terrain_runner.parallel import Engine
    from terrain_runner.parameterize.member_law import (
        MEMBER_LAWS_FILE,
        MemberLawConfig,
        learn_member_laws,
    )

    if not (folder / FAMILY_FILE).is_file():
        raise InputError(
            folder / FAMILY_FILE,
            "no family yet: walk it first (`terrain-runner parameterize SKILL`)",
        )
    cfg = family.member_law_cfg or MemberLawConfig()
    rec = learn_member_laws(folder, family, cfg, engine=Engine.from_args(args), quiet=args.quiet)
    doc = artifact.read_skill_json(folder)
    entry = dict(doc["stages"].get("parameterize") or {})
    entry["member_laws"] = {**rec, "file": MEMBER_LAWS_FILE, "mujoco": mujoco.__version__}
    compute = dict(entry.get("compute") or {})
    compute["member_laws_core_seconds"] = rec["core_seconds"]
    entry["compute"] = compute
    artifact.write_stage(folder, "parameterize", entry)
    print(
        f"run: member laws at {len(rec['centres'])} centres ({cfg.rounds} rounds of "
        f"{cfg.starts} starts × {cfg.fragments} fragments, teacher {cfg.samples} samples at "
        f"σ {cfg.sigma}), {rec['core_seconds']:.0f} core-s; wrote {folder / MEMBER_LAWS_FILE}"
    )
    return 0


def step_length_model(family, solved) -> dict:
    """l(v) = a·v + b (§6) fitted to the straight centres' simulated steps.

    Each ϕ = 0 centre runs from its own 4 fresh noisy starts for its
    validation cycles; a step's length is the distance the root travels in
    half a cycle after the first cycle, and its speed that over the step time.
    """
    t0 = time.process_time()
    v_all, l_all = [], []
    cfg = family.cfg
    for s in solved:
        if abs(s.theta[0]) > 1e-9:
            continue
        starts = family.noisy_starts(4, np.random.default_rng([cfg.seed, 5, s.order]))
        st, m = family.run(tuple(s.theta), np.array(s.z), starts, cfg.validation_cycles)
        ok = m["survived"]
        T_c = family.member(s.z[-2], family.frames(s.z[-1])).ref.duration
        v_all.extend(m["speed"][ok])
        l_all.extend(m["speed"][ok] * T_c / 2)
    v, lengths = np.array(v_all), np.array(l_all)
    a, b = np.polyfit(v, lengths, 1)  # least squares; terrain_runner.plan reads (a, b)
    resid = lengths - (a * v + b)
    r2 = 1.0 - float((resid**2).sum() / max(((lengths - lengths.mean()) ** 2).sum(), 1e-12))
    return {
        "a": float(a), "b": float(b), "r2": r2, "n": int(len(v)),
        "speed_range_mps": [float(v.min()), float(v.max())],
        "core_seconds": time.process_time() - t0,
    }  # fmt: skip


def plot_coverage(path: Path, family, walk) -> None:
    """The (ϕ, v) plane: solved centres (predicted or searched), failures, mirrored right turns."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    cfg = family.cfg
    ax.add_patch(
        plt.Rectangle(
            (cfg.turn[0], cfg.speed[0]), np.ptp(cfg.turn), np.ptp(cfg.speed),
            fill=False, ls="--", color="0.5", label="the box to cover",
        )
    )  # fmt: skip
    seen = set()

    def mark(x, y, style, label):
        ax.plot(x, y, style, ms=9, label=None if label in seen else label)
        seen.add(label)

    for s in walk.samples:
        p, v = s.theta
        for sign in (1, -1) if abs(p) > 1e-9 else (1,):
            mirrored = sign < 0
            if not s.solved:
                mark(
                    sign * p,
                    v,
                    "rs" if not mirrored else "ms",
                    "failed" if not mirrored else "failed (mirror)",
                )
            elif not s.optimized:
                mark(
                    sign * p,
                    v,
                    "b^" if not mirrored else "c^",
                    "predicted by the RBF (mirror)" if mirrored else "predicted by the RBF",
                )
            else:
                mark(sign * p, v, "go" if not mirrored else "yo",
                     "searched (mirror)" if mirrored else "searched (CMA-ES)")  # fmt: skip
    ax.plot(*family.theta0, "k*", ms=14, label="the run controller θ₀")
    ax.set_xlabel("turning ϕ per step (°)")
    ax.set_ylabel("speed v (m/s)")
    ax.set_title("run family: continuation samples (§4.1.2)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
