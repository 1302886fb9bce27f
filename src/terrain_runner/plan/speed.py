"""The speed plan of paper §6: the step-length model and Eq. 15.

The runner sees only the next obstacle. At the start of every running step it
plans the speeds v_1 … v_n of the remaining n steps so that the clearing
maneuver starts at the distance u_h its family was optimized for (§4.2) with
the entry speed v_in of its composition (§5.1):

    min  w_u (u − u_h)² + Σ_i w_i (v_i − v_{i−1})²     s.t. v_n = v_in      (15)

where v_0 is the current speed and u = D − Σ_i l(v_i) is the distance left
when the n-th step ends, with the step-length model l(v) = a·v + b (the paper
fits l = 0.2 v + 0.17 from its run family, Fig. 6). Every term is linear in the
speeds, so Eq. 15 is a linear least-squares problem: without bounds its normal
equations are solved exactly (`numpy.linalg.lstsq`), and with the run family's
speed range as bounds `scipy.optimize.lsq_linear` solves it exactly too.

Replanning every step from the measured state (the paper's "we replan at every
step") is the caller's loop: call :func:`plan_speeds` again with the new D and v_0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class StepLengthModel:
    """l(v) = a·v + b: the length (m) of one running step at speed v (m/s)."""

    a: float
    b: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.a) and np.isfinite(self.b)):
            raise ValueError(f"step-length model needs finite coefficients, got {self}")
        if self.a <= 0:
            raise ValueError(f"step length must grow with speed (a > 0), got a = {self.a}")

    def __call__(self, v):
        return self.a * np.asarray(v, float) + self.b

    @classmethod
    def from_skill(cls, folder) -> StepLengthModel:
        """The model the run family fitted (``terrain-runner parameterize run``), from its skill.json."""
        from terrain_runner.errors import InputError
        from terrain_runner.tracking import artifact

        doc = artifact.read_skill_json(folder)
        entry = (doc["stages"].get("parameterize") or {}).get("step_length")
        if not entry:
            raise InputError(
                Path(folder) / artifact.SKILL_FILE,
                "no step-length model: run `terrain-runner parameterize run` first",
            )
        return cls(float(entry["a"]), float(entry["b"]))

    @classmethod
    def fit(cls, speeds, lengths) -> StepLengthModel:
        """Least-squares line through measured (speed, step length) pairs (Fig. 6)."""
        v = np.asarray(speeds, float).ravel()
        lengths = np.asarray(lengths, float).ravel()
        if v.shape != lengths.shape:
            raise ValueError(f"{v.size} speeds but {lengths.size} step lengths")
        if v.size < 2 or np.ptp(v) <= 0:
            raise ValueError("fitting a step-length model needs at least two distinct speeds")
        A = np.stack([v, np.ones_like(v)], axis=1)
        (a, b), *_ = np.linalg.lstsq(A, lengths, rcond=None)
        return cls(float(a), float(b))


@dataclass(frozen=True)
class SpeedPlan:
    """One solution of Eq. 15.

    Attributes:
      speeds: ``(n,)`` desired speeds v_1 … v_n; the first is the next step's.
      n: number of steps planned.
      u: distance to the obstacle when the n-th step ends (m), predicted by the model.
      cost: the value of Eq. 15's objective.
    """

    speeds: np.ndarray
    n: int
    u: float
    cost: float


def estimate_steps(
    distance: float, u_h: float, v0: float, v_in: float, model: StepLengthModel
) -> int:
    """n: the steps that cover D − u_h at the mean of the current and entry speeds."""
    run = distance - u_h
    if run <= 0:
        return 1
    length = float(model(0.5 * (v0 + v_in)))
    return max(1, int(round(run / max(length, 1e-6))))


def plan_speeds(
    distance: float,
    v0: float,
    *,
    u_h: float,
    v_in: float,
    model: StepLengthModel,
    w_u: float = 1.0,
    w_v: float | np.ndarray = 1.0,
    n: int | None = None,
    bounds: tuple[float, float] | None = None,
    hold: int = 1,
) -> SpeedPlan:
    """Solve Eq. 15 for the desired speeds of the next n steps.

    Args:
      distance: D, the distance from the character to the obstacle now (m).
      v0: the current speed v_0 (m/s).
      u_h: the take-off distance the clearing controller expects (m).
      v_in: the entry speed of the clearing maneuver (m/s); v_n is held to it.
      model: the step-length model l(v).
      w_u: weight of the distance error.
      w_v: weight(s) w_i of the speed changes, a scalar or ``(n,)``.
      n: steps to plan; estimated by :func:`estimate_steps` when None.
      bounds: (v_min, v_max), the speeds the run family covers; None for none.
      hold: the last ``hold`` steps are held at v_in (Eq. 15 holds v_n alone, 1), so
        that the clear starts from a settled run at its entry speed; the distance is
        then made up by the earlier steps. Clamped to n.
    """
    for name, value in (("distance", distance), ("v0", v0), ("u_h", u_h), ("v_in", v_in)):
        if not np.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if n is None:
        n = estimate_steps(distance, u_h, v0, v_in, model)
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    w = np.broadcast_to(np.asarray(w_v, float), (n,))
    if w_u < 0 or (w < 0).any():
        raise ValueError("weights must be non-negative")
    if bounds is not None and not bounds[0] <= v_in <= bounds[1]:
        raise ValueError(f"entry speed {v_in} lies outside the speed bounds {bounds}")
    if hold < 1:
        raise ValueError(f"hold must be at least 1 (v_n = v_in), got {hold}")
    hold = min(hold, n)

    # Unknowns x = v_1 … v_m, m = n − hold; v_{m+1} … v_n = v_in. Every residual is
    # linear in x:
    #   sqrt(w_u)·(D − n·b − a·Σv − u_h)       distance
    #   sqrt(w_i)·(v_i − v_{i−1}) = (Δx + c)_i  speed changes, i = 1 … n
    m = n - hold
    diff = np.eye(n, m) - np.eye(n, m, k=-1)
    c = np.zeros(n)
    c[0] -= v0
    c[m] += v_in
    sw = np.sqrt(w)
    A = np.vstack([-np.sqrt(w_u) * model.a * np.ones((1, m)), sw[:, None] * diff])
    rest = distance - n * model.b - model.a * v_in * hold - u_h
    y = np.concatenate([[-np.sqrt(w_u) * rest], -sw * c])
    if m == 0:
        x = np.zeros(0)
    elif bounds is None:
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
    else:
        from scipy.optimize import lsq_linear

        x = lsq_linear(A, y, bounds=bounds, method="bvls").x
    speeds = np.append(x, np.full(hold, v_in))
    resid = A @ x - y
    u = float(distance - model(speeds).sum())
    return SpeedPlan(speeds=speeds, n=n, u=u, cost=float(resid @ resid))


def plan_on_stance(
    distance: float,
    v0: float,
    *,
    u_h: float,
    v_in: float,
    model: StepLengthModel,
    admits,
    spread: int = 2,
    **kw,
) -> SpeedPlan | None:
    """The cheapest Eq. 15 plan over the step counts that end on the maneuver's stance.

    The maneuver must start on its own stance foot, so only every other n is
    admissible. The candidates are n0 − ``spread`` … n0 + ``spread`` around
    :func:`estimate_steps`' n0: with ``spread`` 2, two counts of each parity, one
    with fewer (faster) steps and one with more (slower) ones. (With n0 − 1 … n0 + 2
    alone, an admissible n0 left only n0 and n0 + 2: a run at the lower speed
    bound could not take the faster, shorter plan, and missed its spot by up to
    0.6 m.)

    Args:
      admits: ``admits(n) -> bool``, whether n steps end on the right stance.
      spread: how far from n0 to look.
      **kw: passed to :func:`plan_speeds` (weights, bounds, hold).
    Returns None when no candidate is admissible.
    """
    n0 = estimate_steps(distance, u_h, v0, v_in, model)
    best = None
    for n in range(n0 - spread, n0 + spread + 1):
        if n < 1 or not admits(n):
            continue
        p = plan_speeds(distance, v0, u_h=u_h, v_in=v_in, model=model, n=n, **kw)
        if best is None or p.cost < best.cost:
            best = p
    return best
