"""Rendering: headless mp4 and PNG strips of clips and simulations (``terrain-runner play``).

See :mod:`terrain_runner.render.video` for the building blocks and
:mod:`terrain_runner.render.play` for the command.
"""

from terrain_runner.render.video import (
    GHOST_PREFIX,
    Arrow,
    SceneRenderer,
    TrackingCamera,
    VideoWriter,
    add_arrow,
    build_render_model,
    compose_strip,
    ghost_spec,
    select_gl_backend,
    strip_indices,
    write_png,
)

__all__ = [
    "GHOST_PREFIX",
    "Arrow",
    "SceneRenderer",
    "TrackingCamera",
    "VideoWriter",
    "add_arrow",
    "build_render_model",
    "compose_strip",
    "ghost_spec",
    "select_gl_backend",
    "strip_indices",
    "write_png",
]
