"""``terrain-runner stand``: the standing test.

The character starts in its neutral standing pose (the zero pose: legs
straight, arms down) with the root free, and holds it for ``--seconds`` under
its joint servos alone: the PD targets are that pose, nothing else acts on it.
Stance stability is the baseline every later stage needs.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.character.humanoid import HumanoidConfig, build_humanoid_model
from terrain_runner.sim.simulation import Simulation, pd_targets


def standing_test(
    *, seconds: float = 5.0, cfg: HumanoidConfig | None = None, sample_every: float = 0.5
) -> dict:
    """Simulate standing; return the root height series and the verdict."""
    cfg = cfg or HumanoidConfig()
    model = build_humanoid_model(cfg)
    sim = Simulation(model)
    q0 = model.qpos0.copy()
    sim.reset(q0)
    u = pd_targets(q0, kd_ratio=cfg.kd_ratio)
    nstep = int(round(seconds / model.opt.timestep))
    every = max(1, int(round(sample_every / model.opt.timestep)))
    times, heights, others = [0.0], [float(sim.data.qpos[2])], set()
    for k in range(1, nstep + 1):
        sim.step(u)
        others |= sim.bodies_in_contact() - set(skeleton.FOOT_BODIES)
        if k % every == 0:
            times.append(round(sim.time, 6))
            heights.append(float(sim.data.qpos[2]))
    head_z = float(sim.data.site("head_top").xpos[2])
    h = np.array(heights)
    drift = float(np.linalg.norm(sim.data.qpos[:2] - q0[:2]))
    passed = bool(np.abs(h - h[0]).max() < 0.03 and not others and head_z > 0.95 * cfg.height)
    return {
        "seconds": seconds,
        "times_s": times,
        "root_height_m": heights,
        "max_root_height_change_m": float(np.abs(h - h[0]).max()),
        "final_head_height_m": head_z,
        "horizontal_drift_m": drift,
        "non_foot_contacts": sorted(others),
        "gains": {
            k: {"kp": g.kp, "kd": g.kp * cfg.kd_ratio, "torque_limit": g.torque_limit}
            for k, g in cfg.gains.items()
        },
        "passed": passed,
    }


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=5.0, help="how long to stand (default 5 s)")
    p.add_argument("--json", metavar="FILE", help="write the result to this JSON file")


def run(args: argparse.Namespace) -> int:
    if not args.seconds > 0:
        raise SystemExit("terrain-runner stand: --seconds must be positive")
    res = standing_test(seconds=args.seconds)
    print("servo gains (kp N·m/rad, kd N·m·s/rad, torque limit N·m):")
    for k, g in res["gains"].items():
        print(f"  {k:9s} kp {g['kp']:7.1f}  kd {g['kd']:6.1f}  limit {g['torque_limit']:6.1f}")
    print("  t (s)   root height (m)")
    for t, h in zip(res["times_s"], res["root_height_m"], strict=True):
        print(f"  {t:5.2f}   {h:.4f}")
    print(
        f"max root height change {100 * res['max_root_height_change_m']:.1f} cm, "
        f"head at {res['final_head_height_m']:.3f} m, drift {100 * res['horizontal_drift_m']:.1f} cm, "
        f"non-foot contacts: {res['non_foot_contacts'] or 'none'}"
    )
    print("PASS: stands under PD alone" if res["passed"] else "FAIL: did not hold the pose")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0 if res["passed"] else 1
