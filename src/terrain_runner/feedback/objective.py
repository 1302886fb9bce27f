"""The run's feedback objective, Eq. 8, computed from closed-loop episodes.

E = w_t (N_d T_c − T_s) + (w_h / T_s) ∫ ‖d_h − d̄_h‖ dt
    + (1/N_s) Σ_i (w_φ |φ_i − φ*| + w_v |v_i − v*| + w_f |f_i − f*|) + w_a |δa|

with the survival time T_s, the head position d_h relative to the CoM (facing
frame; the integral is sampled at the fragment boundaries), and per completed
cycle i its turn φ_i, speed v_i and step frequency f_i. The |δa| term is the
small action-size penalty ALGORITHMS.md §2 found necessary against huge gains.
An optional dense term, w_s times the mean scaled deviation ‖δs/σ_s‖ from the
reference, gives CMA a graded signal before the survival time moves at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terrain_runner.feedback.closedloop import Episode, FeedbackReference
from terrain_runner.tracking.metrics import wrap


@dataclass(frozen=True)
class RunTargets:
    """φ*, v*, f* of Eq. 8 (rad per cycle, m/s, steps/s) and the cycle length T_c."""

    turn: float
    speed: float
    step_frequency: float
    cycle_duration: float


@dataclass(frozen=True)
class RunWeights:
    """Weights of Eq. 8 (per s, per m, per rad, per m/s, per step/s, per rad)."""

    time: float = 10.0
    head: float = 5.0
    turn: float = 2.0
    speed: float = 1.0
    frequency: float = 0.2
    action: float = 1.0
    deviation: float = 0.0


def cycle_stats(ep: Episode, ref: FeedbackReference) -> dict[str, np.ndarray]:
    """Per rollout and completed cycle: turn (rad), speed (m/s), step frequency (1/s).

    Arrays are ``(b, n_cycles)``, NaN for cycles not completed.
    """
    K = ref.K
    G = ep.boundary.shape[1] - 1
    n_cycles = G // K
    idx = np.arange(n_cycles + 1) * K
    pos = ep.boundary[:, idx, :2]
    hd = ep.heading[:, idx]
    disp = pos[:, 1:] - pos[:, :-1]
    fwd = np.stack([np.cos(hd[:, :-1]), np.sin(hd[:, :-1])], axis=-1)
    speed = (disp * fwd).sum(-1) / ref.duration
    turn = wrap(hd[:, 1:] - hd[:, :-1])
    td = ep.touchdowns[:, : n_cycles * K].reshape(len(ep.touchdowns), n_cycles, K).sum(-1)
    freq = np.where(np.isnan(speed), np.nan, td / ref.duration)
    return {"turn": turn, "speed": speed, "frequency": freq}


def run_targets(ref: FeedbackReference, ep_ref: Episode) -> RunTargets:
    """Targets from one open-loop cycle of the reference itself (its first cycle)."""
    st = cycle_stats(ep_ref, ref)
    return RunTargets(
        turn=0.0,  # straight running: the default controller must not turn
        speed=float(st["speed"][0, 0]),
        step_frequency=float(st["frequency"][0, 0]),
        cycle_duration=ref.duration,
    )


def run_cost(
    ep: Episode,
    ref: FeedbackReference,
    targets: RunTargets,
    n_cycles: int,
    w: RunWeights = RunWeights(),
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Eq. 8 per rollout ``(b,)``, and its terms."""
    dt = ref.dt
    T_s = ep.survival_steps() * dt
    T_goal = n_cycles * targets.cycle_duration
    e_time = np.maximum(T_goal - T_s, 0.0)
    head = ep.head
    mean_head = np.nanmean(head, axis=1, keepdims=True)
    e_head = np.nanmean(np.linalg.norm(head - mean_head, axis=-1), axis=1)
    st = cycle_stats(ep, ref)
    with np.errstate(invalid="ignore"):
        e_turn = np.abs(st["turn"] - targets.turn)
        e_speed = np.abs(st["speed"] - targets.speed)
        e_freq = np.abs(st["frequency"] - targets.step_frequency)
    per_cycle = w.turn * e_turn + w.speed * e_speed + w.frequency * e_freq
    done = ~np.isnan(per_cycle)
    e_cycles = np.where(done.any(1), np.nansum(per_cycle, 1) / np.maximum(done.sum(1), 1), 0.0)
    # a rollout that never completes a cycle pays the worst tracking term as well
    e_cycles = np.where(done.any(1), e_cycles, w.speed * targets.speed)
    total = (
        w.time * e_time
        + w.head * np.nan_to_num(e_head)
        + e_cycles
        + w.action * ep.action_size
        + w.deviation * ep.deviation
    )
    terms = {
        "survival_s": T_s,
        "head_m": e_head,
        "cycles": T_s / targets.cycle_duration,
    }
    return total, terms


class RunObjective:
    """Eq. 8 as the learner's objective: survive ``goal`` cycles (the stage's N_d)."""

    def __init__(self, ref: FeedbackReference, targets: RunTargets, weights: RunWeights):
        self.ref = ref
        self.targets = targets
        self.weights = weights

    def n_fragments(self, goal: int) -> int:
        return int(goal) * self.ref.K

    def __call__(self, ep: Episode, goal: int) -> tuple[np.ndarray, np.ndarray]:
        """Cost ``(b,)`` and progress ``(b,)`` (cycles survived; the stage is passed at ``goal``)."""
        cost, terms = run_cost(ep, self.ref, self.targets, int(goal), self.weights)
        return cost, terms["cycles"]
