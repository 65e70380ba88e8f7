"""The robot's base: fixed to the inertial frame, or floating (a spacecraft) (issue 27, docs/space.md).

A floating base adds the base's pose to the coordinates, ahead of the arm's joints: a chain of
1-dof virtual joints from the inertial frame to the URDF's root link (the projection q_full = P q
of :mod:`micromacro.model.expand` needs one coordinate per joint, so Pinocchio's free-flyer and
planar joints, whose configuration is not their velocity's integral, are not used):

- a **planar** arm (every revolute axis parallel to one direction n, every prismatic axis normal
  to it; the paper's arm) gets ``base_x``, ``base_y`` (prismatic [m], in the plane normal to n)
  and ``base_theta`` (revolute about n [rad]): exactly Pinocchio's ``JointModelPlanar``, with
  theta instead of (cos, sin);
- a **spatial** arm gets ``base_x``, ``base_y``, ``base_z`` [m] and ``base_yaw``, ``base_pitch``,
  ``base_roll`` [rad] (z-y-x Euler angles of the base in the inertial frame): the free-flyer's
  six degrees of freedom, singular at pitch = +-pi/2 (an attitude the base must stay away from).

The root link carries the base's mass and inertia (``base_mass`` [kg], ``base_inertia`` [kg m^2]
about its centre of mass; by default the URDF's root ``<inertial>``).

``base = "free-floating"``: the base coordinates are unactuated (B has zero rows there: n grows,
m does not, eqs. (5)-(13) unchanged). ``base = "free-flying"``: the base coordinates named by
``base_actuators`` (``"attitude"``, ``"all"`` or a list of names) are driven by further
actuators (reaction wheels on the attitude, thrusters on the position), columns of B ahead of the
arm's.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from ..validate import as_choice, as_float, as_floats, shown

__all__ = ["BASES", "BaseSpec", "attach_base", "base_spec", "is_planar"]

BASES = ("fixed", "free-floating", "free-flying")
PLANAR_JOINTS = ("base_x", "base_y", "base_theta")
SPATIAL_JOINTS = ("base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll")
_ATTITUDE = {"planar": ("base_theta",), "spatial": ("base_yaw", "base_pitch", "base_roll")}
INERTIAL_FRAME = "inertial_frame"  # the new root link: the inertial frame the base floats in
_FAR = "1e6"  # [m or rad] the base joints' limits: none in practice


class BaseOptions(TypedDict, total=False):
    """:func:`~micromacro.model.robot.load_robot`'s base arguments (:meth:`BaseSpec.options`):
    ``base_mass`` [kg], ``base_inertia`` [kg m^2]."""

    base: str
    base_mass: float
    base_inertia: float | Sequence[float]
    base_actuators: str | Sequence[str]
    falling: bool


@dataclass(frozen=True)
class BaseSpec:
    """A checked base description.

    Attributes:
        kind: ``"fixed"``, ``"free-floating"`` or ``"free-flying"``.
        mass: the base's mass [kg] (``None``: the URDF root link's).
        inertia: its inertia about its centre of mass [kg m^2]: one number (a planar base's,
            about the plane's normal), three (principal, about the root link's axes) or six
            (ixx, ixy, ixz, iyy, iyz, izz); ``None``: the URDF root link's.
        actuators: the actuated base coordinates as given (``"attitude"``, ``"all"`` or names);
            empty for a free-floating base.
        falling: a floating base under gravity was asked for (it falls with the arm).
    """

    kind: str = "fixed"
    mass: float | None = None
    inertia: tuple[float, ...] | None = None
    actuators: tuple[str, ...] = ()
    falling: bool = False

    @property
    def floating(self) -> bool:
        return self.kind != "fixed"

    def options(self) -> BaseOptions:
        """The load options that rebuild this base (empty for a fixed base)."""
        if not self.floating:
            return {}
        out: BaseOptions = {"base": self.kind}
        if self.mass is not None:
            out["base_mass"] = self.mass
        if self.inertia is not None:
            out["base_inertia"] = list(self.inertia)
        if self.actuators:
            out["base_actuators"] = list(self.actuators)
        if self.falling:
            out["falling"] = True
        return out


def base_spec(
    base: str = "fixed",
    base_mass: object = None,
    base_inertia: object = None,
    base_actuators: object = None,
    falling: bool = False,
) -> BaseSpec:
    """The checked :class:`BaseSpec` of ``load_robot``'s base arguments (one-line
    :class:`ParameterError` naming the argument and what is valid).

    Raises:
        ParameterError: an unknown base; a mass <= 0 [kg]; an inertia not of 1, 3 or 6 finite
            numbers, not positive definite or breaking the triangle inequality (a body that
            cannot exist); base settings with a fixed base; free-flying without
            ``base_actuators``; actuators on a free-floating base.
    """
    kind = as_choice(base, "base", BASES)
    if kind == "fixed":
        given = [k for k, v in (("base_mass", base_mass), ("base_inertia", base_inertia)) if v is not None]
        if base_actuators:
            given.append("base_actuators")
        if given:
            raise ParameterError(
                f"{', '.join(given)} set with base = 'fixed': a fixed base does not move; "
                "set base = 'free-floating' or 'free-flying'",
                name=given[0],
            )
        return BaseSpec()
    mass = None if base_mass is None else as_float(base_mass, "base_mass", lo=0.0, lo_open=True, unit="[kg]")
    inertia = None if base_inertia is None else _check_inertia(base_inertia)
    actuators: tuple[str, ...] = ()
    if base_actuators is not None and base_actuators != []:
        if isinstance(base_actuators, str):  # "attitude", "all" or one coordinate's name
            actuators = (base_actuators,)  # checked against the base's coordinates when attached
        elif isinstance(base_actuators, Sequence) and all(isinstance(a, str) for a in base_actuators):
            actuators = tuple(base_actuators)
        else:
            raise ParameterError(
                "base_actuators must be 'attitude', 'all' or a list of base coordinates "
                f"({', '.join((*SPATIAL_JOINTS, 'base_theta'))}), got {shown(base_actuators)}",
                name="base_actuators",
            )
    if kind == "free-flying" and not actuators:
        raise ParameterError(
            "base = 'free-flying' needs base_actuators: 'attitude' (reaction wheels), 'all' (and thrusters) "
            "or a list of base coordinates; a base without actuators is base = 'free-floating'",
            name="base_actuators",
        )
    if kind == "free-floating" and actuators:
        raise ParameterError(
            f"base_actuators {list(actuators)} with base = 'free-floating': a free-floating base is unactuated; "
            "set base = 'free-flying' to drive it",
            name="base_actuators",
        )
    return BaseSpec(kind, mass, inertia, actuators, bool(falling))


def _check_inertia(value: object) -> tuple[float, ...]:
    """1, 3 or 6 finite numbers [kg m^2] of a body that can exist (see :func:`base_spec`)."""
    where = "base_inertia"
    if isinstance(value, int | float) and not isinstance(value, bool):
        values: tuple[float, ...] = (as_float(value, where, lo=0.0, lo_open=True, unit="[kg m^2]"),)
    else:
        values = as_floats(value, where, unit="[kg m^2]")
    if len(values) not in (1, 3, 6):
        raise ParameterError(
            f"base_inertia must be one number (a planar base, about the plane's normal), three (principal) "
            f"or six (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2], got {len(values)}: {list(values)}",
            name=where,
        )
    tensor = inertia_tensor(values)
    w = np.linalg.eigvalsh(tensor)
    if w[0] <= 0.0:
        raise ParameterError(
            f"base_inertia {list(values)} kg m^2 is not positive definite (principal moments "
            f"{np.round(w, 6).tolist()}): a floating base needs a positive inertia about every axis",
            name=where,
        )
    a, b, c = w
    if a + b < c * (1.0 - 1e-12):
        raise ParameterError(
            f"base_inertia {list(values)} kg m^2 is not a body's: its principal moments {np.round(w, 6).tolist()} "
            "break the triangle inequality (each at most the sum of the other two)",
            name=where,
        )
    return values


def inertia_tensor(values: Sequence[float]) -> np.ndarray:
    """The 3 x 3 inertia [kg m^2] of 1 (isotropic), 3 (principal) or 6 (upper triangle) numbers."""
    if len(values) == 1:
        return np.eye(3) * values[0]
    if len(values) == 3:
        return np.diag(values)
    ixx, ixy, ixz, iyy, iyz, izz = values
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=float)


def is_planar(model: pin.Model, tol: float = 1e-9) -> np.ndarray | None:
    """The plane's unit normal n (world) when every revolute axis of ``model`` is parallel to n
    and every prismatic axis normal to it at the neutral configuration, else ``None``."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    normal: np.ndarray | None = None
    prismatic: list[np.ndarray] = []
    for jid in range(1, model.njoints):
        col = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, model.idx_vs[jid]]
        ang, lin = col[3:], col[:3]
        if np.linalg.norm(ang) > tol:
            a = ang / np.linalg.norm(ang)
            if normal is None:
                normal = a
            elif np.linalg.norm(np.cross(normal, a)) > 1e-9:
                return None
        else:
            prismatic.append(lin / max(np.linalg.norm(lin), 1e-300))
    if normal is None:
        return None
    if any(abs(float(normal @ p)) > 1e-9 for p in prismatic):
        return None
    return normal * np.sign(normal[np.argmax(np.abs(normal))])


def attach_base(
    tree: ET.ElementTree[ET.Element], spec: BaseSpec, normal: np.ndarray | None
) -> tuple[ET.ElementTree[ET.Element], tuple[str, ...]]:
    """A copy of ``tree`` (an expanded, rigid-segment URDF) whose root link floats: the base
    joints of the module's docstring from a new massless root ``inertial_frame`` to the old root,
    which takes the base's mass and inertia. Returns (tree, the base joints in chain order).

    Args:
        normal: the plane's normal for a planar arm (:func:`is_planar`), ``None`` for spatial.

    Raises:
        ParameterError: a joint or link of that name exists; no mass or inertia (neither given nor
            in the URDF's root link).
    """
    tree = copy.deepcopy(tree)
    root = tree.getroot()
    children = {c.get("link") for j in root.findall("joint") if (c := j.find("child")) is not None}
    links = [lk for lk in root.findall("link") if lk.get("name") not in children]
    root_link = links[0]
    name = root_link.get("name", "")
    planar = normal is not None
    joints = PLANAR_JOINTS if planar else SPATIAL_JOINTS
    taken = {j.get("name", "") for j in root.findall("joint")} | {lk.get("name", "") for lk in root.findall("link")}
    clash = sorted(taken & (set(joints) | {f"{j}_link" for j in joints} | {INERTIAL_FRAME}))
    if clash:
        raise ParameterError(
            f"a floating base adds joints and links named {', '.join(clash)}: the URDF has them already"
        )
    _set_base_inertia(root_link, spec, planar)
    if planar:
        n = np.asarray(normal, dtype=float)
        e1 = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = e1 - (e1 @ n) * n
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        axes = [("prismatic", e1), ("prismatic", e2), ("revolute", n)]
    else:
        ex, ey, ez = np.eye(3)
        axes = [("prismatic", ex), ("prismatic", ey), ("prismatic", ez)]
        axes += [("revolute", ez), ("revolute", ey), ("revolute", ex)]  # z-y-x Euler angles
    ET.SubElement(root, "link", name=INERTIAL_FRAME)
    parent = INERTIAL_FRAME
    for k, (jname, (kind, axis)) in enumerate(zip(joints, axes, strict=True)):
        child = name if k == len(joints) - 1 else f"{jname}_link"
        if child != name:
            ET.SubElement(root, "link", name=child)
        j = ET.SubElement(root, "joint", name=jname, type=kind)
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)
        ET.SubElement(j, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(j, "axis", xyz=" ".join(repr(float(a)) for a in axis))
        ET.SubElement(j, "limit", lower=f"-{_FAR}", upper=_FAR, effort="0", velocity="0")
        parent = child
    return tree, joints


def _set_base_inertia(link: ET.Element, spec: BaseSpec, planar: bool) -> None:
    """The root link's ``<inertial>``: ``base_mass`` / ``base_inertia`` where given, else its own."""
    name = link.get("name")
    el = link.find("inertial")
    mass_el = None if el is None else el.find("mass")
    own_mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
    mass = spec.mass if spec.mass is not None else own_mass
    if mass <= 0.0:
        raise ParameterError(
            f"a floating base needs a mass: the root link {name!r} has none in the URDF; set base_mass [kg] "
            "and base_inertia [kg m^2]",
            name="base_mass",
        )
    if el is None:
        el = ET.SubElement(link, "inertial")
        ET.SubElement(el, "origin", xyz="0 0 0", rpy="0 0 0")
    mass_el = el.find("mass")
    if mass_el is None:
        mass_el = ET.SubElement(el, "mass")
    mass_el.set("value", repr(float(mass)))
    inertia_el = el.find("inertia")
    if spec.inertia is not None:
        if len(spec.inertia) == 1 and not planar:
            raise ParameterError(
                f"base_inertia {list(spec.inertia)}: one number is a planar base's; this arm is spatial: give "
                "three (principal) or six (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2]",
                name="base_inertia",
            )
        t = inertia_tensor(spec.inertia)
        if inertia_el is None:
            inertia_el = ET.SubElement(el, "inertia")
        entries = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}
        for key, (r, c) in entries.items():
            inertia_el.set(key, repr(float(t[r, c])))
        return
    vals = [float(inertia_el.get(k, "0")) for k in ("ixx", "iyy", "izz")] if inertia_el is not None else [0.0] * 3
    if min(vals) <= 0.0:
        raise ParameterError(
            f"a floating base needs an inertia: the root link {name!r} has {'none' if inertia_el is None else vals} "
            "in the URDF; set base_inertia [kg m^2]",
            name="base_inertia",
        )


def actuated_base_joints(spec: BaseSpec, joints: Sequence[str]) -> tuple[str, ...]:
    """The base coordinates driven by actuators (``base_actuators`` resolved against ``joints``,
    the base joints of :func:`attach_base`), in chain order."""
    if not spec.actuators:
        return ()
    planar = tuple(joints) == PLANAR_JOINTS
    if spec.actuators == ("attitude",):
        named: tuple[str, ...] = _ATTITUDE["planar" if planar else "spatial"]
    elif spec.actuators == ("all",):
        named = tuple(joints)
    else:
        named = spec.actuators
        bad = [a for a in named if a not in joints]  # "attitude" / "all" among names: not a coordinate
        if bad:
            raise ParameterError(
                f"base_actuators: {', '.join(map(repr, bad))} not a base coordinate; this base's: "
                f"{', '.join(joints)} (or 'attitude', 'all')",
                name="base_actuators",
            )
    return tuple(j for j in joints if j in named)


def translation_joints(joints: Sequence[str]) -> tuple[str, ...]:
    """The base's position coordinates among ``joints``."""
    return tuple(j for j in joints if j in ("base_x", "base_y", "base_z"))
