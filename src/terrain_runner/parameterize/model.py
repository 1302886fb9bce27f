"""The family artifact (``family.npz``) and its interpolants (Eq. 7).

Kept apart from the walks that make a family (:mod:`.continuation`) and the
controllers that use one (:mod:`.family`, :mod:`.run_family`, :mod:`.member_law`),
so that each can read a family without importing the others.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.interpolate import RBFInterpolator

from terrain_runner.errors import InputError

#: A skill's family: its solved centres θ, z and their validation.
FAMILY_FILE = "family.npz"


def rbf_model(thetas: np.ndarray, Z: np.ndarray, scale: float):
    """The Eq. 7 interpolant of the solved z over θ/scale (constant for one sample)."""
    thetas = np.asarray(thetas, float).reshape(-1, 1) / scale
    Z = np.asarray(Z, float)
    if len(thetas) == 1:
        return lambda t: np.repeat(Z[:1], len(np.atleast_1d(t)), 0)
    f = RBFInterpolator(thetas, Z, kernel="linear", degree=1)
    return lambda t: f(np.atleast_1d(np.asarray(t, float)).reshape(-1, 1) / scale)


def plane_rbf(thetas: np.ndarray, Z: np.ndarray, scale) -> callable:
    """Eq. 7 over θ = (ϕ, v) scaled by ``scale`` (one lattice step is one unit on each axis).

    Constant for one sample, and one-dimensional while every sample lies on
    one line of constant ϕ or v (a degree-1 polynomial in two dimensions needs
    three samples off a line).
    """
    X = np.asarray(thetas, float).reshape(-1, 2) / np.asarray(scale, float)
    Z = np.asarray(Z, float)
    if len(X) == 1:
        return lambda t: np.repeat(Z[:1], len(np.atleast_2d(t)), 0)
    for axis in (0, 1):
        if np.ptp(X[:, axis]) < 1e-9:  # on one line: fit along the other axis
            other = 1 - axis
            f = RBFInterpolator(X[:, other : other + 1], Z, kernel="linear", degree=1)
            sc = np.asarray(scale, float)[other]
            return lambda t, f=f, o=other, sc=sc: f(np.atleast_2d(t)[:, o : o + 1] / sc)
    f = RBFInterpolator(X, Z, kernel="linear", degree=1)
    return lambda t: f(np.atleast_2d(np.asarray(t, float)) / np.asarray(scale, float))


def family_model(folder: Path, dim: int | None = None):
    """``(thetas, Z, validation)`` of the stored family's centres (z of size ``dim``)."""
    path = folder / FAMILY_FILE
    if not path.is_file():
        raise InputError(path, "no family: run `terrain-runner parameterize SKILL` first")
    with np.load(path, allow_pickle=False) as z:
        out = np.array(z["theta"]), np.array(z["z"]), np.array(z["validation"])
    if dim is not None and out[1].shape[1] != dim:
        raise InputError(
            path,
            f"its controllers have {out[1].shape[1]} numbers, the recipe's parameterize "
            f"settings give {dim}: rerun `terrain-runner parameterize SKILL`",
        )
    return out
