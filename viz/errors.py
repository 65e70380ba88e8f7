"""The viewer's exceptions, defined with every other in :mod:`micromacro.exceptions` (each a
:class:`~micromacro.exceptions.MicromacroError`, so that the command line prints it as one line)."""

from __future__ import annotations

from micromacro.exceptions import RobotModelError, ViewerError

__all__ = ["RobotModelError", "ViewerError"]
