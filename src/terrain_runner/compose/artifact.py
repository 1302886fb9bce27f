"""A skill folder's learned composition: its files and how to read them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: phase -> (checkpoint, artifact) in the skill folder
FILES = {
    "in": ("compose_checkpoint.npz", "compose.npz"),
    "out": ("transout_checkpoint.npz", "transout.npz"),
}
FORMAT_VERSION = 1


def load_transition(folder: Path, phase: str = "in") -> dict | None:
    """The learned transIn (``phase="in"``) or transOut of a skill folder, or None."""
    path = Path(folder) / FILES[phase][1]
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        if int(z["version"]) != FORMAT_VERSION:
            return None
        return {k: np.array(z[k]) for k in z.files if k not in ("names",)}
