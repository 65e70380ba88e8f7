"""micromacro.viz: the browser viewer (meshcat). The core never imports this package.

Python API (notebooks, scripts)::

    from micromacro import viz
    scene = viz.build_scene(result)          # or a result .npz path; magnify=..., fps=..., speed=...
    viz.export_html(result, "run.html")      # one self-contained page that plays offline
    vis = viz.show(result)                   # a meshcat server (started by meshcat) showing it

Command line: ``micromacro view RESULT.npz [--html OUT.html [--force]] [--host H] [--port P] [--magnify K]`` (the
command :mod:`micromacro.viz.cli` plugs into the core's through an entry point).

``import micromacro.viz`` is light: each name below is imported from its module on first use
(so that the command line, which loads :mod:`micromacro.viz.cli`, does not import meshcat).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .errors import RobotModelError, ViewerError

if TYPE_CHECKING:  # what the lazy names are, for type checkers and IDEs
    from .animation import arm_length, automatic_magnification
    from .command import check_port, show, view_result
    from .export import export_html
    from .scene import ViewerScene, build_scene

# name -> module, imported on first use
_LAZY = {
    "arm_length": "micromacro.viz.animation",
    "automatic_magnification": "micromacro.viz.animation",
    "check_port": "micromacro.viz.command",
    "show": "micromacro.viz.command",
    "view_result": "micromacro.viz.command",
    "export_html": "micromacro.viz.export",
    "ViewerScene": "micromacro.viz.scene",
    "build_scene": "micromacro.viz.scene",
}

__all__ = [
    "RobotModelError",
    "ViewerError",
    "ViewerScene",
    "arm_length",
    "automatic_magnification",
    "build_scene",
    "check_port",
    "export_html",
    "show",
    "view_result",
]


def __getattr__(name: str) -> object:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'micromacro.viz' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
