"""Robots of the ``example-robot-data`` package by name, and mesh paths a viewer can open.

``example-robot-data`` version 6 installs its URDFs and meshes as data (under the distribution's
``cmeel.prefix/share/example-robot-data``) without a Python loader. This module finds that
directory from the installed distribution's file list (:func:`data_dir`), names its robots
(:func:`available_robots`: ``ur5``, ``panda``, ... or any URDF's file stem) and writes a cached
copy of a robot's URDF whose ``package://`` and relative mesh paths are replaced by absolute file
paths (:func:`example_robot_urdf`), so Pinocchio's geometry parser, yourdfpy and the viewer find
the meshes without a ROS package path.

    load_robot("example-robot-data:ur5")   # dispatches to example_robot_urdf("ur5")

For a URDF of your own that names meshes by ``package://`` (e.g. a flexified copy of a robot of
the package), :func:`resolve_mesh_uri` maps one URI to a file and :func:`resolve_mesh_paths`
rewrites a parsed tree in place.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from ..exceptions import URDFError
from .robot_data import ALIASES, DISTRIBUTION, available_robots, data_dir, data_version, source_urdf


def package_dirs() -> list[Path]:
    """Directories holding ROS packages named in ``package://`` URIs: the ``share`` directory
    (``package://example-robot-data/robots/...``), the robots directory
    (``package://ur_description/...``) and the entries of ``ROS_PACKAGE_PATH``. Pass them as
    ``package_dirs`` to ``pinocchio.buildGeomFromUrdf``."""
    dirs: list[Path] = []
    try:
        share = data_dir()
        dirs += [share.parent, share / "robots"]
    except URDFError:
        pass
    dirs += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return dirs


def resolve_mesh_uri(uri: str, base: str | os.PathLike[str] | None = None) -> Path | None:
    """The file a mesh ``filename`` names, or ``None`` when it does not exist.

    Args:
        uri: ``package://PKG/REST``, ``file://PATH``, an absolute path, or a path relative to
            ``base``.
        base: directory of the URDF (for relative paths).
    """
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        for d in package_dirs():
            p = d / rest
            if p.is_file():
                return p.resolve()
        return None
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    p = Path(uri)
    if not p.is_absolute():
        if base is None:
            return None
        p = Path(base) / p
    return p.resolve() if p.is_file() else None


def resolve_mesh_paths(tree: ET.ElementTree[ET.Element], base: str | os.PathLike[str] | None = None) -> list[str]:
    """Replace every ``<mesh filename>`` that resolves (:func:`resolve_mesh_uri`) by its absolute
    path, in place; returns the filenames left unresolved (files that do not exist)."""
    missing: list[str] = []
    for mesh in tree.getroot().iter("mesh"):
        uri = mesh.get("filename")
        if not uri:
            continue
        path = resolve_mesh_uri(uri, base)
        if path is None:
            missing.append(uri)
        else:
            mesh.set("filename", str(path))
    return missing


def cache_dir() -> Path:
    """Where resolved copies are written: ``$MICROMACRO_CACHE``, else
    ``$XDG_CACHE_HOME/micromacro`` (default ``~/.cache/micromacro``), else a temporary directory
    when that is not writable."""
    env = os.environ.get("MICROMACRO_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "micromacro"


def example_robot_urdf(name: str) -> Path:
    """A URDF of robot ``name`` of ``example-robot-data`` with absolute mesh paths.

    The copy is written (atomically, only when its content changes) to
    ``cache_dir()/example-robot-data-<version>/<path below robots/>``; everything but the mesh
    filenames is the package's file as it is.

    Raises:
        URDFError: unknown name (the message lists the available robots), or a malformed file.
    """
    from ..files import write_atomic
    from .urdf import parse_urdf, tree_bytes

    src = source_urdf(name)
    tree = parse_urdf(src)
    resolve_mesh_paths(tree, src.parent)
    data = tree_bytes(tree)
    rel = src.relative_to(data_dir() / "robots")
    for root in (cache_dir(), Path(tempfile.gettempdir()) / f"micromacro-{os.getuid()}"):
        dst = root / f"{DISTRIBUTION}-{data_version()}" / rel
        try:
            if not (dst.is_file() and dst.read_bytes() == data):
                write_atomic(dst, data)
            return dst
        except OSError:
            continue
    raise URDFError(f"cannot write a resolved copy of {src} (cache {cache_dir()} not writable)")


__all__ = [
    "ALIASES",
    "DISTRIBUTION",
    "available_robots",
    "cache_dir",
    "data_dir",
    "data_version",
    "example_robot_urdf",
    "package_dirs",
    "resolve_mesh_paths",
    "resolve_mesh_uri",
    "source_urdf",
]
