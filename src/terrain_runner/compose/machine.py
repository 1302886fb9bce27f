"""The runner's state machine (paper §5-§6): run → transIn → clear → transOut → run.

It decides, at every running step's start, what the next step is, from what the
runner sees: the next obstacle only, and the speed plan's step count n (Eq. 15).
It holds no physics, so every transition is testable on its own.

- **run**: a running step under the run family at the planned speed. When the
  plan has one step left (n = 1) before the take-off spot, the next step is
  transIn; with no obstacle ahead, the runner runs until it passes the course end.
- **transIn**: the last running step, at the clearing skill's entry speed v_in
  (the paper's θ_in, §5.1). It ends at the clearing maneuver's start.
- **clear**: the clearing skill's family member at the obstacle's height, for its
  whole reference (the paper's M'_h).
- **transOut**: the step that hands the motion back to the run family (§5.2); then run.
- **done** / **fell**: the end. A fall in any phase ends the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Phase(StrEnum):
    RUN = "run"
    TRANS_IN = "transIn"
    CLEAR = "clear"
    TRANS_OUT = "transOut"
    DONE = "done"
    FELL = "fell"


#: The phases after which the machine has stopped.
FINAL = (Phase.DONE, Phase.FELL)


@dataclass(frozen=True)
class View:
    """What the runner sees when a phase ends (at a step boundary).

    Attributes:
      fell: the fall rule fired during the phase.
      passed_end: the character is past the course end.
      obstacle_ahead: there is an obstacle ahead that has not been cleared.
      steps_left: the speed plan's n, running steps to the take-off spot (0 or
        less: the spot is already here or behind).
    """

    fell: bool = False
    passed_end: bool = False
    obstacle_ahead: bool = False
    steps_left: int = 0


def next_phase(phase: Phase, view: View) -> Phase:
    """The phase that follows ``phase``, given what the runner sees at its end."""
    if phase in FINAL:
        raise ValueError(f"the run has ended ({phase.value}); nothing follows")
    if view.fell:
        return Phase.FELL
    if phase is Phase.TRANS_IN:
        return Phase.CLEAR
    if phase is Phase.CLEAR:
        return Phase.TRANS_OUT
    # run or transOut: a running step follows, a transIn one when the spot is a step away
    if view.obstacle_ahead:
        return Phase.TRANS_IN if view.steps_left <= 1 else Phase.RUN
    return Phase.DONE if view.passed_end else Phase.RUN
