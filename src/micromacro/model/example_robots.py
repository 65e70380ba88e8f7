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

import functools
import importlib.metadata
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from ..exceptions import URDFError

DISTRIBUTION = "example-robot-data"
_SHARE_MARK = ("share", "example-robot-data", "package.xml")

# names of the package's own (former) Python loaders -> URDF path under ``robots/``
ALIASES: dict[str, str] = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur3_gripper": "ur_description/urdf/ur3_gripper.urdf",
    "ur3_limited": "ur_description/urdf/ur3_joint_limited_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur5_gripper": "ur_description/urdf/ur5_gripper.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur10_limited": "ur_description/urdf/ur10_joint_limited_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    "talos_arm": "talos_data/robots/talos_left_arm.urdf",
    "anymal": "anymal_b_simple_description/robots/anymal.urdf",
    "anymal_c": "anymal_c_simple_description/urdf/anymal.urdf",
}


@functools.cache
def data_dir() -> Path:
    """The installed package's data directory (``.../share/example-robot-data``).

    Raises:
        URDFError: the distribution is not installed or holds no robot data.
    """
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise URDFError(f"the {DISTRIBUTION} package is not installed: pip install {DISTRIBUTION}") from None
    for f in dist.files or []:
        parts = Path(str(f)).parts
        if parts[-3:] == _SHARE_MARK:
            return Path(str(dist.locate_file(f))).resolve().parent
    # older layouts: any file below share/example-robot-data/robots
    for f in dist.files or []:
        parts = Path(str(f)).parts
        if "robots" in parts and "example-robot-data" in parts:
            p = Path(str(dist.locate_file(f))).resolve()
            while p.name != "example-robot-data":
                p = p.parent
            return p
    raise URDFError(f"the installed {DISTRIBUTION} {dist.version} holds no robots/ data directory")


def _version() -> str:
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - data_dir raised first
        return "unknown"


@functools.cache
def available_robots() -> dict[str, Path]:
    """Robot name -> its URDF file, sorted by name.

    Names are the :data:`ALIASES` (``ur5``, ``panda``, ...), every URDF's file stem when it is
    unique in the package (``ur5_robot``, ``talos_full_v2``, ...) and, for stems that several
    packages share, ``<package>/<stem>`` (``anymal_c_simple_description/anymal``).
    """
    robots = data_dir() / "robots"
    files = sorted(p for p in robots.rglob("*.urdf") if p.is_file())
    stems: dict[str, list[Path]] = {}
    for p in files:
        stems.setdefault(p.stem, []).append(p)
    out: dict[str, Path] = {}
    for stem, paths in stems.items():
        if len(paths) == 1:
            out[stem] = paths[0]
        else:
            for p in paths:
                out[f"{p.relative_to(robots).parts[0]}/{stem}"] = p
    for name, rel in ALIASES.items():
        if (robots / rel).is_file():
            out[name] = robots / rel
    return dict(sorted(out.items()))


def source_urdf(name: str) -> Path:
    """The package's own URDF file of robot ``name`` (meshes still named by ``package://``).

    Raises:
        URDFError: unknown name (the message lists the available robots).
    """
    robots = available_robots()
    if name in robots:
        return robots[name]
    rel = data_dir() / "robots" / name  # a path below robots/, e.g. ur_description/urdf/ur5_robot.urdf
    if name.endswith(".urdf") and rel.is_file():
        return rel
    raise URDFError(
        f"unknown {DISTRIBUTION} robot {name!r}; available: {', '.join(robots)} "
        f"(or a path below {data_dir() / 'robots'})"
    )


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


def resolve_mesh_paths(tree: ET.ElementTree, base: str | os.PathLike[str] | None = None) -> list[str]:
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
        dst = root / f"{DISTRIBUTION}-{_version()}" / rel
        try:
            if not (dst.is_file() and dst.read_bytes() == data):
                write_atomic(dst, data)
            return dst
        except OSError:
            continue
    raise URDFError(f"cannot write a resolved copy of {src} (cache {cache_dir()} not writable)")


__all__ = [
    "ALIASES",
    "available_robots",
    "cache_dir",
    "data_dir",
    "example_robot_urdf",
    "package_dirs",
    "resolve_mesh_paths",
    "resolve_mesh_uri",
    "source_urdf",
]
