"""Expansion of flexible links into rigid segments joined by virtual revolute joints.

A flexible link of length L split into N segments of length h = L / N gets N + 1 virtual joints
per bending family: one at each segment root and one at the tip. With nodes x_j = j h, the mode
values w_j = phi(x_j) and the chord slopes s_j = (w_{j+1} - w_j) / h, the joint angles are fixed
linear functions of the modal amplitudes e (a constant projection, ``theta = T e``):

    theta_0 = s_0,   theta_j = s_j - s_{j-1} (0 < j < N),   theta_N = phi'(L) - s_{N-1}

so that the nodes lie on the deflected beam (to first order) and the link's children are
re-attached at the tip tangent, as the joint-angle convention requires (each joint angle is
measured from the tangent of the previous link's tip: docs/method.md, "Coordinates and
joint-angle convention").

The link's mass is spread uniformly along the segments; each segment's rotational inertia is the
remainder of the link's URDF inertia, so that at zero deflection the segments together have
exactly the link's mass, centre of mass and inertia (the rigid limit holds exactly).
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import ParameterError
from .geometry import (
    LENGTH_TOL,
    BeamGeometry,
    beam_geometry,
    child_joints,
    inertia_of,
    link_element,
    origin_of,
    set_inertial,
    set_origin,
    sub_element,
    vector_of,
)
from .modes import ModeSet, TipBody, mode_set
from .urdf import DEFAULT_SEGMENTS, TAG, FlexibleLink

__all__ = [  # the URDF geometry helpers stay importable from here, as before
    "BeamGeometry",
    "ExpandedLink",
    "beam_geometry",
    "check_segment_joints",
    "default_segments",
    "expand_tree",
    "inertia_of",
    "node_angles",
    "origin_of",
    "subtree_inertia",
    "tip_body",
    "with_mimic",
]

_BIG_LIMIT = "1e3"  # [rad] joint limits of the virtual joints (no limit in practice)
FREQUENCY_TOLERANCE = 0.005  # [-] the default discretisation's target: every mode within 0.5 % of converged
# [-] largest C of the rigid-segment chain's frequency error C (b_k L / N)^2 of mode k on N segments;
# measured on cantilevers with tip mass ratios 0, 1, 5 (modes 1-10, N = 16-64: C <= 0.088, tending
# to ~1/12): tests/test_elastica.py holds the default it gives to Euler-Bernoulli's frequencies
_SEGMENT_ERROR_C = 0.09
SEGMENTS_PER_BL = math.sqrt(_SEGMENT_ERROR_C / FREQUENCY_TOLERANCE)  # [-] segments per unit b_max L
# [joints] the work budget of one robot's segment joints ((segments + 1) per bending family of each
# flexible link): Pinocchio's model and data grow faster than linearly with them (measured on the
# paper arm: 258 joints, 128 segments per link, the finest of tests/test_model_theory.py, take
# about 1.3 s and 1.4 GB to build, 320 take 2.8 s and 2.4 GB, 400 did not fit in 8 GB); the
# shipped robots have 18-41, their converged plants 18-42
MAX_SEGMENT_JOINTS = 300


def default_segments(modes: Sequence[ModeSet]) -> int:
    """The default segment count of a link: the fewest that put every retained mode's frequency
    within :data:`FREQUENCY_TOLERANCE` of its converged value, ``N >= SEGMENTS_PER_BL b_max L``
    (the chain's error is about C (b_k L / N)^2, C <= 0.09), and at least :data:`DEFAULT_SEGMENTS`
    and one more than the modes (8 for one clamped-free mode, b_1 L = 1.875)."""
    bl = max(float(ms.beta[-1]) * ms.length for ms in modes)
    count = max(ms.count for ms in modes)
    return max(DEFAULT_SEGMENTS, count + 1, math.ceil(SEGMENTS_PER_BL * bl - 1e-9))


def check_segment_joints(links: dict[str, tuple[int, int]], budget: int | None = None) -> int:
    """The segment joints of the flexible links ``links`` (link -> (segments, bending families)):
    (segments + 1) per family, summed; a one-line :class:`ParameterError` naming each link's
    segments when they exceed ``budget`` (default :data:`MAX_SEGMENT_JOINTS`)."""
    limit = MAX_SEGMENT_JOINTS if budget is None else int(budget)
    total = sum((n + 1) * families for n, families in links.values())
    if total > limit:
        each = ", ".join(
            f"{link} {n} segments" + (f" x {families} bending families" if families > 1 else "")
            for link, (n, families) in links.items()
        )
        raise ParameterError(
            f"{each} is {total} segment joints, more than the budget of {limit} (max_segment_joints: the model's "
            "build time and memory grow faster than linearly with them): use fewer segments or modes, or raise "
            "max_segment_joints",
            name="max_segment_joints",
            value=total,
        )
    return total


def subtree_inertia(root: ET.Element, link: str, at: pin.SE3) -> pin.Inertia:
    """Spatial inertia of everything attached beyond ``link`` at zero joint angles, in the frame
    ``at`` (given in ``link``'s frame). The flexible data of other links is ignored (rigid)."""
    total = pin.Inertia.Zero()
    stack = [(c, origin_of(c)) for c in child_joints(root, link)]
    while stack:
        joint, placement = stack.pop()
        child = sub_element(joint, "child").get("link", "")
        total += (at.inverse() * placement).act(inertia_of(link_element(root, child)))
        stack.extend((c, placement * origin_of(c)) for c in child_joints(root, child))
    return total


def tip_body(root: ET.Element, link: str, geom: BeamGeometry, axis: NDArray[np.float64]) -> TipBody:
    """The outboard bodies as a tip body for bending about ``axis`` (straight arm, zero angles)."""
    tip = pin.SE3(np.eye(3), geom.direction * geom.length)
    inertia = subtree_inertia(root, link, tip)
    com_along = float(inertia.lever @ geom.direction)
    rot_about_tip = float(axis @ (inertia.inertia + inertia.mass * _skew2(inertia.lever)) @ axis)
    return TipBody(mass=inertia.mass, first_moment=inertia.mass * com_along, inertia=rot_about_tip)


def _skew2(c: NDArray[np.float64]) -> NDArray[np.float64]:
    """(c.c) I - c c^T: the parallel-axis term per unit mass."""
    return float(c @ c) * np.eye(3) - np.outer(c, c)


class ExpandedLink:
    """One flexible link after expansion; immutable (attributes cannot be set, arrays are
    read-only, the name lists are new lists on each access).

    Attributes:
        name: the link.
        spec: its :class:`FlexibleLink`.
        geometry: its :class:`BeamGeometry`.
        modes: one :class:`ModeSet` per bending family (a tuple).
        joints: virtual joint names, node-major then family order, length n_virtual.
        projection: theta = projection @ e [rad/m], shape (n_virtual, n_link_modes).
        stiffness: K of the link's modal coordinates [N/m], shape (n_link_modes, n_link_modes).
        coordinates: names of the link's modal coordinates, length n_link_modes.
    """

    __slots__ = ("_coordinates", "_frozen", "_joints", "geometry", "modes", "name", "projection", "spec", "stiffness")

    name: str
    spec: FlexibleLink
    geometry: BeamGeometry
    modes: tuple[ModeSet, ...]
    projection: NDArray[np.float64]
    stiffness: NDArray[np.float64]

    def __init__(
        self,
        name: str,
        spec: FlexibleLink,
        geometry: BeamGeometry,
        modes: Sequence[ModeSet],
        joints: Sequence[str],
        projection: NDArray[np.float64],
        stiffness: NDArray[np.float64],
        coordinates: Sequence[str],
    ) -> None:
        n_joints, n_modes = len(joints), len(coordinates)
        self.name, self.spec, self.geometry, self.modes = name, spec, geometry, tuple(modes)
        self._joints, self._coordinates = tuple(joints), tuple(coordinates)
        self.projection = _read_only_copy(projection, (n_joints, n_modes), name, "projection")
        self.stiffness = _read_only_copy(stiffness, (n_modes, n_modes), name, "stiffness")
        self._frozen = True

    @property
    def joints(self) -> list[str]:
        return list(self._joints)

    @property
    def segments(self) -> int:
        """The number of rigid segments the link was expanded into (explicit or default)."""
        return len(self._joints) // max(len(self.modes), 1) - 1

    @property
    def coordinates(self) -> list[str]:
        return list(self._coordinates)

    def __setattr__(self, name: str, value: object) -> None:
        if getattr(self, "_frozen", False):
            raise AttributeError(f"cannot set {name!r}: an ExpandedLink is immutable", name=name, obj=self)
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"cannot delete {name!r}: an ExpandedLink is immutable", name=name, obj=self)

    def __reduce__(self) -> tuple[object, ...]:
        args = (self.name, self.spec, self.geometry, self.modes, self._joints, self.projection, self.stiffness)
        return (ExpandedLink, (*args, self._coordinates))

    def __repr__(self) -> str:
        return f"ExpandedLink({self.name!r}, coordinates={self.coordinates})"


def _read_only_copy(value: object, shape: tuple[int, int], link: str, what: str) -> NDArray[np.float64]:
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise ParameterError(f"link {link!r}: {what} must have shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


def node_angles(modes: ModeSet, segments: int) -> NDArray[np.float64]:
    """The virtual joint angles per unit modal amplitude, shape (segments + 1, k) (see module)."""
    h = modes.length / segments
    x = np.linspace(0.0, modes.length, segments + 1)
    w = modes.evaluate(x, 0)
    slopes = np.diff(w, axis=0) / h
    theta = np.empty((segments + 1, modes.count))
    theta[0] = slopes[0]
    theta[1:segments] = np.diff(slopes, axis=0)
    theta[segments] = modes.evaluate(modes.length, 1)[0] - slopes[-1]
    return theta


def _slice_visuals(link_el: ET.Element, segments: list[ET.Element], geom: BeamGeometry) -> None:
    """Move box visuals lying along the beam onto the segments, one box piece per segment."""
    h = geom.length / len(segments)
    u = geom.direction
    for vis in list(link_el.findall("visual")):
        box = vis.find("geometry/box")
        o = origin_of(vis)
        if box is None or not np.allclose(o.rotation, np.eye(3), atol=1e-9):
            continue
        size = vector_of(box.get("size"))
        along = int(np.argmax(np.abs(u)))
        if abs(abs(u[along]) - 1.0) > 1e-9 or size[along] < 0.5 * geom.length:
            continue
        link_el.remove(vis)
        for seg in segments:
            piece = copy.deepcopy(vis)
            piece_size = size.copy()
            piece_size[along] = h
            sub_element(piece, "geometry/box").set("size", " ".join(repr(float(s)) for s in piece_size))
            centre = o.translation.copy()
            centre[along] = u[along] * (0.5 * h)
            set_origin(piece, pin.SE3(np.eye(3), centre))
            seg.append(piece)


def _spread_inertia(inertia: pin.Inertia, geom: BeamGeometry, n: int) -> list[pin.Inertia]:
    """Split the link inertia over n segments (in the link frame, at zero deflection)."""
    m, c, u, L = inertia.mass, inertia.lever, geom.direction, geom.length
    s = (np.arange(n) + 0.5) * L / n - 0.5 * L  # segment centres about the beam's mid-point
    transverse = np.eye(3) - np.outer(u, u)
    spread_unit = m * (L**2 / 12.0) * (1.0 - 1.0 / n**2)  # inertia of the spread per alpha^2
    alpha = 1.0
    if spread_unit > 0:
        # largest alpha keeping every segment's own inertia positive semi-definite: with I > 0,
        # I - mu T >= 0 iff mu <= 1 / lambda_max(I^-1 T) (T couples to the beam axis when the
        # link's principal axes are not aligned with the beam, e.g. a tilted beam)
        evals = np.linalg.eigvalsh(inertia.inertia - spread_unit * transverse)
        if evals.min() < 0:
            lam_i = np.linalg.eigvalsh(inertia.inertia)
            if lam_i.min() <= 1e-12 * max(lam_i.max(), 1e-300):
                alpha = 0.0
            else:
                mu = 1.0 / np.linalg.eigvals(np.linalg.solve(inertia.inertia, transverse)).real.max()
                alpha = math.sqrt(max(mu * (1.0 - 1e-9), 0.0) / spread_unit)
    own = (inertia.inertia - alpha**2 * spread_unit * transverse) / n
    return [pin.Inertia(m / n, c + alpha * sj * u, own) for sj in s]


def expand_tree(
    tree: ET.ElementTree[ET.Element],
    flexible: dict[str, FlexibleLink],
    *,
    reference: ET.ElementTree[ET.Element] | None = None,
    max_segment_joints: int | None = None,
) -> tuple[ET.ElementTree[ET.Element], list[ExpandedLink]]:
    """Expand every flexible link of ``tree`` (a parsed URDF); returns the rigid-segment URDF tree
    (no ``<flexible>`` elements, no mimic tags) and one :class:`ExpandedLink` per flexible link in
    file order of their links.

    Args:
        tree: the URDF to expand, possibly with joints locked (made ``fixed`` at a value,
            :func:`micromacro.model.frames.lock_joints`).
        flexible: flexible link -> its :class:`FlexibleLink`.
        reference: the same URDF before its joints were locked (``None``: ``tree`` itself). Each
            link's beam geometry (length [m], direction, bending axes) and tip body are read from
            it, so a link whose parent joint is locked keeps the bending axis of that joint and
            every link keeps the modes of the straight arm at zero joint angles: a locked robot's
            modal coordinates are the unlocked robot's (the beam's root is clamped either way).
            The segments hang from ``tree``'s link, i.e. from the parent at the locked value.
        max_segment_joints: the work budget of segment joints, (segments + 1) per bending family
            summed over the links (default :data:`MAX_SEGMENT_JOINTS`), checked before anything
            is built.

    Raises:
        ParameterError: an invalid flexible link, or more segment joints than the budget (one
            line naming the links, their segments and the budget; ``name`` "max_segment_joints").
    """
    src_root = (tree if reference is None else reference).getroot()  # geometry and tip bodies
    out: ET.ElementTree[ET.Element] = ET.ElementTree(copy.deepcopy(tree.getroot()))
    root = out.getroot()
    for el in root.findall(TAG):
        root.remove(el)
    expanded: list[ExpandedLink] = []
    order = [lk.get("name") for lk in src_root.findall("link")]
    plans = []  # each link's geometry, modes and segment count: the work, known before it is done
    for name in [n for n in order if n in flexible]:
        spec = flexible[name]
        spec.validate(name)
        geom = beam_geometry(src_root, name, spec)
        rho = inertia_of(link_element(root, name)).mass / geom.length
        modes: list[ModeSet] = []
        for axis, _ in geom.families:
            body = tip_body(src_root, name, geom, axis) if spec.shape == "clamped-mass" else None
            modes.append(mode_set(spec.shape, spec.modes, geom.length, rho, body, link=name))
        n_seg = spec.segments if spec.segments is not None else default_segments(modes)
        plans.append((name, spec, geom, modes, n_seg))
    check_segment_joints({name: (n_seg, len(geom.families)) for name, _, geom, _, n_seg in plans}, max_segment_joints)
    for name, spec, geom, modes, n_seg in plans:
        link_el = link_element(root, name)
        inertia = inertia_of(link_el)
        joints: list[str] = []
        h = geom.length / n_seg
        # links and joints of the chain: name -> seg0 -> ... -> seg(N-1) -> tip, with one
        # intermediate node link per extra family at each node
        pieces = _spread_inertia(inertia, geom, n_seg)
        for old in link_el.findall("inertial"):
            link_el.remove(old)
        segments: list[ET.Element] = []
        prev, n_fam = name, len(geom.families)
        for j in range(n_seg + 1):
            for f, (axis, _) in enumerate(geom.families):
                last = f == n_fam - 1
                child = (f"{name}__seg{j}" if j < n_seg else f"{name}__tip") if last else f"{name}__node{j}f{f}"
                lk = ET.SubElement(root, "link", name=child)
                if last and j < n_seg:
                    segments.append(lk)
                    seg_frame = pin.SE3(np.eye(3), geom.direction * (j * h))
                    set_inertial(lk, seg_frame.actInv(pieces[j]))
                jn = ET.SubElement(
                    root, "joint", name=f"{name}__flex{j}" + ("" if f == 0 else f"f{f}"), type="revolute"
                )
                ET.SubElement(jn, "parent", link=prev)
                ET.SubElement(jn, "child", link=child)
                offset = geom.direction * (h if (j > 0 and f == 0) else 0.0)
                ET.SubElement(jn, "origin", xyz=" ".join(repr(float(v)) for v in offset), rpy="0 0 0")
                ET.SubElement(jn, "axis", xyz=" ".join(repr(float(v)) for v in axis))
                ET.SubElement(jn, "limit", lower=f"-{_BIG_LIMIT}", upper=_BIG_LIMIT, effort="0", velocity="0")
                joints.append(jn.get("name", ""))
                prev = child
        # the joint list above is node-major; reorder the projection accordingly
        _slice_visuals(link_el, segments, geom)
        for cj in child_joints(root, name):
            if cj.get("name", "").startswith(f"{name}__flex"):
                continue
            placement = origin_of(cj)
            along = float(placement.translation @ geom.direction)
            if along >= geom.length - LENGTH_TOL:
                parent, shift = f"{name}__tip", geom.length
            else:
                k = min(max(int(along // h), 0), n_seg - 1)
                parent, shift = f"{name}__seg{k}", k * h
            sub_element(cj, "parent").set("link", parent)
            set_origin(cj, pin.SE3(np.eye(3), -geom.direction * shift) * placement)
        # projection theta = T e, rows in ``joints`` order (node-major, family-minor)
        k = spec.modes
        t = np.zeros((len(joints), k * n_fam))
        for f, ms in enumerate(modes):
            t[f::n_fam, f * k : (f + 1) * k] = node_angles(ms, n_seg)
        blocks = [ei * ms.curvature_gram() for (_, ei), ms in zip(geom.families, modes, strict=True)]
        suffix = ["", "b"]
        expanded.append(
            ExpandedLink(
                name=name,
                spec=spec,
                geometry=geom,
                modes=tuple(modes),
                joints=tuple(joints),
                projection=t,
                stiffness=_block_diag(blocks),
                coordinates=tuple(f"{name}:mode{i + 1}{suffix[f]}" for f in range(n_fam) for i in range(k)),
            )
        )
    return out, expanded


def _block_diag(blocks: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        out[i : i + b.shape[0], i : i + b.shape[0]] = b
        i += b.shape[0]
    return out


def with_mimic(tree: ET.ElementTree[ET.Element], links: Sequence[ExpandedLink]) -> ET.ElementTree[ET.Element]:
    """A copy of an expanded tree for inspection: for a link with one mode and one bending family,
    every virtual joint mimics the first (``<mimic multiplier>``); otherwise the projection is
    written as a ``<flexible_projection>`` element (URDF mimic cannot express it)."""
    out: ET.ElementTree[ET.Element] = ET.ElementTree(copy.deepcopy(tree.getroot()))
    root = out.getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for info in links:
        if info.projection.shape[1] == 1:
            t = info.projection[:, 0]
            lead = info.joints[0]
            for name, ratio in zip(info.joints[1:], t[1:] / t[0], strict=True):
                ET.SubElement(joints[name], "mimic", joint=lead, multiplier=repr(float(ratio)), offset="0")
            note = ET.SubElement(root, "flexible_projection", link=info.name, coordinate=info.coordinates[0])
            note.set("lead_joint_per_unit_amplitude", repr(float(t[0])))
        else:
            note = ET.SubElement(root, "flexible_projection", link=info.name)
            note.set("coordinates", " ".join(info.coordinates))
            note.set("joints", " ".join(info.joints))
            note.text = " ".join(repr(float(v)) for v in info.projection.ravel())
    return out
