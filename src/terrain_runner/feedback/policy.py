"""Reduced-order linear feedback δa = M_ap · M_sp · δs + â (Eqs. 1–3).

A :class:`FeedbackStructure` names the hand-chosen action set (by role, in the
right-stance frame) and sensory set (:mod:`terrain_runner.feedback.sensing`).
A :class:`FeedbackPolicy` holds the numbers: per phase ``k`` a matrix
``M_k = M_ap · M_sp,k`` (m × n, rank ≤ r) on the scaled deviation δs/σ_s, and
an affine term ``â_k``. The output is clipped to ±``action_limit`` rad and
added to the open-loop PD targets ã of the listed joints; every other joint
keeps ã.

For a left-stance phase the deviation is mirrored, the action is computed in
the right-stance frame, and mirrored back (ALGORITHMS.md §2): one matrix
serves both stance sides.

Policies are stored as ``feedback.npz`` (plain arrays, loaded with
``allow_pickle=False``) plus their structure in ``skill.json``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback import sensing

#: Action roles, resolved in the right-stance frame (stance = right side).
_SIDED_ROLES = ("hip", "knee", "ankle", "shoulder", "elbow")


def role_joint(role: str) -> str:
    """The joint a role names in the right-stance frame (``swing_hip`` → ``left_hip``)."""
    for prefix, side in (("stance_", "right_"), ("swing_", "left_")):
        if role.startswith(prefix) and role[len(prefix) :] in _SIDED_ROLES:
            return side + role[len(prefix) :]
    if role in skeleton.JOINT_BY_NAME:
        return role
    raise ValueError(
        f"unknown action role {role!r}: use stance_/swing_ + {'/'.join(_SIDED_ROLES)}, "
        f"or a joint name ({', '.join(skeleton.JOINT_NAMES)})"
    )


@dataclass(frozen=True)
class FeedbackStructure:
    """The hand-chosen sets of a skill's policy (§3) and its shape.

    Attributes:
      actions: action roles, e.g. ``("swing_hip", "stance_hip", "chest")``.
      sensors: sensory parts per phase, e.g. ``(("root_orient", "com", "com_vel", "d_stance"),)``.
      rank: r of the reduced-order factorization (the paper's 3).
      action_limit: clip of every action component (rad).
      mirror: mirror left-stance phases into the right-stance frame.
    """

    actions: tuple[str, ...]
    sensors: tuple[tuple[str, ...], ...]
    rank: int = 3
    action_limit: float = 0.3
    mirror: bool = True

    def __post_init__(self) -> None:
        for r in self.actions:
            role_joint(r)
        for parts in self.sensors:
            for p in parts:
                if p not in sensing.SENSOR_PARTS:
                    raise ValueError(f"unknown sensory part {p!r}")
        if self.rank < 1:
            raise ValueError("rank must be >= 1")

    @property
    def n_phases(self) -> int:
        return len(self.sensors)

    @property
    def action_index(self) -> np.ndarray:
        """ctrl indices of the action vector, right-stance frame."""
        idx = []
        for r in self.actions:
            j = skeleton.JOINT_BY_NAME[role_joint(r)]
            idx.extend(range(j.ctrl_adr, j.ctrl_adr + j.nv))
        return np.array(idx)

    @property
    def m(self) -> int:
        return len(self.action_index)

    def n(self, phase: int = 0) -> int:
        return sensing.vector_size(self.sensors[phase])

    def to_dict(self) -> dict:
        return {
            "actions": list(self.actions),
            "sensors": [list(p) for p in self.sensors],
            "rank": self.rank,
            "action_limit": self.action_limit,
            "mirror": self.mirror,
        }

    @classmethod
    def from_dict(cls, d: dict) -> FeedbackStructure:
        return cls(
            actions=tuple(d["actions"]),
            sensors=tuple(tuple(p) for p in d["sensors"]),
            rank=int(d.get("rank", 3)),
            action_limit=float(d.get("action_limit", 0.3)),
            mirror=bool(d.get("mirror", True)),
        )


def factor(M: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """Truncated SVD ``M ≈ M_ap @ M_sp`` with ``M_ap`` (m × r), ``M_sp`` (r × n)."""
    U, S, Vt = np.linalg.svd(M, full_matrices=False)
    r = min(rank, len(S))
    root = np.sqrt(S[:r])
    return U[:, :r] * root, root[:, None] * Vt[:r]


@dataclass(frozen=True)
class FeedbackPolicy:
    """The learned numbers: ``M`` (phases of m × n) and ``a_hat`` (phases × m).

    ``M[k]`` multiplies the scaled deviation δs/σ_s of phase ``k``. Phases
    with different sensory sets have different n, so ``M`` is a tuple.
    """

    structure: FeedbackStructure
    M: tuple[np.ndarray, ...]
    a_hat: np.ndarray

    @classmethod
    def zero(cls, structure: FeedbackStructure) -> FeedbackPolicy:
        M = tuple(np.zeros((structure.m, structure.n(k))) for k in range(structure.n_phases))
        return cls(structure, M, np.zeros((structure.n_phases, structure.m)))

    # ---- flat parameter vectors, for CMA-ES ---------------------------------
    def n_params(self, factored: bool) -> int:
        s = self.structure
        if factored:
            return s.m * s.rank + sum(s.rank * s.n(k) for k in range(s.n_phases))
        return sum(s.m * s.n(k) for k in range(s.n_phases))

    def to_params(self, factored: bool) -> np.ndarray:
        """The full matrices, or the factors (M_ap shared by all phases, §3)."""
        if not factored:
            return np.concatenate([M.ravel() for M in self.M])
        M_ap, M_sp = self.factors()
        return np.concatenate([M_ap.ravel()] + [Ms.ravel() for Ms in M_sp])

    def factors(self) -> tuple[np.ndarray, list[np.ndarray]]:
        """A shared M_ap and per-phase M_sp from the stacked matrices (truncated SVD)."""
        s = self.structure
        stacked = np.concatenate(self.M, axis=1)
        M_ap, M_sp = factor(stacked, s.rank)
        if M_ap.shape[1] < s.rank:  # pad a rank-deficient fit
            pad = s.rank - M_ap.shape[1]
            M_ap = np.pad(M_ap, ((0, 0), (0, pad)))
            M_sp = np.pad(M_sp, ((0, pad), (0, 0)))
        cuts = np.cumsum([s.n(k) for k in range(s.n_phases)])[:-1]
        return M_ap, np.split(M_sp, cuts, axis=1)

    def with_params(self, x: np.ndarray, factored: bool) -> FeedbackPolicy:
        s = self.structure
        x = np.asarray(x, float)
        if len(x) != self.n_params(factored):
            raise ValueError(f"expected {self.n_params(factored)} parameters, got {len(x)}")
        if not factored:
            out, i = [], 0
            for k in range(s.n_phases):
                size = s.m * s.n(k)
                out.append(x[i : i + size].reshape(s.m, s.n(k)))
                i += size
            return dataclasses.replace(self, M=tuple(out))
        M_ap = x[: s.m * s.rank].reshape(s.m, s.rank)
        i = s.m * s.rank
        out = []
        for k in range(s.n_phases):
            size = s.rank * s.n(k)
            out.append(M_ap @ x[i : i + size].reshape(s.rank, s.n(k)))
            i += size
        return dataclasses.replace(self, M=tuple(out))

    # ---- the control law ----------------------------------------------------
    def delta_ctrl(self, ds: np.ndarray, phase: int, left: np.ndarray, nu: int) -> np.ndarray:
        """``(b, nu)`` PD-target offsets for ``(b, n)`` deviations δs = s − s̃.

        ``left`` marks left-stance rows, which are mirrored in and out.
        """
        return delta_ctrl_batch(
            self.structure, self.M[phase][None], self.a_hat[phase][None], ds, phase, left, nu
        )

    # ---- storage ------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        arrays = {f"M_{k}": M for k, M in enumerate(self.M)}
        arrays["a_hat"] = self.a_hat
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path, structure: FeedbackStructure) -> FeedbackPolicy:
        with np.load(path, allow_pickle=False) as z:
            M = tuple(np.array(z[f"M_{k}"]) for k in range(structure.n_phases))
            a_hat = np.array(z["a_hat"])
        for k, Mk in enumerate(M):
            if Mk.shape != (structure.m, structure.n(k)):
                raise ValueError(
                    f"{path}: M_{k} is {Mk.shape}, the structure needs "
                    f"{(structure.m, structure.n(k))}"
                )
        return cls(structure, M, a_hat)


def delta_ctrl_batch(
    structure: FeedbackStructure,
    M: np.ndarray,
    a_hat: np.ndarray,
    ds: np.ndarray,
    phase: int,
    left: np.ndarray,
    nu: int,
) -> np.ndarray:
    """The control law for ``b`` rollouts, each with its own matrix.

    Args:
      M: ``(b or 1, m, n)`` matrices of this phase; a_hat: ``(b or 1, m)``.
      ds: ``(b, n)`` deviations, world-side (not yet mirrored).
      left: ``(b,)`` left-stance rows.
    Returns ``(b, nu)`` offsets to add to ã.
    """
    parts = structure.sensors[phase]
    left = np.asarray(left, bool)
    x = ds / sensing.scale_vector(parts)
    if structure.mirror:
        x = np.where(left[:, None], x * sensing.mirror_sign(parts), x)
    a = np.einsum("bmn,bn->bm", np.broadcast_to(M, (len(x),) + M.shape[1:]), x) + a_hat
    a = np.clip(a, -structure.action_limit, structure.action_limit)
    out = np.zeros((len(x), nu))
    out[:, structure.action_index] = a
    if structure.mirror:
        out = np.where(left[:, None], skeleton.mirror_action(out), out)
    return out
