"""Where a command's input URDF is: a path, or ``example-robot-data:<name>`` (the package's own
file), so that a command can refuse to write over its own input."""

from __future__ import annotations


def source_path(text: str) -> str:
    """The file of the URDF argument ``text`` (``example-robot-data:<name>``: the package's file)."""
    if text.startswith("example-robot-data:"):
        from ..model.example_robots import source_urdf

        return str(source_urdf(text.split(":", 1)[1]))
    return text
