"""Geometry and inertia read from URDF elements and written back, and where a flexible link's beam
lies in its link's frame.

Every helper works on a parsed URDF (``xml.etree.ElementTree``): ``<origin xyz rpy>`` as a
Pinocchio SE3 (positions [m], angles [rad]), ``<inertial>`` as a spatial inertia (mass [kg],
centre of mass [m], rotational inertia [kg m^2] about the centre of mass), the joints around a
link, :func:`check_graph` (the links and joints form one tree) and :func:`beam_geometry`: a
flexible link's length, beam direction and bending axes (docs/method.md, "Mode shapes").
:mod:`micromacro.model.urdf` (``parse_urdf``, ``flexify``), the expansion into segments
(:mod:`micromacro.model.expand`) and the parameter edits (:mod:`micromacro.model.edits`) all read
and write URDF geometry through this module, which imports none of them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import ParameterError, URDFError

if TYPE_CHECKING:
    from .urdf import FlexibleLink

LENGTH_TOL = 1e-6  # [m] tolerance between a declared length and the child joint distance


def vector_of(text: str | None, default: str = "0 0 0") -> NDArray[np.float64]:
    """The numbers of a URDF attribute (``xyz``, ``rpy``, ``size``, ...) as an array; ``default``
    when the attribute is absent or empty."""
    return np.array([float(v) for v in (text or default).split()])


def origin_of(el: ET.Element | None) -> pin.SE3:
    """The ``<origin xyz rpy>`` child of ``el`` as an SE3 (identity if absent)."""
    o = None if el is None else el.find("origin")
    if o is None:
        return pin.SE3.Identity()
    rot = pin.rpy.rpyToMatrix(*vector_of(o.get("rpy")))
    return pin.SE3(rot, vector_of(o.get("xyz")))


def set_origin(el: ET.Element, placement: pin.SE3) -> None:
    """Write ``placement`` as ``el``'s ``<origin xyz rpy>`` [m, rad] (added if absent)."""
    o = el.find("origin")
    if o is None:
        o = ET.SubElement(el, "origin")
    o.set("xyz", " ".join(repr(float(v)) for v in placement.translation))
    o.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(placement.rotation)))


def inertia_of(link_el: ET.Element) -> pin.Inertia:
    """The link's spatial inertia in its own frame (zero if no ``<inertial>``)."""
    inertial = link_el.find("inertial")
    if inertial is None or inertial.find("mass") is None:
        return pin.Inertia.Zero()
    mass = float(sub_element(inertial, "mass").get("value", "0"))
    i = inertial.find("inertia")
    get = (lambda k: float(i.get(k, "0"))) if i is not None else (lambda k: 0.0)
    inertia = np.array(
        [
            [get("ixx"), get("ixy"), get("ixz")],
            [get("ixy"), get("iyy"), get("iyz")],
            [get("ixz"), get("iyz"), get("izz")],
        ]
    )
    o = origin_of(inertial)
    # URDF inertia is about the COM in the inertial frame's orientation
    return pin.Inertia(mass, o.translation, o.rotation @ inertia @ o.rotation.T)


def set_inertial(link_el: ET.Element, inertia: pin.Inertia) -> None:
    """Replace the link's ``<inertial>`` by ``inertia`` (given in the link frame): mass [kg],
    centre of mass [m] and the rotational inertia about it [kg m^2], written as the first child."""
    for old in link_el.findall("inertial"):
        link_el.remove(old)
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz=" ".join(repr(float(v)) for v in inertia.lever), rpy="0 0 0")
    ET.SubElement(el, "mass", value=repr(float(inertia.mass)))
    i = inertia.inertia
    ET.SubElement(
        el,
        "inertia",
        ixx=repr(float(i[0, 0])),
        ixy=repr(float(i[0, 1])),
        ixz=repr(float(i[0, 2])),
        iyy=repr(float(i[1, 1])),
        iyz=repr(float(i[1, 2])),
        izz=repr(float(i[2, 2])),
    )
    link_el.insert(0, el)


def check_graph(tree: ET.ElementTree[ET.Element] | ET.Element, source: str | None = None) -> None:
    """Check that the URDF's links and joints form one tree, as a URDF must.

    Every link and joint has a name, used once; every joint has a ``<parent link>`` and a
    ``<child link>`` that exist; no link is the child of two joints; no chain of joints closes
    on itself; exactly one link (the root) is no joint's child. Pinocchio checks none of this
    (a link with two parent joints builds silently as a wrong model).

    Args:
        tree: the parsed URDF (or its ``<robot>`` element).
        source: the URDF file, for the messages (``None``: text or a tree built in memory).

    Raises:
        URDFError: one line naming the offending link or joint and what is valid (``path`` is
            ``source``, ``link`` / ``joint`` the item concerned).
    """
    root = tree.getroot() if isinstance(tree, ET.ElementTree) else tree
    where = f"URDF {source}" if source else "the URDF"

    def fail(message: str, *, link: str | None = None, joint: str | None = None) -> URDFError:
        return URDFError(f"{where}: {message}", path=source, link=link, joint=joint)

    links: list[str] = []  # in file order, for the messages
    known: set[str] = set()
    for i, lk in enumerate(root.findall("link"), start=1):
        name = lk.get("name")
        if not name:
            raise fail(f"<link> number {i} has no name; every link needs a unique name=")
        if name in known:
            raise fail(f"link name {name!r} is used twice; every link needs its own name", link=name)
        links.append(name)
        known.add(name)
    if not links:
        raise fail("no <link>; a URDF needs at least one link (its root)")
    joint_names: set[str] = set()
    parent_of: dict[str, tuple[str, str]] = {}  # child link -> (joint, parent link)
    for i, j in enumerate(root.findall("joint"), start=1):
        name = j.get("name")
        if not name:
            raise fail(f"<joint> number {i} has no name; every joint needs a unique name=")
        if name in joint_names:
            raise fail(f"joint name {name!r} is used twice; every joint needs its own name", joint=name)
        joint_names.add(name)
        ends: dict[str, str] = {}
        for end in ("parent", "child"):
            el = j.find(end)
            link = None if el is None else el.get("link")
            if not link:
                raise fail(
                    f"joint {name!r} has no <{end} link=...>; a joint joins a parent link to a child link", joint=name
                )
            if link not in known:
                raise fail(
                    f"joint {name!r} names the {end} link {link!r}, which does not exist; the links are: "
                    f"{', '.join(links)}",
                    link=link,
                    joint=name,
                )
            ends[end] = link
        child = ends["child"]
        if child in parent_of:
            raise fail(
                f"link {child!r} is the child of two joints, {parent_of[child][0]!r} and {name!r}; "
                "a link has at most one parent joint (a URDF is a tree)",
                link=child,
                joint=name,
            )
        parent_of[child] = (name, ends["parent"])
    reaches_root: set[str] = set()
    for start in links:  # walk up from every link: a tree reaches its root, a cycle comes back
        chain, on_chain, link = [start], {start}, start
        while link in parent_of and link not in reaches_root:
            link = parent_of[link][1]
            if link in on_chain:
                loop = chain[chain.index(link) :][::-1]  # parent to child
                joints = [parent_of[lk][0] for lk in loop]
                path = " -> ".join([link, *loop])
                raise fail(
                    f"the joints {', '.join(map(repr, joints))} form a cycle ({path}); a URDF is a tree: "
                    "following parent links must end at the root link",
                    link=link,
                    joint=joints[0],
                )
            chain.append(link)
            on_chain.add(link)
        reaches_root.update(chain)
    roots = [lk for lk in links if lk not in parent_of]
    if len(roots) > 1:
        raise fail(
            f"more than one root link (a link that is no joint's child): {', '.join(map(repr, roots))}; a URDF "
            f"has one root: attach the others to the tree by a joint each",
            link=roots[1],
        )


def parent_joint(root: ET.Element, link: str) -> ET.Element | None:
    """The joint whose child is ``link`` (``None`` for the root link)."""
    for j in root.findall("joint"):
        c = j.find("child")
        if c is not None and c.get("link") == link:
            return j
    return None


@dataclass(frozen=True)
class BeamGeometry:
    """Where a flexible link's beam lies in its own frame (its arrays are read-only copies).

    Attributes:
        length: L [m].
        direction: unit vector u along the beam, shape (3,).
        families: (bending axis a (unit, shape (3,)), EI [N m^2]) per bending family.
    """

    length: float
    direction: NDArray[np.float64]
    families: tuple[tuple[NDArray[np.float64], float], ...]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length) and self.length > 0.0):
            raise ParameterError(f"a beam's length must be a finite value > 0 [m], got {self.length}")
        object.__setattr__(self, "length", float(self.length))
        object.__setattr__(self, "direction", _read_only_vector(self.direction, "direction"))
        families = tuple((_read_only_vector(a, "bending axis"), float(ei)) for a, ei in self.families)
        object.__setattr__(self, "families", families)


def _read_only_vector(v: object, what: str) -> NDArray[np.float64]:
    a = np.array(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"a beam's {what} must be a finite 3-vector, got {v!r}")
    a.setflags(write=False)
    return a


def beam_geometry(root: ET.Element, link: str, spec: FlexibleLink) -> BeamGeometry:
    """Resolve a flexible link's length, beam direction and bending axes; validate them.

    The beam's root is clamped to its parent joint's child frame (the link's origin), the
    boundary condition of its modes. The parent joint may be revolute, continuous, prismatic (the
    bending axis defaults to the joint's axis, in the link frame) or ``fixed`` with the bending
    axis given (``spec.axis``: a fixed joint has no axis); a joint locked at a value is clamped
    the same way (:func:`micromacro.model.expand.expand_tree` reads its geometry from the URDF
    before locking, where the joint still has its axis).

    Raises:
        URDFError: the root link; a floating or planar parent joint; a fixed parent joint without
            ``spec.axis``; a length inconsistent with the child joint; an axis along the beam.
        ParameterError: a link without mass.
    """
    pj = parent_joint(root, link)
    if pj is None:
        raise URDFError(f"flexible link {link!r} is the root link; only a link after a joint can bend")
    kind, joint = pj.get("type"), pj.get("name")
    if kind in ("floating", "planar"):
        raise URDFError(
            f"flexible link {link!r} hangs on the {kind} joint {joint!r}; EI is only valid for a link after a "
            "revolute, continuous, prismatic or fixed joint (the beam's root is clamped to it)",
            link=link,
            joint=joint,
        )
    if kind == "fixed" and spec.axis is None:
        raise URDFError(
            f"flexible link {link!r} hangs on the fixed joint {joint!r}, which has no axis to bend about: give the "
            "bending axis in the link frame (axis= of its <flexible> element, flexify --axis), or lock a revolute, "
            "continuous or prismatic joint instead (locked_joints={name: value} keeps the link flexible)",
            link=link,
            joint=joint,
        )
    if inertia_of(link_element(root, link)).mass <= 0.0:
        raise ParameterError(f"flexible link {link!r} has no mass; a bending link needs <inertial> mass > 0")
    children = child_joints(root, link)
    offsets = [origin_of(c).translation for c in children]
    far = max(offsets, key=lambda p: float(np.linalg.norm(p)), default=None)
    if far is not None and np.linalg.norm(far) > LENGTH_TOL:
        direction = far / np.linalg.norm(far)
        distance = float(np.linalg.norm(far))
        length = distance if spec.length is None else spec.length
        if spec.length is not None and abs(spec.length - distance) > LENGTH_TOL:
            raise URDFError(
                f"flexible link {link!r}: length {spec.length} m is inconsistent with its child joint at "
                f"{distance:.6g} m; give length={distance:.6g} or omit it"
            )
    else:
        if spec.length is None:
            raise URDFError(
                f"flexible link {link!r} has no child joint away from its origin and no length; "
                "give length= (the beam runs along the link's x axis)"
            )
        length, direction = spec.length, np.array([1.0, 0.0, 0.0])
    if spec.axis is not None:
        axis = np.asarray(spec.axis, dtype=float)
    else:
        # a URDF joint axis is expressed in the joint frame, which is the child link's frame
        axis_el = pj.find("axis")
        axis = vector_of(axis_el.get("xyz") if axis_el is not None else None, "1 0 0")
    axis = axis - direction * float(axis @ direction)
    if np.linalg.norm(axis) < 1e-6:
        raise URDFError(
            f"flexible link {link!r}: the bending axis is parallel to the beam {direction.round(6).tolist()}; "
            "give axis= perpendicular to the beam"
        )
    axis = axis / np.linalg.norm(axis)
    families = [(axis, float(spec.EI))]
    if spec.EI_transverse is not None:
        families.append((np.cross(direction, axis), float(spec.EI_transverse)))
    return BeamGeometry(length=float(length), direction=direction, families=tuple(families))


def sub_element(el: ET.Element, path: str) -> ET.Element:
    """``el``'s first sub-element at ``path`` (``"child"``, ``"geometry/box"``); :class:`URDFError`
    naming the element if there is none."""
    found = el.find(path)
    if found is None:
        raise URDFError(f"<{el.tag} name={el.get('name')!r}> has no <{path}>")
    return found


def link_element(root: ET.Element, name: str) -> ET.Element:
    """The ``<link>`` element named ``name``; :class:`URDFError` if there is none."""
    for lk in root.findall("link"):
        if lk.get("name") == name:
            return lk
    raise URDFError(f"no link {name!r}")


def child_joints(root: ET.Element, link: str) -> list[ET.Element]:
    """Joints whose parent is ``link``, in file order."""
    return [j for j in root.findall("joint") if (p := j.find("parent")) is not None and p.get("link") == link]
