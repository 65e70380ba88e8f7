"""Editing a URDF's frames: a massless link on a fixed joint (a tool offset, an end-effector)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ..exceptions import LinkNotFound, URDFError


def add_fixed_frame(tree: ET.ElementTree[ET.Element], name: str, parent: str, xyz: tuple[float, float, float]) -> None:
    """Add a massless link ``name`` on a fixed joint ``<name>_joint`` at ``xyz`` [m] of ``parent``
    (in the parent link's frame, no rotation), in place.

    Raises:
        LinkNotFound: ``parent`` is not a link of the tree (the message lists the links).
        URDFError: a link ``name`` or a joint ``<name>_joint`` already exists.
    """
    root = tree.getroot()
    links = [lk.get("name", "") for lk in root.findall("link")]
    if parent not in links:
        raise LinkNotFound(parent, links)
    joints = {j.get("name") for j in root.findall("joint")}
    if name in links or f"{name}_joint" in joints:
        raise URDFError(f"cannot add frame {name!r}: a link or joint of that name exists")
    ET.SubElement(root, "link", name=name)
    joint = ET.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=name)
    ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in xyz), rpy="0 0 0")


# ---------------------------------------------------------------------------- locked joints
GRIPPER_WORDS = ("finger", "gripper")  # a movable joint whose name holds one of these is a gripper's


def movable_joints(root: ET.Element) -> list[ET.Element]:
    """The joints of ``root`` that move (every type but ``fixed``), in file order."""
    return [j for j in root.findall("joint") if j.get("type", "fixed") != "fixed"]


def joint_limits(joint: ET.Element) -> tuple[float, float] | None:
    """A revolute or prismatic joint's ``<limit lower upper>`` [rad or m]; ``None`` for a
    continuous joint or when the URDF gives none."""
    lim = joint.find("limit")
    if joint.get("type") == "continuous" or lim is None or lim.get("lower") is None or lim.get("upper") is None:
        return None
    return float(lim.get("lower", "0")), float(lim.get("upper", "0"))


def gripper_joints(root: ET.Element) -> list[str]:
    """The movable joints of a gripper: their name holds ``finger`` or ``gripper`` (any case) and
    a movable joint of another name lies between them and the root (a gripper at the end of an
    arm, not a robot finger of its own): the joints :func:`micromacro.model.robot.load_robot`
    locks by default."""
    by_child = {c.get("link", ""): j for j in root.findall("joint") for c in j.findall("child")}

    def gripper(j: ET.Element) -> bool:
        return j.get("type", "fixed") != "fixed" and any(w in j.get("name", "").lower() for w in GRIPPER_WORDS)

    out = []
    for j in movable_joints(root):
        if not gripper(j):
            continue
        parent, arm = j.find("parent"), False
        link = parent.get("link", "") if parent is not None else ""
        seen: set[str] = set()
        while link in by_child and link not in seen and not arm:
            seen.add(link)
            up = by_child[link]
            arm = up.get("type", "fixed") != "fixed" and not gripper(up)
            p = up.find("parent")
            link = p.get("link", "") if p is not None else ""
        if arm:
            out.append(j.get("name", ""))
    return out


def default_lock_value(joint: ET.Element) -> float:
    """Where a gripper joint is locked by default: 0 clipped into its limits [rad or m]."""
    lim = joint_limits(joint)
    return 0.0 if lim is None else min(max(0.0, lim[0]), lim[1])


def lock_joints(tree: ET.ElementTree[ET.Element], values: dict[str, float]) -> dict[str, float]:
    """Lock joints at given values, in place: each becomes a ``fixed`` joint whose origin is its
    old origin times its motion at the value, ``origin * exp(value * axis)`` (a rotation about the
    axis by the value [rad] for a revolute or continuous joint, a translation along it by the
    value [m] for a prismatic one). This is Pinocchio's ``buildReducedModel``: the bodies beyond
    it are merged into its parent body at that value. A joint that mimics a locked joint is
    locked at ``multiplier * value + offset``. Returns every joint locked (those and their
    mimics) -> its value.

    Raises:
        LinkNotFound: a name is not a movable joint (the message lists the movable joints).
        URDFError: a value outside the joint's limits (the message gives the joint, value, limits).
    """
    import math

    import numpy as np
    import pinocchio as pin

    from ..exceptions import ParameterError
    from .geometry import origin_of, set_origin, vector_of

    root = tree.getroot()
    movable = {j.get("name", ""): j for j in movable_joints(root)}
    todo = dict(values)
    for name, value in values.items():
        if name not in movable:
            raise LinkNotFound(name, list(movable), what="joint to lock (movable joint)")
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ParameterError(f"locked joint {name!r}: value must be a finite number [rad or m], got {value!r}")
    for j in movable.values():  # joints mimicking a locked joint follow it
        mimic = j.find("mimic")
        if mimic is not None and mimic.get("joint") in values and j.get("name") not in todo:
            v = values[mimic.get("joint", "")]
            todo[j.get("name", "")] = float(mimic.get("multiplier", "1")) * v + float(mimic.get("offset", "0"))
    for name, value in todo.items():
        joint = movable[name]
        lim = joint_limits(joint)
        if lim is not None and not (lim[0] - 1e-12 <= value <= lim[1] + 1e-12):
            raise URDFError(
                f"locked joint {name!r}: value {value:g} is outside its limits [{lim[0]:g}, {lim[1]:g}] "
                f"{'m' if joint.get('type') == 'prismatic' else 'rad'}",
                joint=name,
            )
        axis_el = joint.find("axis")
        axis = vector_of(axis_el.get("xyz") if axis_el is not None else None, "1 0 0")
        axis = axis / np.linalg.norm(axis)
        if joint.get("type") == "prismatic":
            motion = pin.SE3(np.eye(3), axis * float(value))
        else:
            motion = pin.SE3(pin.exp3(axis * float(value)), np.zeros(3))
        set_origin(joint, origin_of(joint) * motion)
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
            for el in joint.findall(tag):
                joint.remove(el)
    for el in list(root.findall("actuator")):  # a locked joint has no motor left
        if el.get("joint") in todo:
            root.remove(el)
    return todo


def behind(root: ET.Element, joints: list[str]) -> set[str]:
    """The links beyond any of ``joints`` (their child links and everything attached to them)."""
    children: dict[str, list[str]] = {}
    for j in root.findall("joint"):
        p, c = j.find("parent"), j.find("child")
        if p is not None and c is not None:
            children.setdefault(p.get("link", ""), []).append(c.get("link", ""))
    out: set[str] = set()
    todo = [c.get("link", "") for j in root.findall("joint") if j.get("name") in joints for c in j.findall("child")]
    while todo:
        link = todo.pop()
        if link not in out:
            out.add(link)
            todo += children.get(link, [])
    return out


END_EFFECTOR_WORDS = ("tcp", "end_effector", "eef")  # frame names that say "the end-effector"


def default_end_effector(frames: list[str], root: ET.Element, grippers: list[str]) -> str:
    """The end-effector frame a robot gets when none is named: ``end_effector`` when there is
    one, else the last frame whose name holds ``tcp``, ``end_effector`` or ``eef`` and that is not
    a gripper's finger, else the last frame not beyond a gripper joint (``frames`` in Pinocchio's
    order, the movable gripper joints ``grippers``)."""
    if "end_effector" in frames:
        return "end_effector"
    fingers = behind(root, grippers)
    usable = [f for f in frames if f not in fingers and f not in grippers and "__" not in f]
    named = [f for f in usable if any(w in f.lower() for w in END_EFFECTOR_WORDS)]
    if named:
        return named[-1]
    return usable[-1] if usable else frames[-1]
