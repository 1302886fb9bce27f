"""Argument types shared by the commands that render (``play``, ``demo``).

Each turns a command-line string into a checked value, or raises
:class:`argparse.ArgumentTypeError` with a one-line reason.
"""

from __future__ import annotations

import argparse
import math


def even_size(text: str) -> int:
    """A frame width or height: an even integer ≥ 16 (h264 needs even sizes)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 16 or v % 2:
        raise argparse.ArgumentTypeError(f"must be an even number >= 16 (h264), got {v}")
    return v


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {v}")
    return v


def positive(text: str) -> float:
    """A finite number > 0."""
    v = _number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def non_negative(text: str) -> float:
    """A finite number ≥ 0."""
    v = _number(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {v}")
    return v


def prepare_outputs(command: str, video: str | None, strip: str | None, json_path: str | None):
    """Check a command's outputs and make their folders: the strip's path (default: the
    video's with ``.png``), or None without a video.

    Raises:
      InputError: neither a video nor a report was asked for, or a folder cannot be made.
    """
    import os

    from terrain_runner.errors import InputError

    if not video and not json_path:
        raise InputError(command, "nothing to do: give --video OUT.mp4 and/or --json OUT.json")
    if video and strip is None:
        strip = os.path.splitext(video)[0] + ".png"
    for out in (video, strip, json_path):
        if out:
            try:
                os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
            except OSError as e:
                raise InputError(out, f"cannot write here: {e.strerror}") from None
    return strip if video else None
