"""The viewer's exceptions (each a :class:`micromacro.exceptions.MicromacroError`, so that the
command line prints it as one line)."""

from __future__ import annotations

from micromacro.exceptions import MicromacroError, ResultFileError


class ViewerError(MicromacroError):
    """The viewer cannot serve: the port is in use, or the meshcat server failed to start."""


class RobotModelError(ResultFileError):
    """The result's robot model cannot be rebuilt, or it does not match the result's coordinates."""
