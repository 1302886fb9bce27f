"""Shared fixtures: the model, and tiny generated clips (no mocap files needed)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from terrain_runner.character.humanoid import build_humanoid_model

REPO = Path(__file__).resolve().parents[1]
#: The shared mocap folder, when present (the tests never need it).
MOCAP = Path(os.environ.get("TERRAIN_RUNNER_MOCAP", REPO.parent / "shared" / "mocap"))
needs_mocap = pytest.mark.skipif(not MOCAP.is_dir(), reason=f"no mocap clips at {MOCAP}")


@pytest.fixture(scope="session")
def model():
    return build_humanoid_model()


def deepmimic_frames(n: int = 20, dt: float = 1 / 30, speed: float = 1.0) -> list[list[float]]:
    """A small synthetic DeepMimic-format clip: walking-ish leg swings, Y-up."""
    frames = []
    for i in range(n):
        t = i * dt
        ph = 2 * np.pi * t / (n * dt)
        root = [speed * t, 0.85, 0.0]

        def qx(a):  # rotation about DeepMimic z (the lateral axis) by a
            return [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)]

        ident = [1.0, 0.0, 0.0, 0.0]
        fr = [
            dt,
            *root,
            *ident,
            *ident,
            *ident,
            *qx(0.4 * np.sin(ph)),
            -0.3 - 0.2 * np.sin(ph),
            *ident,
            *qx(-0.3 * np.sin(ph)),
            0.4,
            *qx(-0.4 * np.sin(ph)),
            -0.3 + 0.2 * np.sin(ph),
            *ident,
            *qx(0.3 * np.sin(ph)),
            0.4,
        ]
        frames.append([float(v) for v in fr])
    return frames


@pytest.fixture
def deepmimic_file(tmp_path):
    p = tmp_path / "tiny_walk.txt"
    p.write_text(json.dumps({"Loop": "wrap", "Frames": deepmimic_frames()}, indent=1))
    return p
