"""Writing a scene as one self-contained HTML file (the page: :mod:`micromacro.viz.page`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Unpack

from micromacro.files import write_atomic

from .scene import SceneOptions, SceneSource, ViewerScene, build_scene


def export_html(
    result: ViewerScene | SceneSource,
    out: str | os.PathLike[str],
    magnify: float | None = None,
    **options: Unpack[SceneOptions],
) -> Path:
    """Write the animation of ``result`` (a :class:`~micromacro.results.result.SimulationResult`, a
    result path or a :class:`~micromacro.viz.scene.ViewerScene`) as one self-contained HTML
    file ``out``, atomically; returns its path. ``options`` go to
    :func:`~micromacro.viz.scene.build_scene` (fps, speed, loop, reference)."""
    scene = result if isinstance(result, ViewerScene) else build_scene(result, magnify, **options)
    out = Path(out)
    write_atomic(out, scene.html().encode("utf-8"))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(out, 0o666 & ~umask)  # a page to share: the usual file mode, not mkstemp's 0600
    return out
