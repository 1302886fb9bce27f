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
