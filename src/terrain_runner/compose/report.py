"""The JSON report of one course crossing (``terrain-runner run --json``).

Per obstacle: its skill, height, the planned take-off (distance u_h and speed
v_h of its family member, §4.2) against the actual one, and success. Overall:
completed or not, the time and place of a fall, simulated and wall seconds and
the real-time factor (simulated / wall), with what the wall time covers.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field

#: Bump when a key changes meaning or goes away.
REPORT_VERSION = 1


def _num(x: float | None) -> float | None:
    """JSON has no NaN: a missing measure is null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class ObstacleReport:
    """One obstacle's outcome.

    Attributes:
      index: its place in the course's list (from 0).
      type: step, vault or ledge; skill: the skill that clears it.
      x: where the skill happens (m): a step's riser, a box's near face, a ledge's edge.
      height: its height (m); in_range: within the heights the skill's family holds
        (``evaluate --stage parameterize``'s reach in its skill.json; None where
        that was not recorded).
      planned_takeoff_distance: the stance foot's distance before x (m) at the
        clearing maneuver's start that the planner aimed for: u_h of the family
        member, or u_in of the skill's learned transIn.
      actual_takeoff_distance: the same distance as it happened (None: never reached).
      planned_takeoff_speed: v_h, or v_in of the learned transIn (m/s); actual_takeoff_speed: the forward CoM
        speed at the maneuver's start.
      success: the skill's task check passed, and one running step after the
        maneuver the character is past the obstacle, upright on its far ground.
      task_check: the skill's task criteria (``ClearingTask``), each True or False.
      reason: why not, when it failed.
      handover_in_sigma: the run's sensed deviation from the clearing reference's
        start where the clear takes over: the norm of the clearing law's scaled δs
        (σ, :func:`~terrain_runner.feedback.distill.deviations`) at its fragment 0.
        The clearing skill's own noisy starts lie about 2 σ out.
      handover_out_sigma: the clear's end state's deviation from the run reference
        at the fragment where the run takes over (the best match; σ of the run's law).
      escalated: the clear ran under the runner's escalated sampling, its take-off
        off the planned spot by more than ``RunnerConfig.escalate_error_m``.
    """

    index: int
    type: str
    skill: str
    x: float
    height: float
    in_range: bool | None
    planned_takeoff_distance: float | None = None
    actual_takeoff_distance: float | None = None
    planned_takeoff_speed: float | None = None
    actual_takeoff_speed: float | None = None
    success: bool = False
    reason: str | None = "not reached"
    task_check: dict = field(default_factory=dict)
    handover_in_sigma: float | None = None
    handover_out_sigma: float | None = None
    escalated: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: _num(v) if isinstance(v, float) else v for k, v in d.items()}


@dataclass
class CourseReport:
    """One crossing of a course (see the module docstring)."""

    course: str
    completed: bool
    obstacles: list[ObstacleReport]
    sim_seconds: float
    wall_seconds: float
    fall_time: float | None = None
    fall_x: float | None = None
    fall_phase: str | None = None
    distance: float = 0.0
    steps: list[dict] = field(default_factory=list)
    controllers: dict = field(default_factory=dict)
    physics_steps: int = 0
    bench_steps_per_s: float | None = None
    #: simulation threads of the foresight's candidates (``run --threads``)
    threads: int = 1
    #: with threads > 1, the same course crossed again on one thread in the same command:
    #: its wall time, real-time factor and whether its outcome was the same
    one_thread: dict | None = None
    video: str | None = None
    strip: str | None = None

    @property
    def realtime_factor(self) -> float | None:
        return self.sim_seconds / self.wall_seconds if self.wall_seconds > 0 else None

    def to_dict(self) -> dict:
        return {
            "version": REPORT_VERSION,
            "course": self.course,
            "completed": self.completed,
            "obstacles": [o.to_dict() for o in self.obstacles],
            "cleared": sum(o.success for o in self.obstacles),
            "fall": None
            if self.fall_time is None
            else {
                "time_s": _num(self.fall_time),
                "x_m": _num(self.fall_x),
                "phase": self.fall_phase,
            },
            "distance_m": _num(self.distance),
            "sim_seconds": _num(self.sim_seconds),
            "wall_seconds": _num(self.wall_seconds),
            "realtime_factor": _num(self.realtime_factor),
            "wall_covers": "planner, controllers, foresight sampling and physics "
            "(not the video)",
            "threads": int(self.threads),
            "one_thread": self.one_thread,
            "physics_steps": int(self.physics_steps),
            "physics_steps_per_wall_s": _num(self.physics_steps / self.wall_seconds)
            if self.wall_seconds > 0
            else None,
            "bench_steps_per_s": _num(self.bench_steps_per_s),
            "controllers": self.controllers,
            "steps": self.steps,
            "video": self.video,
            "strip": self.strip,
        }

    def write(self, path: str | os.PathLike) -> None:
        with open(path, "w") as f:
            json.dump(self.to_dict(), f, indent=2, allow_nan=False)
            f.write("\n")
