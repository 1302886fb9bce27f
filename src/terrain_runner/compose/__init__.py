"""Composition and the online runner (paper §5-§6): a course in, physics motion out.

- :mod:`~terrain_runner.compose.machine`: the runner's state machine, run → transIn →
  clear → transOut → run, which looks only at the next obstacle (no physics);
- :mod:`~terrain_runner.compose.report`: the JSON report of one crossing;
- :mod:`~terrain_runner.compose.runner`: the physics: the run family steps the
  character along the course under the speed plan (Eq. 15) and the direction
  tracker, each clearing family clears its obstacle, and the run takes over again;
- :mod:`~terrain_runner.compose.cli`: ``terrain-runner run``.
"""
