"""What the viewer rebuilds from a result: the plant robot, the rigid reference, the URDF visuals.

A :class:`~micromacro.results.SimulationResult` stores the plant's and the nominal robot's URDF
text and load options (``metadata["plant"]``, ``metadata["nominal"]``), the controller settings
and the path, so the scene is rebuilt from the result alone: no file outside it is needed except
the mesh files a URDF may reference.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from micromacro.exceptions import MicromacroError, ResultFileError
from micromacro.results import SimulationResult
from micromacro.robot import FlexibleRobot

from .errors import RobotModelError

Array = NDArray[np.float64]
DEFAULT_RGBA = (0.6, 0.6, 0.6, 1.0)
EE_TOLERANCE = 1e-6  # [m] the rebuilt plant must reproduce the saved end-effector path this well


def load_result(result: SimulationResult | str | os.PathLike[str]) -> tuple[SimulationResult, str]:
    """(result, a name for it). A path is read with :meth:`SimulationResult.load`, which raises
    :class:`~micromacro.exceptions.ResultFileError` for a missing or corrupt file."""
    if isinstance(result, SimulationResult):
        scenario = result.metadata.get("scenario")
        name = scenario.get("name") if isinstance(scenario, dict) else None
        return result, str(name or "result")
    path = Path(result)
    loaded = SimulationResult.load(path)
    return loaded, path.stem


def plant_robot(result: SimulationResult, where: str = "the result") -> FlexibleRobot:
    """The plant robot the result was simulated with, checked against the result: same
    coordinates, and it reproduces the saved end-effector path (first, middle and last sample)
    within :data:`EE_TOLERANCE`. Raises :class:`RobotModelError` otherwise."""
    desc = result.metadata.get("plant")
    if not isinstance(desc, dict):
        raise RobotModelError(
            f"{where} has no robot model (metadata 'plant' is missing: is its .json file beside it?)"
        )
    robot = _robot_from(desc, where, "plant")
    n = result.q.shape[1] if result.q.ndim == 2 else -1
    if n != robot.nq:
        raise RobotModelError(
            f"{where} has {n} coordinates per sample but its robot model has {robot.nq} "
            f"({', '.join(robot.coordinate_names)}): the result and its model do not match"
        )
    names = result.metadata.get("coordinates")
    if names is not None and list(names) != robot.coordinate_names:  # type: ignore[call-overload]
        raise RobotModelError(
            f"{where} names its coordinates {list(names)} but its robot model has "  # type: ignore[call-overload]
            f"{robot.coordinate_names}: the result and its model do not match"
        )
    if not np.all(np.isfinite(result.q)):
        raise ResultFileError(f"{where} holds non-finite coordinates")
    if len(result.t):
        idx = sorted({0, len(result.t) // 2, len(result.t) - 1})
        err = max(float(np.linalg.norm(robot.end_effector_position(result.q[i]) - result.ee[i])) for i in idx)
        if err > EE_TOLERANCE:
            raise RobotModelError(
                f"the robot model rebuilt from {where} puts the end-effector {err:.3g} m away from the "
                f"saved end-effector path: the result and its model do not match"
            )
    return robot


def _robot_from(desc: dict[str, object], where: str, which: str) -> FlexibleRobot:
    from micromacro.robot import load_robot
    from micromacro.simulate import robot_from_description

    try:
        if desc.get("urdf_xml"):
            return robot_from_description(desc)
        urdf = desc.get("urdf")
        if urdf and Path(str(urdf)).is_file():
            opts = dict(desc.get("options", {}) or {})  # type: ignore[call-overload]
            return load_robot(str(urdf), end_effector=desc.get("end_effector"), **opts)  # type: ignore[arg-type]
    except MicromacroError as e:
        raise RobotModelError(f"the {which} robot of {where} cannot be rebuilt: {e}") from None
    except TypeError as e:  # unexpected load options
        raise RobotModelError(f"the {which} robot of {where} cannot be rebuilt: {e}") from None
    raise RobotModelError(
        f"the {which} robot model of {where} cannot be found: no URDF text saved and "
        f"the URDF file {desc.get('urdf')!r} does not exist"
    )


@dataclass
class Reference:
    """The rigid reference robot and its joint angles at the animation frames."""

    robot: FlexibleRobot
    joints: Array  # (F, n_rigid) [rad]


def reference_joints(result: SimulationResult, times: Array, where: str = "the result") -> tuple[FlexibleRobot, Array]:
    """The rigid nominal robot and the reference joint angles q_r(t) at ``times`` [s]: the
    reference is re-solved from the saved nominal robot, path and controller settings (as the
    controller solved it). Raises :class:`MicromacroError` when it cannot be."""
    from micromacro.control import ConstraintController, ControllerConfig

    meta = result.metadata
    desc, ctrl, path_desc = meta.get("nominal"), meta.get("controller"), meta.get("path")
    if not (isinstance(desc, dict) and isinstance(ctrl, dict) and isinstance(path_desc, dict)):
        raise MicromacroError(f"{where} lacks the nominal robot, controller or path needed to rebuild the reference")
    nominal = _robot_from(desc, where, "nominal")
    path = path_from_description(path_desc)
    controller = ConstraintController(nominal, path, ControllerConfig.from_dict(ctrl))
    joints = np.array([controller.reference(float(t))[0] for t in times])
    return controller.macro_law.rigid, joints


def path_from_description(d: dict[str, object]) -> object:
    """The path saved by :func:`micromacro.simulate.describe_path` (ArcPath or LinePath)."""
    from micromacro import paths

    d = dict(d)
    kind = d.pop("type", None)
    cls = {"ArcPath": paths.ArcPath, "LinePath": paths.LinePath}.get(str(kind))
    if cls is None:
        raise MicromacroError(f"cannot rebuild a path of type {kind!r} (known: ArcPath, LinePath)")
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    try:
        return cls(**fields)
    except TypeError as e:
        raise MicromacroError(f"cannot rebuild the {kind}: {e}") from None


# ------------------------------------------------------------------------------ visuals
@dataclass
class Visual:
    """One URDF ``<visual>``: its link, placement in the link frame (4x4, scale included) and
    meshcat geometry, colour and opacity."""

    link: str
    origin: Array
    geometry: mg.Geometry
    rgba: tuple[float, float, float, float]


def link_visuals(
    tree: ET.ElementTree, urdf_path: str | None, warnings: list[str] | None = None
) -> list[Visual]:
    """Every box, sphere, cylinder and (resolvable) mesh visual of the URDF ``tree``. A mesh
    whose file cannot be found or read is skipped, with a message appended to ``warnings``."""
    root = tree.getroot()
    materials = {m.get("name"): _rgba(m) for m in root.findall("material") if m.get("name")}
    base_dir = Path(urdf_path).parent if urdf_path else None
    out: list[Visual] = []
    for link in root.findall("link"):
        name = link.get("name", "")
        for vis in link.findall("visual"):
            geom_el = vis.find("geometry")
            if geom_el is None or len(geom_el) == 0:
                continue
            shape = geom_el[0]
            origin = _origin(vis)
            geometry = _geometry(shape, origin, base_dir, name, warnings)
            if geometry is None:
                continue
            geom, origin = geometry
            mat = vis.find("material")
            rgba = DEFAULT_RGBA
            if mat is not None:
                rgba = _rgba(mat) or materials.get(mat.get("name")) or DEFAULT_RGBA
            out.append(Visual(name, origin, geom, rgba))
    return out


def _rgba(mat: ET.Element) -> tuple[float, float, float, float] | None:
    c = mat.find("color")
    if c is None or not c.get("rgba"):
        return None
    try:
        v = [float(x) for x in c.get("rgba", "").split()]
    except ValueError:
        return None
    if len(v) == 3:
        v.append(1.0)
    return tuple(v[:4]) if len(v) >= 4 else None  # type: ignore[return-value]


def _origin(el: ET.Element) -> Array:
    o = el.find("origin")
    if o is None:
        return np.eye(4)
    xyz = [float(v) for v in (o.get("xyz") or "0 0 0").split()]
    rpy = [float(v) for v in (o.get("rpy") or "0 0 0").split()]
    m = np.eye(4)
    m[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    m[:3, 3] = xyz
    return m


def _geometry(
    shape: ET.Element, origin: Array, base_dir: Path | None, link: str, warnings: list[str] | None
) -> tuple[mg.Geometry, Array] | None:
    def num(attr: str, default: str = "0") -> list[float]:
        return [float(v) for v in (shape.get(attr) or default).split()]

    if shape.tag == "box":
        return mg.Box(num("size", "0 0 0")), origin
    if shape.tag == "sphere":
        return mg.Sphere(num("radius")[0]), origin
    if shape.tag == "cylinder":
        # URDF cylinders lie along z, three.js cylinders along y
        rot = np.eye(4)
        rot[:3, :3] = pin.utils.rotate("x", math.pi / 2)
        return mg.Cylinder(num("length")[0], num("radius")[0]), origin @ rot
    if shape.tag == "mesh":
        filename = shape.get("filename", "")
        path = resolve_mesh(filename, base_dir)
        ext = path.suffix.lower() if path else ""
        loaders = {".stl": mg.StlMeshGeometry, ".obj": mg.ObjMeshGeometry, ".dae": mg.DaeMeshGeometry}
        if path is None or ext not in loaders:
            why = "not found" if path is None else f"format {ext or '?'} is not supported (stl, obj, dae)"
            _warn(warnings, f"link {link!r}: mesh {filename!r} skipped: {why}")
            return None
        try:
            geom = loaders[ext].from_file(str(path))
        except (OSError, UnicodeDecodeError) as e:
            _warn(warnings, f"link {link!r}: mesh {filename!r} skipped: {e}")
            return None
        scale = num("scale", "1 1 1")
        if len(scale) == 3 and scale != [1.0, 1.0, 1.0]:
            origin = origin @ np.diag([*scale, 1.0])
        return geom, origin
    _warn(warnings, f"link {link!r}: visual geometry <{shape.tag}> skipped: not supported")
    return None


def resolve_mesh(filename: str, base_dir: Path | None) -> Path | None:
    """The file a URDF mesh ``filename`` names: absolute, ``file://``, relative to the URDF, or
    ``package://pkg/rest`` (``pkg`` searched in ROS_PACKAGE_PATH, AMENT_PREFIX_PATH/share and the
    URDF's parent directories). ``None`` when it does not resolve to an existing file."""
    if not filename:
        return None
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    candidates: list[Path] = []
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        roots: list[Path] = []
        for var, sub in (("ROS_PACKAGE_PATH", ""), ("AMENT_PREFIX_PATH", "share")):
            roots += [Path(p) / sub for p in os.environ.get(var, "").split(os.pathsep) if p]
        if base_dir is not None:
            roots += [base_dir, *base_dir.parents]
        for r in roots:
            candidates.append(r / pkg / rest)
            if r.name == pkg:
                candidates.append(r / rest)
    else:
        p = Path(filename)
        candidates.append(p if p.is_absolute() or base_dir is None else base_dir / p)
    for c in candidates:
        if c.is_file():
            return c
    return None


def _warn(warnings: list[str] | None, msg: str) -> None:
    if warnings is not None:
        warnings.append(msg)
