"""What the viewer rebuilds from a result: the plant robot, the rigid reference, the URDF visuals.

A :class:`~micromacro.results.result.SimulationResult` stores the plant's and the nominal robot's URDF
text and load options (``metadata["plant"]``, ``metadata["nominal"]``), the controller settings
and the path, so the scene is rebuilt from the result alone: no file outside it is needed except
the mesh files a URDF may reference. The result is read through :mod:`micromacro.results`
(``result`` and ``schema``) only.
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from micromacro.exceptions import ResultFileError, RobotModelError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.results.schema import controller_from_metadata, robot_from_description, scenario_name

from .backend import mg

Array = NDArray[np.float64]
DEFAULT_RGBA = (0.6, 0.6, 0.6, 1.0)
EE_TOLERANCE = 1e-6  # [m] the rebuilt plant must reproduce the saved end-effector path this well


def load_result(result: SimulationResult | str | os.PathLike[str]) -> tuple[SimulationResult, str]:
    """(result, a name for it: its scenario's name, or its file's stem). A path is read with
    :meth:`SimulationResult.load`, which raises :class:`~micromacro.exceptions.ResultFileError`
    for a missing or corrupt file."""
    if isinstance(result, SimulationResult):
        return result, scenario_name(result.metadata) or "result"
    path = Path(result)
    loaded = SimulationResult.load(path)
    return loaded, path.stem


def plant_robot(result: SimulationResult, where: str = "the result") -> FlexibleRobot:
    """The plant robot the result was simulated with, checked against the result: same
    coordinates, and it reproduces the saved end-effector path (first, middle and last sample)
    within :data:`EE_TOLERANCE`. Raises :class:`RobotModelError` otherwise. ``where`` names the
    result (its path) in the messages."""
    path = None if where == "the result" else where
    desc = result.metadata.get("plant")
    if not isinstance(desc, dict):
        raise RobotModelError(
            f"{where} has no robot model (metadata 'plant' is missing: is its .json file beside it?)",
            path=path,
            robot="plant",
        )
    robot = robot_from_description(desc, robot="plant", path=path)
    n = result.q.shape[1] if result.q.ndim == 2 else -1
    if n != robot.nq:
        raise RobotModelError(
            f"{where} has {n} coordinates per sample but its robot model has {robot.nq} "
            f"({', '.join(robot.coordinate_names)}): the result and its model do not match",
            path=path,
            robot="plant",
        )
    names = result.metadata.get("coordinates")  # JSON: a list of strings
    listed = list(cast("Iterable[object]", names)) if names is not None else None
    if listed is not None and listed != robot.coordinate_names:
        raise RobotModelError(
            f"{where} names its coordinates {listed} but its robot model has "
            f"{robot.coordinate_names}: the result and its model do not match",
            path=path,
            robot="plant",
        )
    if not np.all(np.isfinite(result.q)):
        raise ResultFileError(f"{where} holds non-finite coordinates", path=path)
    if len(result.t):
        idx = sorted({0, len(result.t) // 2, len(result.t) - 1})
        err = max(float(np.linalg.norm(robot.end_effector_position(result.q[i]) - result.ee[i])) for i in idx)
        if err > EE_TOLERANCE:
            raise RobotModelError(
                f"the robot model rebuilt from {where} puts the end-effector {err:.3g} m away from the "
                f"saved end-effector path: the result and its model do not match",
                path=path,
                robot="plant",
            )
    return robot


def reference_joints(result: SimulationResult, times: Array, where: str = "the result") -> tuple[FlexibleRobot, Array]:
    """The rigid nominal robot and the reference joint angles q_r(t) [rad, m] at ``times`` [s]:
    the reference is re-solved from the saved nominal robot, path and controller settings (as the
    controller solved it). Raises :class:`MicromacroError` when it cannot be."""
    controller = controller_from_metadata(result.metadata, path=None if where == "the result" else where)
    joints = np.array([controller.reference(float(t))[0] for t in times])
    return controller.macro_law.rigid, joints


# ------------------------------------------------------------------------------ visuals
@dataclass
class Visual:
    """One URDF ``<visual>`` of a link.

    Attributes:
        link: the link (a link of the expanded model: a segment ``<link>__seg<j>`` for the box
            slices :mod:`micromacro.model.expand` made, or a piece made by :func:`slice_flexible`).
        origin: placement of the visual in the link frame (4x4).
        kind: ``box``, ``sphere``, ``cylinder``, ``mesh`` (a file) or ``triangles``.
        size: box size, (radius,), (radius, length) or a mesh's scale.
        rgba: colour and opacity.
        path: the mesh file (``mesh``).
        triangles: (vertices, faces) in the visual frame (``triangles``).
    """

    link: str
    origin: Array
    kind: str
    size: tuple[float, ...]
    rgba: tuple[float, float, float, float]
    path: Path | None = None
    triangles: tuple[Array, NDArray[np.int64]] | None = None

    def geometry(self) -> tuple[mg.Geometry, Array]:
        """(meshcat geometry, its placement in the link frame)."""
        if self.kind == "box":
            return mg.Box(list(self.size)), self.origin
        if self.kind == "sphere":
            return mg.Sphere(self.size[0]), self.origin
        if self.kind == "cylinder":  # URDF cylinders lie along z, three.js cylinders along y
            return mg.Cylinder(self.size[1], self.size[0]), self.origin @ _ROT_X90
        v, f = self.mesh()
        return mg.TriangularMeshGeometry(v, f), self.origin

    def mesh(self) -> tuple[Array, NDArray[np.int64]]:
        """Triangles (vertices in the visual frame, scale applied; faces) of any kind."""
        import trimesh

        if self.kind == "triangles":
            assert self.triangles is not None
            return self.triangles
        if self.kind == "box":
            m = trimesh.creation.box(extents=self.size)
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=3, radius=self.size[0])
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.size[0], height=self.size[1], sections=32)
        else:
            assert self.path is not None
            v, f = _mesh_file(str(self.path))
            return v * np.asarray(self.size, dtype=float), f
        return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


_ROT_X90 = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


@functools.lru_cache(maxsize=64)
def _mesh_file(path: str) -> tuple[Array, NDArray[np.int64]]:
    """Triangles of a mesh file (trimesh: STL, OBJ, DAE via pycollada, ...)."""
    import trimesh

    m = trimesh.load(path, force="mesh")
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise ValueError("no triangles")
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


def link_visuals(
    tree: ET.ElementTree[ET.Element], urdf_path: str | None, warnings: list[str] | None = None
) -> list[Visual]:
    """Every box, sphere, cylinder and readable mesh visual of the URDF ``tree``. A mesh whose
    file cannot be found or read is skipped, with a message appended to ``warnings``."""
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
            visual = _visual(name, geom_el[0], _origin(vis), base_dir, warnings)
            if visual is None:
                continue
            mat = vis.find("material")
            if mat is not None:
                visual.rgba = _rgba(mat) or materials.get(mat.get("name")) or DEFAULT_RGBA
            out.append(visual)
    return out


def _visual(
    link: str, shape: ET.Element, origin: Array, base_dir: Path | None, warnings: list[str] | None
) -> Visual | None:
    def num(attr: str, default: str = "0") -> tuple[float, ...]:
        return tuple(float(v) for v in (shape.get(attr) or default).split())

    try:
        if shape.tag == "box":
            return Visual(link, origin, "box", num("size", "0 0 0"), DEFAULT_RGBA)
        if shape.tag == "sphere":
            return Visual(link, origin, "sphere", num("radius"), DEFAULT_RGBA)
        if shape.tag == "cylinder":
            return Visual(link, origin, "cylinder", (num("radius")[0], num("length")[0]), DEFAULT_RGBA)
    except (ValueError, IndexError):
        _warn(warnings, f"link {link!r}: malformed <{shape.tag}> visual skipped")
        return None
    if shape.tag == "mesh":
        filename = shape.get("filename", "")
        path = resolve_mesh(filename, base_dir)
        if path is None:
            _warn(warnings, f"link {link!r}: mesh {filename!r} skipped: file not found")
            return None
        try:
            _mesh_file(str(path))
        except Exception as e:  # trimesh raises many kinds for unreadable files
            _warn(warnings, f"link {link!r}: mesh {filename!r} skipped: cannot read it ({e})")
            return None
        scale = num("scale", "1 1 1") if shape.get("scale") else (1.0, 1.0, 1.0)
        return Visual(link, origin, "mesh", scale if len(scale) == 3 else (scale[0],) * 3, DEFAULT_RGBA, path)
    _warn(warnings, f"link {link!r}: visual geometry <{shape.tag}> skipped: not supported")
    return None


def slice_flexible(robot: FlexibleRobot, visuals: list[Visual]) -> list[Visual]:
    """Cut the visuals that stay on a flexible link's root (meshes, cylinders, spheres, boxes
    across the beam: :mod:`micromacro.model.expand` slices only boxes along it) into pieces, one per
    segment, so that they bend with the segments: the triangles are cut by the planes normal to
    the beam at the segment joints (exact cuts, no gap at rest); each piece is expressed in its
    segment's frame at rest (before the root: the link's root frame; past the tip: the tip frame)."""
    from .animation import placements

    flex = set(robot.flexible)
    out = [v for v in visuals if v.link not in flex]
    todo = [v for v in visuals if v.link in flex]
    if not todo:
        return out
    for link in dict.fromkeys(v.link for v in todo):
        segs: list[str] = []
        while robot.model.existFrame(f"{link}__seg{len(segs)}"):
            segs.append(f"{link}__seg{len(segs)}")
        pieces = [link, *segs, f"{link}__tip"]
        rest = placements(robot, robot.neutral()[None, :], pieces)[0]
        rel = np.linalg.inv(rest[0]) @ rest  # piece frames in the link frame
        o0, tip = rel[1, :3, 3], rel[-1, :3, 3]
        u = (tip - o0) / max(float(np.linalg.norm(tip - o0)), 1e-12)
        bounds = np.array([(rel[k, :3, 3] - o0) @ u for k in range(1, len(pieces))])  # seg starts, tip
        inv = np.linalg.inv(rel)
        for v in (w for w in todo if w.link == link):
            verts, faces = v.mesh()
            verts = verts @ v.origin[:3, :3].T + v.origin[:3, 3]
            for k, piece in enumerate(pieces):
                lo = bounds[k - 1] if k else None
                hi = bounds[k] if k < len(bounds) else None
                pv, pf = _between(verts, faces, o0, u, lo, hi)
                if len(pf) == 0:
                    continue
                pv = pv @ inv[k, :3, :3].T + inv[k, :3, 3]
                out.append(Visual(piece, np.eye(4), "triangles", v.size, v.rgba, triangles=(pv, pf)))
    return out


def _between(
    verts: Array, faces: NDArray[np.int64], o0: Array, u: Array, lo: float | None, hi: float | None
) -> tuple[Array, NDArray[np.int64]]:
    """The part of a triangle mesh with lo <= (x - o0) . u <= hi (either bound may be open)."""
    from trimesh.intersections import slice_faces_plane

    s = (verts - o0) @ u
    if (lo is None or s.min() >= lo) and (hi is None or s.max() <= hi):
        return verts, faces
    if (lo is not None and s.max() <= lo) or (hi is not None and s.min() >= hi):
        return verts[:0], faces[:0]
    if lo is not None:
        verts, faces = slice_faces_plane(verts, faces, u, o0 + lo * u)[:2]
    if hi is not None and len(faces):
        verts, faces = slice_faces_plane(verts, faces, -u, o0 + hi * u)[:2]
    return np.asarray(verts, dtype=float), np.asarray(faces, dtype=np.int64)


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
    return (v[0], v[1], v[2], v[3]) if len(v) >= 4 else None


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


def resolve_mesh(filename: str, base_dir: Path | None) -> Path | None:
    """The file a URDF mesh ``filename`` names (:func:`micromacro.model.example_robots.resolve_mesh_uri`:
    absolute, ``file://``, relative to the URDF, ``package://`` in example-robot-data or
    ROS_PACKAGE_PATH; then ``package://pkg/rest`` with ``pkg`` searched in AMENT_PREFIX_PATH/share
    and the URDF's parent directories). ``None`` when it does not resolve to an existing file."""
    if not filename:
        return None
    from micromacro.model.example_robots import resolve_mesh_uri

    found = resolve_mesh_uri(filename, base_dir)
    if found is not None:
        return found
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        roots = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
        if base_dir is not None:
            roots += [base_dir, *base_dir.parents]
        for r in roots:
            for c in (r / pkg / rest, r / rest if r.name == pkg else None):
                if c is not None and c.is_file():
                    return c
    return None


def _warn(warnings: list[str] | None, msg: str) -> None:
    if warnings is not None:
        warnings.append(msg)
