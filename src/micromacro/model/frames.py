"""Editing a URDF's frames: a massless link on a fixed joint (a tool offset, an end-effector)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ..exceptions import LinkNotFound, URDFError


def add_fixed_frame(tree: ET.ElementTree, name: str, parent: str, xyz: tuple[float, float, float]) -> None:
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
