"""The flexible-link description carried inside a URDF, and ``flexify`` to add it to any URDF.

A flexible link is described by one ``<flexible>`` element, a direct child of ``<robot>``::

    <flexible link="link1" EI="1120" modes="1" shape="clamped-free" segments="8"
              damping="0.02" length="1.0" axis="0 0 1"/>

Plain URDF tools ignore the element, so the file still loads as the rigid robot in Pinocchio's
parser and in yourdfpy. A second bending family (spatial links) is given by ``EI_transverse``:
bending about ``beam x axis`` as well, with its own stiffness.

A joint's motor is described by one ``<actuator>`` element, also a direct child of ``<robot>``::

    <actuator joint="joint1" rotor_inertia="0.05"/>

``rotor_inertia`` [kg m^2] is the rotor's inertia reflected to the joint side (n^2 J_rotor for a
gear ratio n), Pinocchio's ``model.armature`` of that joint. Plain URDF tools ignore it too.

A robot on a spacecraft (issue 27, docs/space.md) carries its base in at most one
``<floating_base>`` element, a direct child of ``<robot>``::

    <floating_base type="free-floating" mass="100.0" inertia="20.0"/>
    <floating_base type="free-flying" mass="100.0" inertia="20.0" actuators="attitude"/>

``type`` is ``free-floating`` or ``free-flying``; ``mass`` [kg] and ``inertia`` [kg m^2] (one,
three or six numbers: :func:`micromacro.model.base.base_spec`) default to the root link's
``<inertial>``; ``actuators`` is ``attitude``, ``all`` or base coordinates separated by spaces.
:func:`~micromacro.model.robot.load_robot` floats the root link as the element says unless its
``base`` argument is given; plain URDF tools ignore the element (the fixed-base robot).
"""

from __future__ import annotations

import math
import numbers
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar, cast

from ..exceptions import LinkNotFound, ParameterError, URDFError
from ..files import write_atomic
from .geometry import beam_geometry, check_graph
from .geometry import child_joints as child_joints  # re-exported: it lived here before geometry.py
from .modes import SHAPES

_Number = TypeVar("_Number", int, float)  # from_element's numeric attributes

TAG = "flexible"
ACTUATOR_TAG = "actuator"
BASE_TAG = "floating_base"
_BASE_FIELDS = ("type", "mass", "inertia", "actuators")
DEFAULT_SEGMENTS = 8
_FIELDS = ("EI", "EI_transverse", "modes", "shape", "segments", "length", "axis", "damping")


@dataclass(frozen=True)
class FlexibleLink:
    """How one link of a URDF bends (assumed modes, docs/method.md "Mode shapes").

    Frozen. Construction checks the types (numbers are real numbers, ``axis`` three of them,
    stored as a tuple of floats); :meth:`validate` checks the values, naming the link, when the
    spec is attached to one (:func:`flexify`, :func:`from_element`, the expansion).

    Attributes:
        EI: bending stiffness [N m^2] about ``axis``.
        modes: number of assumed modes (>= 1).
        shape: ``clamped-free`` or ``clamped-mass``.
        segments: rigid segments representing the link; ``None`` for the library's default, chosen
            at expansion so that every retained mode's frequency is within 0.5 % of its converged
            value (:func:`micromacro.model.expand.default_segments`; 8 for one clamped-free mode).
        length: beam length [m]; ``None`` for the distance to the link's child joint.
        axis: bending (rotation) axis in the link frame; ``None`` for the parent joint's axis.
        damping: modal damping ratio [-] of each of the link's locked modes.
        EI_transverse: stiffness [N m^2] of a second bending family about ``beam x axis``
            (spatial links); ``None`` for planar bending only.
    """

    EI: float
    modes: int = 1
    shape: str = "clamped-free"
    segments: int | None = None
    length: float | None = None
    axis: tuple[float, float, float] | None = None
    damping: float = 0.0
    EI_transverse: float | None = None

    def __post_init__(self) -> None:
        for name in ("EI", "EI_transverse", "length", "damping"):
            value = getattr(self, name)
            if value is None and name in ("EI_transverse", "length"):
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ParameterError(f"FlexibleLink: {name} must be a real number, got {value!r}")
        for name in ("modes", "segments"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
                raise ParameterError(f"FlexibleLink: {name} must be an integer, got {value!r}")
        if not isinstance(self.shape, str):
            raise ParameterError(f"FlexibleLink: shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        if self.axis is not None:
            try:
                if isinstance(self.axis, str):
                    raise TypeError(self.axis)
                axis = tuple(float(a) for a in self.axis)
            except (TypeError, ValueError):
                raise ParameterError(f"FlexibleLink: axis must be three numbers, got {self.axis!r}") from None
            object.__setattr__(self, "axis", axis)

    def validate(self, link: str) -> None:
        """Raise :class:`ParameterError` naming ``link`` when a value is non-physical."""
        for name, value in (("EI", self.EI), ("EI_transverse", self.EI_transverse)):
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"link {link!r}: {name} must be a finite value > 0 [N m^2], got {value}")
        if not isinstance(self.modes, int) or self.modes < 1:
            raise ParameterError(f"link {link!r}: modes must be an integer >= 1, got {self.modes}")
        if self.segments is not None and (not isinstance(self.segments, int) or self.segments < 1):
            raise ParameterError(f"link {link!r}: segments must be an integer >= 1, got {self.segments}")
        if self.segments is not None and self.segments <= self.modes:
            raise ParameterError(
                f"link {link!r}: {self.modes} mode(s) need at least {self.modes + 1} segments, got "
                f"{self.segment_count}: with no more segments than modes the segments' rotations cannot hold "
                "that many independent shapes and the mass matrix is singular"
            )
        if self.shape not in SHAPES:
            raise ParameterError(f"link {link!r}: unknown mode shape {self.shape!r}; valid shapes: {', '.join(SHAPES)}")
        if self.length is not None and not (math.isfinite(self.length) and self.length > 0.0):
            raise ParameterError(f"link {link!r}: length must be > 0 [m], got {self.length}")
        if not (math.isfinite(self.damping) and self.damping >= 0.0):
            raise ParameterError(f"link {link!r}: damping ratio must be >= 0, got {self.damping}")
        if self.axis is not None and (
            len(self.axis) != 3 or math.hypot(*self.axis) < 1e-9 or not all(map(math.isfinite, self.axis))
        ):
            raise ParameterError(f"link {link!r}: axis must be a non-zero 3-vector, got {self.axis}")

    @property
    def segment_count(self) -> int:
        """The explicit segment count, or the smallest default (:data:`DEFAULT_SEGMENTS`; the
        expansion may take more, :func:`micromacro.model.expand.default_segments`)."""
        return self.segments if self.segments is not None else DEFAULT_SEGMENTS


def _fmt(x: float) -> str:
    return repr(float(x))


def to_element(link: str, spec: FlexibleLink) -> ET.Element:
    """The ``<flexible>`` element for ``spec`` (attributes in a fixed order)."""
    el = ET.Element(TAG)
    el.set("link", link)
    el.set("EI", _fmt(spec.EI))
    if spec.EI_transverse is not None:
        el.set("EI_transverse", _fmt(spec.EI_transverse))
    el.set("modes", str(spec.modes))
    el.set("shape", spec.shape)
    if spec.segments is not None:
        el.set("segments", str(spec.segments))
    if spec.length is not None:
        el.set("length", _fmt(spec.length))
    if spec.axis is not None:
        el.set("axis", " ".join(_fmt(a) for a in spec.axis))
    el.set("damping", _fmt(spec.damping))
    return el


def from_element(el: ET.Element) -> tuple[str, FlexibleLink]:
    """Parse one ``<flexible>`` element; raises :class:`URDFError` naming the bad attribute."""
    link = el.get("link")
    if not link:
        raise URDFError("a <flexible> element has no 'link' attribute")
    unknown = sorted(set(el.attrib) - {"link", *_FIELDS})
    if unknown:
        raise URDFError(
            f"<flexible link={link!r}>: unknown attribute(s) {', '.join(unknown)}; valid: {', '.join(_FIELDS)}"
        )

    def num(name: str, kind: type[_Number]) -> _Number | None:
        raw = el.get(name)
        if raw is None:
            return None
        try:
            return kind(raw)
        except ValueError:
            raise URDFError(f"<flexible link={link!r}>: {name}={raw!r} is not a valid {kind.__name__}") from None

    if el.get("EI") is None:
        raise URDFError(f"<flexible link={link!r}> has no EI attribute (bending stiffness [N m^2])")
    axis = None
    if el.get("axis") is not None:
        try:
            axis = tuple(float(a) for a in el.get("axis", "").split())
        except ValueError:
            raise URDFError(f"<flexible link={link!r}>: axis={el.get('axis')!r} is not three numbers") from None
    ei = num("EI", float)
    assert ei is not None  # its presence is checked above
    ei_transverse = num("EI_transverse", float)
    modes = num("modes", int)
    spec = FlexibleLink(
        EI=ei,
        EI_transverse=ei_transverse,
        modes=1 if modes is None else modes,
        shape=el.get("shape", "clamped-free"),
        segments=num("segments", int),
        length=num("length", float),
        # three numbers or spec.validate (below) names the link and the count
        axis=cast("tuple[float, float, float] | None", axis),
        damping=num("damping", float) or 0.0,
    )
    spec.validate(link)
    return link, spec


def parse_urdf(source: str | os.PathLike[str], comments: bool = False) -> ET.ElementTree[ET.Element]:
    """Parse a URDF file (or XML text) into an ElementTree; raise :class:`URDFError` if malformed.
    ``comments``: keep the XML comments inside ``<robot>`` (for files written back for the user).

    Every URDF the library reads comes through here, so the links and joints are checked to form
    one tree here (:func:`~micromacro.model.geometry.check_graph`)."""
    text = str(source)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)) if comments else None
    try:
        if text.lstrip().startswith("<"):
            root = ET.fromstring(text, parser=parser)
            tree: ET.ElementTree[ET.Element] = ET.ElementTree(root)
        else:
            if not Path(text).is_file():
                raise URDFError(f"URDF file not found: {text}")
            tree = ET.parse(text, parser=parser)
    except ET.ParseError as e:
        raise URDFError(f"malformed URDF XML in {text if len(text) < 200 else 'text'}: {e}") from None
    if tree.getroot().tag != "robot":
        raise URDFError(f"URDF root element must be <robot>, got <{tree.getroot().tag}>")
    check_graph(tree, None if text.lstrip().startswith("<") else text)
    return tree


def read_flexible(tree: ET.ElementTree[ET.Element]) -> dict[str, FlexibleLink]:
    """All flexible links declared in a parsed URDF, by link name."""
    out: dict[str, FlexibleLink] = {}
    links = [lk.get("name", "") for lk in tree.getroot().findall("link")]
    for el in tree.getroot().findall(TAG):
        name, spec = from_element(el)
        if name not in links:
            raise LinkNotFound(name, links)
        if name in out:
            raise URDFError(f"link {name!r} has more than one <flexible> element")
        out[name] = spec
    return out


def read_actuators(tree: ET.ElementTree[ET.Element]) -> dict[str, float]:
    """The rotor inertias [kg m^2] of the ``<actuator>`` elements of a parsed URDF, by joint name
    (parsed only: :class:`~micromacro.model.robot.FlexibleRobot` checks the joints and values)."""
    out: dict[str, float] = {}
    for el in tree.getroot().findall(ACTUATOR_TAG):
        joint = el.get("joint")
        if joint is None:
            raise URDFError("an <actuator> element has no 'joint' attribute")
        unknown = sorted(set(el.attrib) - {"joint", "rotor_inertia"})
        if unknown:
            raise URDFError(
                f"<actuator joint={joint!r}>: unknown attribute(s) {', '.join(unknown)}; valid: joint, rotor_inertia",
                joint=joint,
            )
        raw = el.get("rotor_inertia", "0")
        try:
            value = float(raw)
        except ValueError:
            raise URDFError(
                f"<actuator joint={joint!r}>: rotor_inertia={raw!r} is not a number [kg m^2]", joint=joint
            ) from None
        if joint in out:
            raise URDFError(f"joint {joint!r} has more than one <actuator> element", joint=joint)
        out[joint] = value
    return out


def read_floating_base(tree: ET.ElementTree[ET.Element]) -> dict[str, object]:
    """The ``<floating_base>`` element of a parsed URDF as :func:`~micromacro.model.robot.load_robot`'s
    base arguments (``base``, ``base_mass`` [kg], ``base_inertia`` [kg m^2], ``base_actuators``;
    only those it gives); empty without one. Parsed only: the values are checked by
    :func:`micromacro.model.base.base_spec`.

    Raises:
        URDFError: two elements, an unknown attribute, no ``type``, or a mass or inertia that is
            not numbers.
    """
    found = tree.getroot().findall(BASE_TAG)
    if not found:
        return {}
    if len(found) > 1:
        raise URDFError(f"the URDF has {len(found)} <{BASE_TAG}> elements; a robot has one base")
    el = found[0]
    unknown = sorted(set(el.attrib) - set(_BASE_FIELDS))
    if unknown:
        raise URDFError(f"<{BASE_TAG}>: unknown attribute(s) {', '.join(unknown)}; valid: {', '.join(_BASE_FIELDS)}")
    if el.get("type") is None:
        raise URDFError(f"<{BASE_TAG}> has no type attribute: free-floating or free-flying")
    out: dict[str, object] = {"base": el.get("type")}
    for attr, key, unit in (("mass", "base_mass", "[kg]"), ("inertia", "base_inertia", "[kg m^2]")):
        raw = el.get(attr)
        if raw is None:
            continue
        try:
            values = [float(v) for v in raw.replace(",", " ").split()]
        except ValueError:
            values = []
        if not values or (attr == "mass" and len(values) != 1):
            what = "a number" if attr == "mass" else "1, 3 or 6 numbers"
            raise URDFError(f"<{BASE_TAG}>: {attr}={raw!r} is not {what} {unit}")
        out[key] = values[0] if len(values) == 1 else values
    if el.get("actuators") is not None:
        names = el.get("actuators", "").replace(",", " ").split()
        out["base_actuators"] = names[0] if len(names) == 1 else names
    return out


def floating_base_element(
    kind: str, mass: float | None, inertia: tuple[float, ...] | None, actuators: tuple[str, ...]
) -> ET.Element:
    """The ``<floating_base>`` element of a checked floating base (attributes in a fixed order):
    ``kind`` free-floating or free-flying, ``mass`` [kg], ``inertia`` [kg m^2] (``None``: the root
    link's), ``actuators`` (empty for none)."""
    el = ET.Element(BASE_TAG)
    el.set("type", kind)
    if mass is not None:
        el.set("mass", _fmt(mass))
    if inertia is not None:
        el.set("inertia", " ".join(_fmt(v) for v in inertia))
    if actuators:
        el.set("actuators", " ".join(actuators))
    return el


def tree_bytes(tree: ET.ElementTree[ET.Element]) -> bytes:
    """Serialise a URDF tree deterministically (indented, UTF-8, with an XML declaration)."""
    root = tree.getroot()
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def flexify(
    src_urdf: str | os.PathLike[str],
    dst_urdf: str | os.PathLike[str],
    links: dict[str, FlexibleLink],
    *,
    base: str | None = None,
    base_mass: float | None = None,
    base_inertia: float | Sequence[float] | None = None,
    base_actuators: str | Sequence[str] | None = None,
) -> None:
    """Mark links of any URDF flexible and write the result to ``dst_urdf`` (atomically).

    The source is validated with yourdfpy (a URDF that yourdfpy cannot load is rejected) and
    edited as XML so everything else in it (materials, meshes, limits, extra tags, comments inside
    ``<robot>``) survives.
    Existing ``<flexible>`` elements for the same links are replaced. Running it twice with the
    same settings gives byte-identical files.

    Args:
        src_urdf: the source URDF path, or ``example-robot-data:<name>`` (the package's file).
        dst_urdf: where to write the flexified URDF.
        links: link name -> :class:`FlexibleLink`.
        base: ``"free-floating"`` or ``"free-flying"``: write a ``<floating_base>`` element (the
            robot on a spacecraft, read back by ``load_robot``), replacing one the source has;
            ``"fixed"``: remove it; ``None`` (default): keep the source's.
        base_mass, base_inertia, base_actuators: its mass [kg], inertia about its centre of mass
            [kg m^2] (1, 3 or 6 numbers) and a free-flying base's actuated coordinates, checked as
            ``load_robot`` checks them (:func:`micromacro.model.base.base_spec`); ``None``: the
            root link's mass and inertia, no actuators.

    Raises:
        LinkNotFound: a name is not a link of the robot (the message lists the links).
        URDFError: the link has no child joint and no ``length``, or is not movable.
        ParameterError: a non-physical value; base settings without ``base``.
    """
    from .base import base_spec

    if base is None:
        given = [k for k, v in (("base_mass", base_mass), ("base_inertia", base_inertia)) if v is not None]
        if base_actuators:
            given.append("base_actuators")
        if given:
            raise ParameterError(
                f"{', '.join(given)} given without base: set base = 'free-floating' or 'free-flying'", name=given[0]
            )
        floating = None
    else:
        floating = base_spec(base, base_mass, base_inertia, base_actuators)
    if str(src_urdf).startswith("example-robot-data:"):
        from .robot_data import source_urdf

        src_urdf = source_urdf(str(src_urdf).split(":", 1)[1])  # its package:// meshes are kept
    tree = parse_urdf(src_urdf, comments=True)
    _check_with_yourdfpy(src_urdf)
    root = tree.getroot()
    names = [lk.get("name", "") for lk in root.findall("link")]
    for name, spec in links.items():
        if name not in names:
            raise LinkNotFound(name, names)
        spec.validate(name)
        beam_geometry(root, name, spec)  # raises on missing length / fixed link / bad axis
    for el in list(root.findall(TAG)):
        if el.get("link") in links:
            root.remove(el)
    for name in sorted(links):
        root.append(to_element(name, links[name]))
    if floating is not None:
        for el in list(root.findall(BASE_TAG)):
            root.remove(el)
        if floating.floating:
            root.append(floating_base_element(floating.kind, floating.mass, floating.inertia, floating.actuators))
    write_atomic(dst_urdf, tree_bytes(tree))


def _check_with_yourdfpy(src: str | os.PathLike[str]) -> None:
    import yourdfpy

    try:
        yourdfpy.URDF.load(str(src), load_meshes=False, build_scene_graph=False, build_collision_scene_graph=False)
    except Exception as e:  # yourdfpy raises many kinds; report them as ours
        raise URDFError(f"yourdfpy cannot load {src}: {e}") from None


def override(
    spec: FlexibleLink, *, modes: int | None = None, shape: str | None = None, segments: int | None = None
) -> FlexibleLink:
    """A copy of ``spec`` with the non-``None`` changes applied."""
    return replace(
        spec,
        modes=spec.modes if modes is None else modes,
        shape=spec.shape if shape is None else shape,
        segments=spec.segments if segments is None else segments,
    )
