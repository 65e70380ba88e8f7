"""Edits of a URDF's physical parameters (masses, link lengths, EI, damping)."""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pinocchio as pin

from ..exceptions import LinkNotFound, ParameterError, URDFError
from ..validate import is_number
from .geometry import beam_geometry, child_joints, inertia_of, origin_of, set_inertial, set_origin, vector_of
from .urdf import TAG, FlexibleLink, from_element, to_element


def _links(root: ET.Element) -> dict[str, ET.Element]:
    return {lk.get("name", ""): lk for lk in root.findall("link")}


def _positive(name: str, what: str, value: float, unit: str) -> float:
    if not (is_number(value) and math.isfinite(value) and value > 0.0):
        raise ParameterError(f"{what} of {name!r} must be a finite value > 0 {unit}, got {value!r}")
    return float(value)


def edit_tree(
    tree: ET.ElementTree[ET.Element],
    *,
    masses: dict[str, float],
    lengths: dict[str, float],
    ei: dict[str, float],
    damping: dict[str, float],
    ei_transverse: dict[str, float] | None = None,
) -> ET.ElementTree[ET.Element]:
    """A copy of ``tree`` with the given parameters changed (see FlexibleRobot.with_parameters)."""
    out: ET.ElementTree[ET.Element] = ET.ElementTree(copy.deepcopy(tree.getroot()))
    root = out.getroot()
    links = _links(root)
    flex = {el.get("link", ""): el for el in root.findall(TAG)}
    for name, mass in masses.items():
        if name not in links:
            raise LinkNotFound(name, list(links))
        mass = _positive(name, "mass", mass, "[kg]")
        inertia = inertia_of(links[name])
        if inertia.mass > 0:
            scaled = pin.Inertia(mass, inertia.lever, inertia.inertia * (mass / inertia.mass))
        else:
            scaled = pin.Inertia(mass, inertia.lever, np.zeros((3, 3)))
        set_inertial(links[name], scaled)
    for name, length in lengths.items():
        if name not in links:
            raise LinkNotFound(name, list(links))
        _scale_length(root, name, _positive(name, "length", length, "[m]"), flex.get(name))
    for kind, values in (("EI", ei), ("EI_transverse", ei_transverse or {}), ("damping", damping)):
        for name, value in values.items():
            if name not in flex:
                raise LinkNotFound(name, sorted(flex), what="flexible link")
            _, spec = from_element(flex[name])
            if kind == "EI":
                spec = replace(spec, EI=_positive(name, "EI", value, "[N m^2]"))
            elif kind == "EI_transverse":
                if spec.EI_transverse is None:
                    raise ParameterError(
                        f"flexible link {name!r} bends in one plane only: EI_transverse would add a second "
                        "bending family (new coordinates); flexify it with EI_transverse instead"
                    )
                spec = replace(spec, EI_transverse=_positive(name, "EI_transverse", value, "[N m^2]"))
            else:
                if not (is_number(value) and math.isfinite(value) and value >= 0):
                    raise ParameterError(f"damping ratio of {name!r} must be a finite number >= 0, got {value!r}")
                spec = replace(spec, damping=float(value))
            new = to_element(name, spec)
            flex[name].attrib.clear()
            flex[name].attrib.update(new.attrib)
    return out


def _scale_length(root: ET.Element, name: str, length: float, flex_el: ET.Element | None) -> None:
    links = _links(root)
    link = links[name]
    spec = from_element(flex_el)[1] if flex_el is not None else FlexibleLink(EI=1.0, axis=(0.0, 0.0, 1.0))
    try:
        geom = beam_geometry(root, name, spec) if flex_el is not None else None
    except URDFError:
        geom = None
    children = child_joints(root, name)
    if geom is not None:
        old, u = geom.length, geom.direction
    else:
        far = max((origin_of(c).translation for c in children), key=lambda p: float(np.linalg.norm(p)), default=None)
        if far is None or np.linalg.norm(far) < 1e-9:
            raise URDFError(f"cannot change the length of {name!r}: it has no child joint to define its length")
        old, u = float(np.linalg.norm(far)), far / np.linalg.norm(far)
    r = length / old

    def stretch(p: np.ndarray) -> np.ndarray:
        return p + (r - 1.0) * float(p @ u) * u

    for c in children:
        o = origin_of(c)
        set_origin(c, pin.SE3(o.rotation, stretch(o.translation)))
    inertia = inertia_of(link)
    if inertia.mass > 0:
        transverse = np.eye(3) - np.outer(u, u)
        rod = inertia.mass * old**2 / 12.0
        i_c = inertia.inertia
        i_axial = np.outer(u, u) @ i_c @ np.outer(u, u)
        i_trans = i_c - i_axial
        # same material: mass ~ L, the rod part of the transverse inertia ~ m L^2 ~ L^3
        new_i = r * i_axial + r * (i_trans - rod * transverse) + r**3 * rod * transverse
        set_inertial(link, pin.Inertia(inertia.mass * r, stretch(inertia.lever), new_i))
    for vis in link.findall("visual"):
        o = origin_of(vis)
        set_origin(vis, pin.SE3(o.rotation, stretch(o.translation)))
        box = vis.find("geometry/box")
        if box is not None and np.allclose(o.rotation, np.eye(3)):
            size = vector_of(box.get("size"))
            axis = int(np.argmax(np.abs(u)))
            size[axis] *= r
            box.set("size", " ".join(repr(float(s)) for s in size))
    if flex_el is not None and flex_el.get("length") is not None:
        flex_el.set("length", repr(float(length)))
