"""``KeypointTrack``: world positions (and optional orientations) of named
points of a source skeleton, already mapped to our site names.

BVH files, the LAAS joint-position file and the generated keypoint ``.npz``
are all read into a track; :mod:`terrain_runner.motion.retarget` then solves
inverse kinematics with ``mink`` to put our character on it.

Site names of our character that a track may use (see
:mod:`terrain_runner.character.humanoid`): ``root`` (pelvis centre, between the
hips), ``chest``, ``neck``, ``head``, ``head_top`` and, for each side
``right_``/``left_``: ``hip``, ``knee``, ``ankle``, ``toe``, ``heel``,
``shoulder``, ``elbow``, ``wrist``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terrain_runner.errors import ClipError

SITE_NAMES = (
    "root",
    "chest",
    "neck",
    "head",
    "head_top",
    *(
        f"{side}_{part}"
        for side in ("right", "left")
        for part in ("hip", "knee", "ankle", "toe", "heel", "shoulder", "elbow", "wrist")
    ),
)


@dataclass(frozen=True)
class KeypointTrack:
    """Positions of named points over time, in our world frame.

    Attributes:
      names: ``K`` site names of our character (from :data:`SITE_NAMES`).
      positions: ``(T, K, 3)`` world positions in metres, Z-up, scaled to our
        1.70 m character.
      fps: frames per second.
      rotations: optional ``(T, K, 3, 3)`` world rotation matrices of the
        source segments, already expressed so that identity means "aligned with
        our body frame in the zero pose".
      source: the file it came from.
      meta: provenance (scale applied, joint map used, ...).
    """

    names: tuple[str, ...]
    positions: np.ndarray
    fps: float
    rotations: np.ndarray | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, float)
        where = self.source or None
        unknown = [n for n in self.names if n not in SITE_NAMES]
        if unknown:
            raise ClipError(
                where, f"unknown keypoint names {unknown}; expected some of {SITE_NAMES}"
            )
        if p.ndim != 3 or p.shape[1:] != (len(self.names), 3):
            raise ClipError(
                where, f"positions must be (frames, {len(self.names)}, 3), got {p.shape}"
            )
        bad = ~np.isfinite(p)
        if bad.any():
            raise ClipError(
                where, f"frame {int(np.argwhere(bad)[0, 0])} holds NaN or infinite values"
            )
        object.__setattr__(self, "positions", p)

    @property
    def n_frames(self) -> int:
        return len(self.positions)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def position(self, name: str) -> np.ndarray:
        """``(T, 3)`` positions of one keypoint."""
        return self.positions[:, self.index(name)]
