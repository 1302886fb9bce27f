"""Where a clearing reference starts: the run's own state at the switch (paper §5's
second round, re-simulated from the states the run delivers).

A clearing clip begins in its own subject's run, at its own speed and gait phase, so
the run controller hands it a state 9-12 σ from its first frame. Tracked from that
first frame, the clearing reference and every law learned around it start where the
runner never is. Tracked instead from the run's state at the switch, the reference's
first fragments are the run's, and SAMCON absorbs the gap in its first fragments
(ALGORITHMS.md §5: from the run's state they cost 4-6 times what they cost from the
clip's frame, for about 0.4 s).

The recipe's ``start`` section (:class:`HandoverStart`) says which state:

- the run family beside the skill (``source``, a folder name: ``run``) at
  θ_in = (``turn``, ``speed``), run as the runner runs it (its law under its
  foresight) from ``starts`` noisy starts for ``cycles`` cycles;
- the switch is the step boundary that begins the clip's first stance (``stance``),
  the last one within those cycles, as the runner's transIn ends;
- ``pick``: ``medoid``, the state nearest all the others (the run's scaled δs at
  that fragment, :func:`~terrain_runner.feedback.distill.deviations`), or ``exact``,
  the run from its reference's own start with no noise;
- the state is then carried, unrotated, so that its stance ankle stands where the
  clip's does at its first frame (on a ledge: at the clip's root height as well).
  The ground is flat and level where the run hands over, so this is the same
  physical state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The picks of :class:`HandoverStart`.
PICKS = ("medoid", "exact")
STANCES = {"right": 0, "left": 1}


@dataclass(frozen=True)
class HandoverStart:
    """The recipe's ``start``: the run's state that a clearing reference starts from.

    Attributes:
      source: the run skill's folder, a sibling of the clearing skill's (``run``).
      speed: θ_in's speed (m/s); turn: its turn per step (°).
      stance: the clip's first stance foot, ``right`` or ``left``.
      cycles: run cycles before the switch.
      starts: noisy runs the medoid is taken over (``pick: medoid``).
      pick: ``medoid`` or ``exact`` (module docstring).
      seed: the noisy starts' seed.
    """

    source: str = "run"
    speed: float = 3.0
    turn: float = 0.0
    stance: str = "right"
    cycles: int = 3
    starts: int = 16
    pick: str = "medoid"
    seed: int = 0

    def __post_init__(self):
        if self.pick not in PICKS:
            raise ValueError(f"pick must be one of {PICKS}, got {self.pick!r}")
        if self.stance not in STANCES:
            raise ValueError(f"stance must be one of {sorted(STANCES)}, got {self.stance!r}")
        if not self.speed > 0:
            raise ValueError(f"speed must be positive, got {self.speed}")
        if self.cycles < 1 or self.starts < 1:
            raise ValueError(
                f"cycles and starts must be at least 1, got {self.cycles}, {self.starts}"
            )

    @classmethod
    def from_dict(cls, d: dict) -> HandoverStart:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def medoid(X: np.ndarray) -> int:
    """The row of ``X`` whose summed distance to all the others is least."""
    X = np.asarray(X, float)
    d = np.linalg.norm(X[:, None, :] - X[None, :, :], axis=-1)
    return int(np.argmin(d.sum(1)))


def switch_fragment(K: int, stance: np.ndarray, stance0: int, cycles: int) -> int:
    """The last step boundary within ``cycles`` cycles whose fragment is on ``stance0``:
    g = c·K or c·K + K/2, the fragment where the switch hands over."""
    half = K // 2
    for g in range(cycles * K, 0, -half):
        if int(stance[g % K]) == stance0:
            return g
    raise ValueError(f"no fragment of the run's cycle is on stance {stance0}")


def run_switch_states(run, cfg: HandoverStart) -> tuple[np.ndarray, int, object]:
    """The run family's states at the switch (:func:`switch_fragment`), from
    ``cfg.starts`` noisy starts (or the reference's own start for ``exact``): ``(states
    of the runs that stayed up, g, the run's loop at θ_in)``."""
    from terrain_runner.parameterize.model import family_model, plane_rbf

    th, Z, _ = family_model(run.folder, run.dim)
    theta = (float(cfg.turn), float(cfg.speed))
    z = run.clip(plane_rbf(th, Z, (run.cfg.grid[1], run.cfg.grid[0]))(np.array(theta))[0], theta)
    if cfg.pick == "exact":
        starts = np.asarray(run.ref.start_state, float)[None]
    else:
        starts = run.noisy_starts(cfg.starts, np.random.default_rng(cfg.seed))
    g = switch_fragment(run.K, run.ref.stance, STANCES[cfg.stance], cfg.cycles)
    ctl = run.controller(theta, z)  # as the runner runs it: the law under its foresight
    st = ctl.run(run.start_states(z, starts), cfg.cycles * run.K)
    states = st.boundary_states[:, g]
    up = st.survived & np.isfinite(states).all(1)
    return states[up], g, ctl.loop


def stance_ankle(loop, state: np.ndarray, stance: int) -> np.ndarray:
    """(x, y) of the stance ankle in the world (the loop's sensing at heading 0)."""
    sens = loop.sense(state[None], np.array([stance]), 0.0)
    q = state[1:3]
    return np.array([q[0] + sens.com[0, 0] + sens.d_stance[0, 0],
                     q[1] + sens.com[0, 1] + sens.d_stance[0, 1]])  # fmt: skip


def handover_start(
    folder: Path, model, qpos0: np.ndarray, qvel0: np.ndarray, cfg: HandoverStart, *,
    ground: float = 0.0,
) -> tuple[np.ndarray, dict]:  # fmt: skip
    """The state a clearing skill's reference starts from (module docstring), for the
    skill in ``folder`` whose clip starts at ``qpos0``, ``qvel0`` in ``model`` (its
    tracking scene): ``(state, provenance)``. ``ground``: the height of the ground the
    clip starts on (a ledge's top); the run's state, run on flat ground, is raised by
    it and keeps its own height above its stance foot's ground, as the runner hands it
    over on the ledge. (Set to the clip's root height instead, the drop-roll's start
    stood 5 cm lower than the run stands, its stance foot in the ledge.)"""
    from terrain_runner.errors import InputError
    from terrain_runner.feedback.distill import deviations
    from terrain_runner.parameterize.train import load_family
    from terrain_runner.sim.simulation import make_state, split_state

    src = (Path(folder) / ".." / cfg.source).resolve()
    if not (src / "family.npz").is_file():
        raise InputError(
            Path(folder) / "recipe.yaml",
            f"start: from {cfg.source!r}, but {src} holds no run family (family.npz)",
        )
    run = load_family(src, nthread=1)
    states, g, loop = run_switch_states(run, cfg)
    if len(states) == 0:
        raise InputError(
            Path(folder) / "recipe.yaml",
            f"start: no run at {cfg.speed} m/s stayed up {cfg.cycles} cycles",
        )
    d = deviations(loop, states, g)
    i = medoid(d) if len(states) > 1 else 0
    s = states[i]
    stance = STANCES[cfg.stance]
    clip_state = make_state(model, qpos0, qvel0)
    shift = stance_ankle(loop, clip_state, stance) - stance_ankle(loop, s, stance)
    _, q, v = split_state(run.model, s[None])
    q, v = q[0].copy(), v[0].copy()
    q[:2] += shift
    q[2] += ground
    dn = np.linalg.norm(d, axis=1)
    info = {
        "start": cfg.to_dict(),
        "switch_fragment": int(g),
        "runs_up": int(len(states)),
        "picked": int(i),
        "spread_sigma": {  # the picked state's distance from the others (the run's σ)
            "median": float(np.median(np.linalg.norm(d - d[i], axis=1))),
            "p90": float(np.percentile(np.linalg.norm(d - d[i], axis=1), 90)),
        },
        "run_deviation_sigma_median": float(np.median(dn)),
        "shift_m": [round(float(x), 4) for x in shift],
        "ground_m": float(ground),
        "speed_mps": float(v[0]),
        "clip_speed_mps": float(qvel0[0]),
    }
    return make_state(model, q, v), info
