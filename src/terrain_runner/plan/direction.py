"""Direction tracking for a perpendicular approach (paper §6).

"All our motions need to approach the obstacles in a perpendicular fashion …
We thus use a simple direction tracking algorithm." Ours steers the runner onto
the obstacle's approach line, the line through the obstacle's centre along its
normal, with a look-ahead law: aim at the point of the line ``lookahead``
metres further on, so that the desired heading is

    ψ_d = ψ_n − atan(e / L)

with ψ_n the normal's heading, e the signed lateral offset from the line and
L the look-ahead distance. Each running step turns by ψ_d − ψ, limited to
what the run family can turn in one step (its turning-angle range, §4.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def wrap(angle: float) -> float:
    """An angle in (−π, π]."""
    return float(np.angle(np.exp(1j * angle)))


@dataclass(frozen=True)
class ApproachLine:
    """Where and in which direction an obstacle must be crossed.

    Attributes:
      point: (x, y) of the obstacle's centre line at its near face (m).
      heading: the direction to cross it in (rad; 0 is +x).
    """

    point: tuple[float, float]
    heading: float

    def offset(self, position) -> tuple[float, float]:
        """(along, lateral): the position in the line's frame (m); along < 0 before it."""
        c, s = np.cos(self.heading), np.sin(self.heading)
        dx = float(position[0]) - self.point[0]
        dy = float(position[1]) - self.point[1]
        return c * dx + s * dy, -s * dx + c * dy


def turn_for_step(
    position, heading: float, line: ApproachLine, *, max_turn: float, lookahead: float = 4.0
) -> float:
    """The turning angle (rad) for the next running step, within ±max_turn."""
    if not max_turn >= 0 or not lookahead > 0:
        raise ValueError(f"need max_turn >= 0 and lookahead > 0, got {max_turn}, {lookahead}")
    _, lateral = line.offset(position)
    desired = line.heading - np.arctan2(lateral, lookahead)
    return float(np.clip(wrap(desired - heading), -max_turn, max_turn))
