"""The steps that build a :class:`~micromacro.model.robot.FlexibleRobot` from a URDF tree.

Each is a plain function of the tree and the load options, in the order the robot's constructor
calls them: the joints locked (:func:`locks`), the base (:func:`resolve_base`), the mode
settings checked (:func:`check_structure`), the expanded rigid-segment model on Pinocchio
(:func:`expanded_model`), gravity (:func:`set_gravity`), the rotor inertias
(:func:`set_armature`), the projection q_full = P q and the stiffness K of eq. (1)
(:func:`projection_matrix`, :func:`stiffness_matrix`), the actuation B (:func:`actuation`), the
modal damping D (:func:`modal_damping`) and the plant's sensors (:func:`sensor_options`); and,
for :func:`~micromacro.model.robot.load_robot`, the tree read from a file or an
example-robot-data name (:func:`read_tree`).
"""

from __future__ import annotations

import copy
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import NDArray

from ..exceptions import LinkNotFound, ParameterError, URDFError
from ..validate import as_bool, as_float_map
from .base import BaseOptions, BaseSpec, actuated_base_joints, attach_base, base_spec, is_planar, translation_joints
from .expand import ExpandedLink, expand_tree
from .frames import gripper_joints
from .measurement import check_kind, check_stations
from .modes import SHAPES
from .urdf import BASE_TAG, FlexibleLink, parse_urdf, read_actuators, read_floating_base, tree_bytes

Array = NDArray[np.float64]
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2] when the URDF has no <gravity> element


BaseOption = Literal["base", "base_mass", "base_inertia", "base_actuators", "falling"]
BASE_OPTIONS: tuple[BaseOption, ...] = get_args(BaseOption)  # the keys of BaseOptions


class RobotOptions(BaseOptions, total=False):
    """The load options that rebuild a :class:`~micromacro.model.robot.FlexibleRobot` (its
    ``options``, the constructor's keyword arguments of the same names): ``locked_joints`` [rad
    or m], ``armature`` [kg m^2], ``actuation`` B of eq. (1) as nested lists, ``strain_stations``
    [m]; the base's (:class:`~micromacro.model.base.BaseOptions`)."""

    gravity: bool
    modes: int | None
    shape: str | None
    segments: int | None
    rigid: bool
    locked_joints: Mapping[str, float]
    lock_grippers: bool
    max_segment_joints: int
    armature: Mapping[str, float]
    actuation: Array | Sequence[Sequence[float]]
    elastic_measurement: str | None
    strain_stations: Mapping[str, Sequence[float]] | None


def resolve_base(
    tree: ET.ElementTree[ET.Element],
    path: str | None,
    base: str | None,
    base_mass: object,
    base_inertia: object,
    base_actuators: object,
    falling: object,
) -> tuple[BaseSpec, bool]:
    """(the checked base, whether the URDF carries a ``<floating_base>``): the arguments when
    ``base`` is given; else the element (``base_mass``, ``base_inertia``, ``base_actuators``
    given override its attributes), else a fixed base.

    Raises:
        URDFError: a malformed element, or one whose values :func:`base_spec` refuses (its
            message, naming the element).
        ParameterError: bad arguments.
    """
    carried = read_floating_base(tree)
    falls = as_bool(falling, "falling")
    if base is not None or not carried:
        spec = base_spec("fixed" if base is None else base, base_mass, base_inertia, base_actuators, falls)
        return spec, bool(carried)
    given = {"base_mass": base_mass, "base_inertia": base_inertia, "base_actuators": base_actuators}
    merged = {**carried, **{k: v for k, v in given.items() if v is not None}}
    kind = str(merged["base"])  # the element's type attribute (read_floating_base requires it)
    try:
        return base_spec(
            kind, merged.get("base_mass"), merged.get("base_inertia"), merged.get("base_actuators"), falls
        ), True
    except ParameterError as e:
        raise URDFError(f"<{BASE_TAG}> of {path or 'the URDF'}: {e}") from None


def check_armature(value: object, where: str) -> dict[str, float]:
    """``value`` as joint -> finite rotor inertia >= 0 [kg m^2] (:class:`ParameterError` otherwise)."""
    return as_float_map(value, where, lo=0.0, unit="[kg m^2]")


def add_end_effector(tree: ET.ElementTree[ET.Element], spec: Mapping[str, object]) -> str:
    """Add the frame ``{"link", "xyz", "name"}`` of ``load_robot(end_effector=...)``; its name."""
    from ..validate import as_floats
    from .frames import add_fixed_frame

    unknown = sorted(set(spec) - {"link", "xyz", "name"})
    if unknown or "link" not in spec:
        raise ParameterError(
            f"end_effector as a new frame is {{link = LINK, xyz = [x, y, z], name = NAME}} (name optional), "
            f"got {dict(spec)!r}",
            name="end_effector",
        )
    name = str(spec.get("name", "end_effector"))
    xyz = as_floats(spec.get("xyz", (0.0, 0.0, 0.0)), "end_effector xyz", length=3, unit="[m]")
    add_fixed_frame(tree, name, str(spec["link"]), (xyz[0], xyz[1], xyz[2]))
    return name


def locks(
    tree: ET.ElementTree[ET.Element], locked_joints: Mapping[str, float] | None, lock_grippers: bool
) -> tuple[dict[str, float], list[str]]:
    """(joint -> locked value, the gripper joints locked by default): ``locked_joints`` plus, with
    ``lock_grippers``, every gripper joint not named there at 0 clipped into its limits."""
    from .frames import default_lock_value, movable_joints

    locked = {} if locked_joints is None else dict(as_float_map(locked_joints, "locked_joints"))
    by_default: list[str] = []
    if lock_grippers:
        joints = {j.get("name", ""): j for j in movable_joints(tree.getroot())}
        for name in gripper_joints(tree.getroot()):
            mimic = joints[name].find("mimic")
            if name in locked or (mimic is not None and mimic.get("joint") in locked):
                continue
            if mimic is not None and mimic.get("joint") in joints:
                continue  # locked with the joint it mimics
            locked[name] = default_lock_value(joints[name])
            by_default.append(name)
    return locked, by_default


def gravity_of(root: ET.Element) -> tuple[float, float, float]:
    el = root.find("gravity")
    if el is None:
        return DEFAULT_GRAVITY
    try:
        g = tuple(float(v) for v in el.get("xyz", "").split())
    except ValueError:
        g = ()
    if len(g) != 3:
        raise URDFError(f"<gravity xyz={el.get('xyz')!r}> must hold three numbers [m/s^2]")
    return g


def build_model(tree: ET.ElementTree[ET.Element], path: str | None) -> Any:
    """Pinocchio's model of the expanded ``tree`` (a URDFError naming the file when it cannot)."""
    xml = tree_bytes(copy.deepcopy(tree)).decode()
    try:
        return pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as e:
        raise URDFError(f"Pinocchio cannot build {path or 'the URDF'}: {e}") from None


def continuous_to_revolute(root: ET.Element) -> None:
    """Pinocchio models a continuous joint with (cos, sin); we need one angle per joint."""
    for j in root.findall("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            limit = j.find("limit")
            if limit is None:
                ET.SubElement(j, "limit", lower="-1e3", upper="1e3", effort="0", velocity="0")
            else:
                limit.set("lower", "-1e3")
                limit.set("upper", "1e3")


def check_structure(modes: int | None, shape: str | None, segments: int | None) -> None:
    """The load overrides of every flexible link's discretisation (:class:`ParameterError`
    naming the valid values)."""
    if shape is not None and shape not in SHAPES:
        raise ParameterError(f"unknown mode shape {shape!r}; valid shapes: {', '.join(SHAPES)}")
    if modes is not None and (not isinstance(modes, int) or modes < 1):
        raise ParameterError(f"modes must be an integer >= 1, got {modes}")
    if segments is not None and (not isinstance(segments, int) or segments < 1):
        raise ParameterError(f"segments must be an integer >= 1, got {segments}")


def expanded_model(
    tree: ET.ElementTree[ET.Element],
    flexible: dict[str, FlexibleLink],
    unlocked: ET.ElementTree[ET.Element],
    max_segment_joints: int | None,
    base: BaseSpec,
    path: str | None,
) -> tuple[ET.ElementTree[ET.Element], tuple[ExpandedLink, ...], Any, tuple[str, ...]]:
    """(the expanded tree, its flexible links, Pinocchio's model of it, the base's joints): the
    flexible links as rigid segments (:func:`~micromacro.model.expand.expand_tree`, the modes of
    ``unlocked``), continuous joints as revolute ones, a floating base's joints ahead of the arm's
    (:mod:`micromacro.model.base`). :class:`URDFError` for a joint of more than one coordinate."""
    expanded_tree, links = expand_tree(tree, flexible, reference=unlocked, max_segment_joints=max_segment_joints)
    for el in expanded_tree.getroot().findall(BASE_TAG):  # the expanded file has the base's joints instead
        expanded_tree.getroot().remove(el)
    continuous_to_revolute(expanded_tree.getroot())
    model = build_model(expanded_tree, path)
    base_joints: tuple[str, ...] = ()
    if base.floating:  # the root floats: base joints ahead of the arm's (model/base.py)
        expanded_tree, base_joints = attach_base(expanded_tree, base, is_planar(model))
        model = build_model(expanded_tree, path)
    for j in model.joints[1:]:
        if j.nq != 1 or j.nv != 1:
            name = model.names[j.id]
            raise URDFError(
                f"joint {name!r} has {j.nq} configuration coordinates; "
                "only revolute, continuous and prismatic joints are supported"
            )
    return expanded_tree, tuple(links), model, base_joints


def set_gravity(
    model: Any, tree: ET.ElementTree[ET.Element], base: BaseSpec, base_joints: tuple[str, ...], gravity: bool
) -> None:
    """Pinocchio's gravity of ``model``: the URDF's ``<gravity>`` (:func:`gravity_of`), or zero
    without ``gravity``. :class:`ParameterError` for gravity on a floating base that nothing holds
    up (unless the base is ``falling``)."""
    g = gravity_of(tree.getroot())
    held = set(translation_joints(base_joints)) <= set(actuated_base_joints(base, base_joints))
    if base.floating and gravity and any(g) and not held and not base.falling:
        raise ParameterError(
            f"gravity with a {base.kind} base: nothing holds the base up, so the whole arm falls at "
            f"{float(np.linalg.norm(g)):g} m/s^2; set gravity = false (on orbit), "
            "or falling = true to simulate the fall",
            name="gravity",
        )
    model.gravity.linear = np.asarray(g if gravity else (0.0, 0.0, 0.0), dtype=float)


def set_armature(
    model: Any, tree: ET.ElementTree[ET.Element], armature: Mapping[str, float] | None, rigid_joints: Sequence[str]
) -> dict[str, float]:
    """Each rigid joint's rotor inertia reflected to the joint side [kg m^2] (the URDF's
    ``<actuator>`` elements, overridden by ``armature``; 0 when none) into Pinocchio's
    ``model.armature``, returned by joint. :class:`LinkNotFound` for a joint that is not rigid."""
    rotor = read_actuators(tree)
    if armature is not None:
        rotor.update(check_armature(armature, "armature"))
    rotor = check_armature(rotor, "<actuator> rotor_inertia")
    for name, value in rotor.items():
        if name not in rigid_joints:
            raise LinkNotFound(name, list(rigid_joints), what="actuated joint")
        model.armature[model.idx_vs[model.getJointId(name)]] = value
    return {name: float(rotor.get(name, 0.0)) for name in rigid_joints}


def projection_matrix(
    model: Any, rigid_joints: Sequence[str], links: Sequence[ExpandedLink]
) -> tuple[Array, dict[str, slice]]:
    """(P (model.nq, n): q_full = P q, each flexible link -> the slice of its modal coordinates
    in q): a rigid joint's column has a 1 at its joint, a mode's column its shape's values at
    the link's segment joints (eq. 1)."""
    n_rigid = len(rigid_joints)
    p = np.zeros((model.nq, n_rigid + sum(info.projection.shape[1] for info in links)))
    for i, name in enumerate(rigid_joints):
        p[model.idx_qs[model.getJointId(name)], i] = 1.0
    col = n_rigid
    slices: dict[str, slice] = {}
    for info in links:
        k = info.projection.shape[1]
        rows = [model.idx_qs[model.getJointId(n)] for n in info.joints]
        p[rows, col : col + k] = info.projection
        slices[info.name] = slice(col, col + k)
        col += k
    return p, slices


def stiffness_matrix(links: Sequence[ExpandedLink], slices: Mapping[str, slice], nq: int) -> Array:
    """K (nq, nq) of eq. (1): each flexible link's modal stiffness on its coordinates [N m, N/m]."""
    k = np.zeros((nq, nq))
    for info in links:
        s = slices[info.name]
        k[s, s] = info.stiffness
    return k


def actuation(
    names: Sequence[str],
    rigid_joints: Sequence[str],
    actuated: Sequence[str],
    given: object,
) -> Array:
    """B (nq, m) of eq. (1): ``given`` when not None (checked: finite, one row per coordinate of
    ``names``), else one column per joint of ``actuated`` (the rigid joints but a free-floating
    base's), B = [I; 0] on them."""
    nq, n_rigid = len(names), len(rigid_joints)
    if given is None:
        b = np.vstack([np.eye(n_rigid), np.zeros((nq - n_rigid, n_rigid))])
        return b[:, [list(rigid_joints).index(j) for j in actuated]]
    b = np.array(given, dtype=float)
    if b.ndim != 2 or b.shape[0] != nq or not np.all(np.isfinite(b)):
        raise ParameterError(
            f"the actuation matrix B must be a finite ({nq}, m) array (one row per coordinate "
            f"{list(names)}), got shape {b.shape}"
        )
    return b


def modal_damping(
    links: Sequence[ExpandedLink], slices: Mapping[str, slice], n_rigid: int, stiffness: Array, m: Array
) -> Array:
    """D (nq, nq) from each link's modal damping ratio: D_LL = M_LL Phi diag(2 zeta w) Phi^T M_LL,
    (Phi, w) the link's locked modes at the configuration of ``m`` (others locked too); ``m``
    is the elastic block of M there [kg], shape (n_elastic, n_elastic); ``stiffness`` K (nq, nq)."""
    nq = stiffness.shape[0]
    d = np.zeros((nq, nq))
    for info in links:
        s = slices[info.name]
        if info.spec.damping == 0.0:
            continue
        e = slice(s.start - n_rigid, s.stop - n_rigid)
        mll, kll = m[e, e], stiffness[s, s]
        w2, phi = scipy.linalg.eigh(kll, mll)
        mp = mll @ phi
        d[s, s] = mp @ np.diag(2.0 * info.spec.damping * np.sqrt(w2)) @ mp.T
    return d


def sensor_options(
    options: RobotOptions,
    links: Sequence[ExpandedLink],
    elastic_measurement: str | None,
    strain_stations: Mapping[str, Sequence[float]] | None,
) -> None:
    """The sensors of the robot as a plant (:mod:`micromacro.model.measurement`), checked, into
    ``options`` when either is given."""
    kind = check_kind(elastic_measurement)
    lengths = {info.name: info.geometry.length for info in links}
    stations = {k: list(v) for k, v in check_stations(strain_stations, lengths).items()} or None
    if elastic_measurement is not None or strain_stations is not None:
        options["elastic_measurement"] = kind
        options["strain_stations"] = stations


def read_tree(
    path: str | os.PathLike[str], end_effector: str | Mapping[str, object] | None
) -> tuple[ET.ElementTree[ET.Element], str, str | None]:
    """(the URDF tree, its resolved path, the end-effector frame's name) for
    :func:`~micromacro.model.robot.load_robot`: ``path`` a file or ``example-robot-data:<name>``,
    its mesh filenames made absolute, an end-effector frame given as a table added to the tree."""
    text = str(path)
    if text.startswith("example-robot-data:"):
        from .example_robots import example_robot_urdf

        text = str(example_robot_urdf(text.split(":", 1)[1]))
    tree = parse_urdf(text)
    from .example_robots import resolve_mesh_paths

    resolve_mesh_paths(tree, Path(text).resolve().parent)  # package:// and relative meshes -> files
    if isinstance(end_effector, Mapping):
        end_effector = add_end_effector(tree, end_effector)
    return tree, str(Path(text).resolve()), end_effector
