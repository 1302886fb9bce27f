"""Rebuild the reference clips shipped in ``terrain_runner/data/clips``.

The package ships clips that it *computes* from public motion capture, never
the source files: each is retargeted onto our 1.70 m character with its feet
pinned to the ground (:func:`terrain_runner.motion.load.load_clip`). Only
sources whose terms allow redistribution of derived data are shipped:

==========  =====================================================  ==========================
name        source                                                 terms
==========  =====================================================  ==========================
run         DeepMimic ``humanoid3d_run.txt`` (pybullet 3.2.7 wheel)  zlib (Bullet), Peng et al.
walk        DeepMimic ``humanoid3d_walk.txt``                      same
jump        DeepMimic ``humanoid3d_jump.txt``                      same
roll        DeepMimic ``humanoid3d_roll.txt``                      same
==========  =====================================================  ==========================

Usage::

    python -m terrain_runner.motion.shipped [--mocap ../shared/mocap]
"""

from __future__ import annotations

import argparse
import os
import sys

from terrain_runner.motion.load import load_clip

SOURCES = {
    "run": "deepmimic/humanoid3d_run.txt",
    "walk": "deepmimic/humanoid3d_walk.txt",
    "jump": "deepmimic/humanoid3d_jump.txt",
    "roll": "deepmimic/humanoid3d_roll.txt",
}
#: DeepMimic marks every clip as a loop; only these are cycles.
LOOPS = {"run", "walk"}


def data_dir() -> str:
    return os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "clips")


def build(mocap: str) -> list[str]:
    out = []
    os.makedirs(data_dir(), exist_ok=True)
    for name, rel in SOURCES.items():
        clip = load_clip(os.path.join(mocap, rel))
        clip = clip.replace(
            name=name, loop=name in LOOPS, source=f"{rel} (retargeted, feet pinned)"
        )
        path = os.path.join(data_dir(), f"{name}.npz")
        clip.save(path)
        out.append(path)
        print(f"{name:5s} {clip.n_frames:4d} frames {clip.duration:5.2f} s  -> {path}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--mocap", default=os.path.join("..", "shared", "mocap"), help="the mocap folder"
    )
    a = p.parse_args(argv)
    if not os.path.isdir(a.mocap):
        print(f"error: no mocap folder at {a.mocap}", file=sys.stderr)
        return 2
    build(a.mocap)
    return 0


if __name__ == "__main__":
    sys.exit(main())
