"""Where ``example-robot-data`` keeps its robots: the installed distribution's data directory
(:func:`data_dir`), its version (:func:`data_version`), the robots by name
(:func:`available_robots`) and a robot's own URDF file (:func:`source_urdf`).

Standard library only (no URDF parsing), so that :func:`micromacro.model.urdf.flexify` can take
``example-robot-data:<name>`` without importing :mod:`micromacro.model.example_robots`, which
parses URDFs; that module re-exports these names.
"""

from __future__ import annotations

import functools
import importlib.metadata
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


def data_version() -> str:
    """The installed distribution's version (``unknown`` when it is not installed)."""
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
