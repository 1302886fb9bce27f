"""Errors that the command line reports as one line, without a traceback.

Every error that bad input can cause is a :class:`TerrainRunnerError`. Its
message names the file (and the line, for text formats) and says what was
expected.
"""

from __future__ import annotations

import os


class TerrainRunnerError(Exception):
    """Base class of the errors that bad input or a bad setup cause."""


class InputError(TerrainRunnerError):
    """A file could not be read, or holds something other than expected.

    ``str(err)`` is ``"<path>:<line>: <message>"`` (the line only for text
    formats where it is known).
    """

    def __init__(self, path: str | os.PathLike | None, message: str, *, line: int | None = None):
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.message = message
        where = self.path or "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class ClipError(InputError):
    """A motion clip is malformed (truncated, wrong channel count, NaN, ...)."""


class CourseError(InputError):
    """A course file is malformed (bad sizes, overlapping obstacles, ...)."""


class SkillError(InputError):
    """A skill artifact folder is missing pieces or has the wrong format."""


class RenderError(TerrainRunnerError):
    """Headless rendering is unavailable; the message says what to install."""


class SimulationError(TerrainRunnerError):
    """A simulation blew up (NaN or exploding state)."""


def require_file(path: str | os.PathLike) -> str:
    """Return ``path`` as a string, or raise :class:`InputError` if it is no file."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise InputError(p, "no such file")
    if not os.path.isfile(p):
        raise InputError(p, "is not a file")
    return p
