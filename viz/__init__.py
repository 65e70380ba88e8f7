"""micromacro.viz: the browser viewer (meshcat). The core never imports this package.

Python API (notebooks, scripts)::

    from micromacro import viz
    scene = viz.build_scene(result)          # or a result .npz path; magnify=..., fps=..., speed=...
    viz.export_html(result, "run.html")      # one self-contained page that plays offline
    vis = viz.show(result)                   # a meshcat server (started by meshcat) showing it

Command line: ``micromacro view RESULT.npz [--html OUT.html] [--port P] [--magnify K]``.
"""

import warnings as _warnings

with _warnings.catch_warnings():  # meshcat's server module imports pyzmq's deprecated ioloop
    _warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat as _meshcat  # noqa: F401

from .animation import arm_length, automatic_magnification
from .command import check_port, show, view_result
from .errors import RobotModelError, ViewerError
from .export import export_html
from .scene import ViewerScene, build_scene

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
