"""FlexibleRobot: the assumed-mode robot built on Pinocchio's rigid-segment model.

Coordinates ``q = [theta; e]``: the rigid joint angles in chain order, then the modal amplitudes
of the flexible links (``"<link>:mode<k>"``). Pinocchio sees the expanded rigid-segment model
(``q_full = P q``, a constant projection, see :mod:`micromacro.model.expand`), so

    M(q) = P^T M_full(P q) P,   h(q, q') = P^T rnea(P q, P q', 0) + K e + D e'      (eq. 1)

M_full and rnea come from Pinocchio's CRBA and RNEA; K and D are the library's. A rigid joint's
rotor inertia (``armature``, reflected to the joint side) is Pinocchio's ``model.armature`` at
that joint: CRBA adds it to M_full's diagonal, RNEA and ABA account for it. The robot is
immutable; the Pinocchio ``Data`` its passes write into is a separate
:class:`~micromacro.model.workspace.Workspace` (one per thread).
"""

from __future__ import annotations

import copy
import os
import threading
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import LinkNotFound, ParameterError, URDFError
from ..validate import as_bool, as_float_map, as_int
from .assembly import (
    DEFAULT_GRAVITY,
    RobotOptions,
    check_armature,
    check_structure,
    expanded_model,
    locks,
    modal_damping,
    projection_matrix,
    read_tree,
    resolve_base,
    sensor_options,
    set_armature,
    set_gravity,
    stiffness_matrix,
)
from .assembly import actuation as assemble_actuation
from .base import BaseSpec, actuated_base_joints
from .copies import CONVERGED_STRUCTURE, RobotCopies
from .dynamics import DynamicsTerms, RobotDynamics
from .expand import with_mimic
from .frames import default_end_effector, gripper_joints, lock_joints
from .geometry import check_graph, inertia_of
from .projection import csc
from .urdf import (
    FlexibleLink,
    override,
    read_flexible,
    tree_bytes,
)

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_WORLD = pin.Convention.WORLD  # CRBA in the world convention also leaves oMi and the joint Jacobians data.J


@dataclass(frozen=True)
class _Source:
    tree: ET.ElementTree[ET.Element]
    path: str | None


_HOW_TO_CHANGE = (
    "a FlexibleRobot is immutable after construction; build a changed copy with "
    "robot.with_parameters(...), robot.with_actuation(B) or robot.rigid()"
)
_NOT_STATE = ("_local", "_rigid_lock", "_rigid_cache")  # workspaces, lock, cache: made anew on unpickling


def _read_only(a: Array) -> Array:
    a.setflags(write=False)
    return a


class FlexibleRobot(RobotDynamics, RobotCopies):
    """A robot whose flexible links are described by assumed modes.

    Build one with :func:`load_robot`. The model (geometry, inertia, modes, P, K, D, B, names,
    options) is fixed at construction: assigning or deleting any attribute afterwards raises
    ``AttributeError`` (use :meth:`with_parameters`, :meth:`with_actuation` or :meth:`rigid` for
    a changed robot), its arrays are read-only, ``flexible`` and ``elastic_slices`` are read-only
    mappings, ``links`` a tuple, and the name lists are new lists on each access. The one write
    after construction is the cache of :meth:`rigid`, set once under a lock.

    Pinocchio's ``Data`` lives in a separate, mutable :class:`~micromacro.model.workspace.Workspace`:
    :meth:`workspace` makes a new one for a caller that runs its own passes; the query methods
    (:meth:`mass_matrix`, :meth:`dynamics_terms`, ...) use one per calling thread, created on first
    use, so one robot may be queried from several threads at once. (``robot.model``, Pinocchio's
    model, is shared: treat it as read-only.)
    """

    model: Any
    projection: Array
    stiffness_matrix: Array
    damping_matrix: Array
    actuation_matrix: Array
    gravity_enabled: bool
    n_rigid: int
    n_elastic: int
    nq: int
    end_effector_frame: str
    base: BaseSpec

    def __init__(
        self,
        tree: ET.ElementTree[ET.Element],
        *,
        path: str | None = None,
        gravity: bool = True,
        modes: int | None = None,
        shape: str | None = None,
        segments: int | None = None,
        rigid: bool = False,
        end_effector: str | None = None,
        actuation: Array | Sequence[Sequence[float]] | None = None,
        armature: Mapping[str, float] | None = None,
        elastic_measurement: str | None = None,
        strain_stations: Mapping[str, Sequence[float]] | None = None,
        locked_joints: Mapping[str, float] | None = None,
        lock_grippers: bool = True,
        max_segment_joints: int | None = None,
        base: str | None = None,
        base_mass: float | None = None,
        base_inertia: float | Sequence[float] | None = None,
        base_actuators: str | Sequence[str] | None = None,
        falling: bool = False,
    ) -> None:
        check_graph(tree, path)  # parse_urdf checked a file; a tree built in memory is checked here
        self._source = _Source(copy.deepcopy(tree), path)
        self._source_xml: str | None = None
        gravity = as_bool(gravity, "gravity")
        options = RobotOptions(gravity=gravity, modes=modes, shape=shape, segments=segments, rigid=rigid)
        locked, by_default = locks(tree, locked_joints, as_bool(lock_grippers, "lock_grippers"))
        if locked_joints is not None:
            options["locked_joints"] = dict(as_float_map(locked_joints, "locked_joints"))
        if not lock_grippers:
            options["lock_grippers"] = False
        if max_segment_joints is not None:  # kept with the options: a copy may need the raised budget too
            options["max_segment_joints"] = max_segment_joints = as_int(max_segment_joints, "max_segment_joints", lo=1)
        base_kind, carried = resolve_base(tree, path, base, base_mass, base_inertia, base_actuators, falling)
        options.update(base_kind.options())
        if carried and not base_kind.floating:
            options["base"] = "fixed"  # the copies too: the URDF's <floating_base> overridden
        self.base = base_kind
        self._locked = locked
        self._locked_by_default = by_default
        grippers = gripper_joints(tree.getroot())
        unlocked = tree  # the modes' reference: a flexible link on a locked joint is clamped to its parent
        if locked:
            tree = copy.deepcopy(tree)
            self._locked = lock_joints(tree, locked)  # Pinocchio's buildReducedModel, on the URDF
            explicit = set(locked_joints or {})
            self._locked_by_default = [n for n in self._locked if n not in explicit]  # with their mimics
        check_structure(modes, shape, segments)
        flexible = {} if rigid else read_flexible(tree)
        flexible = {k: override(v, modes=modes, shape=shape, segments=segments) for k, v in flexible.items()}
        self._flexible: dict[str, FlexibleLink] = flexible
        self._expanded_tree, self.links, model, self._base_joints = expanded_model(
            tree, flexible, unlocked, max_segment_joints, base_kind, path
        )
        set_gravity(model, tree, base_kind, self._base_joints, gravity)
        self.gravity_enabled = bool(gravity)
        self.model = model
        self._local = threading.local()  # this thread's Workspace, created on first use
        self._rigid_lock = threading.Lock()
        virtual = {name for info in self.links for name in info.joints}
        self._rigid_joints = rigid_joints = tuple(n for n in list(model.names)[1:] if n not in virtual)
        if armature is not None:
            options["armature"] = dict(check_armature(armature, "armature"))
        self._armature = set_armature(model, tree, armature, rigid_joints)
        p, self._elastic_slices = projection_matrix(model, rigid_joints, self.links)  # q_full = P q (1)
        self.n_rigid, self.nq = len(rigid_joints), p.shape[1]
        self.n_elastic = self.nq - self.n_rigid
        self._coordinate_names = rigid_joints + tuple(c for info in self.links for c in info.coordinates)
        self.projection = _read_only(p)
        self._csc = csc(p)  # P by columns, for M = P^T M_full P and P^T h_full (1); private, never handed out
        self.stiffness_matrix = _read_only(stiffness_matrix(self.links, self._elastic_slices, self.nq))
        actuated_base = actuated_base_joints(base_kind, self._base_joints)
        actuated = [j for j in rigid_joints if j not in self._base_joints or j in actuated_base]
        b = assemble_actuation(self._coordinate_names, rigid_joints, actuated, actuation)
        if actuation is not None:
            options["actuation"] = b.tolist()
        self.actuation_matrix = _read_only(b)
        self._options = options
        self._actuator_names = tuple(actuated) if b.shape[1] == len(actuated) else rigid_joints
        frames = [f.name for f in model.frames]
        self.end_effector_frame = end_effector or default_end_effector(frames, tree.getroot(), grippers)
        self._frame_id = self.frame_id(self.end_effector_frame)
        m_elastic = self._damping_mass(unlocked, locked_joints, as_bool(lock_grippers, "lock_grippers"))
        damping = modal_damping(self.links, self._elastic_slices, self.n_rigid, self.stiffness_matrix, m_elastic)
        self.damping_matrix = _read_only(damping)
        self._kd = _read_only(np.hstack([self.stiffness_matrix, self.damping_matrix]))  # [K D] of (1)
        sensor_options(options, self.links, elastic_measurement, strain_stations)  # this robot as a plant
        object.__setattr__(self, "_frozen", True)

    # ------------------------------------------------------------------ immutability
    def __setattr__(self, name: str, value: object) -> None:
        if "_frozen" in self.__dict__:
            raise AttributeError(f"cannot set {name!r}: {_HOW_TO_CHANGE}", name=name, obj=self)
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"cannot delete {name!r}: {_HOW_TO_CHANGE}", name=name, obj=self)

    def __getstate__(self) -> dict[str, object]:
        """Pickling / deepcopy: everything but the per-thread workspaces, the lock and the cache."""
        return {k: v for k, v in self.__dict__.items() if k not in _NOT_STATE}

    def __setstate__(self, state: dict[str, object]) -> None:
        for k, v in state.items():
            if isinstance(v, np.ndarray):
                v = _read_only(v)  # a deep copy of a read-only array is writable
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_local", threading.local())
        object.__setattr__(self, "_rigid_lock", threading.Lock())

    # ------------------------------------------------------------------ helpers
    @property
    def name(self) -> str:
        return self._source.tree.getroot().get("name", "robot")

    @property
    def source_path(self) -> str | None:
        return self._source.path

    @property
    def source_xml(self) -> str:
        xml = self._source_xml
        if xml is None:  # the source tree is never modified: serialised once
            xml = tree_bytes(copy.deepcopy(self._source.tree)).decode()
            object.__setattr__(self, "_source_xml", xml)
        return xml

    @property
    def options(self) -> RobotOptions:
        """The load options that rebuild this robot (a copy: gravity, modes, shape, segments,
        rigid, actuation when B is not the default, armature when given as an argument,
        locked_joints when given, lock_grippers when false, max_segment_joints when given)."""
        return copy.deepcopy(self._options)

    @property
    def locked_joints(self) -> Mapping[str, float]:
        """Joint -> the value it is locked at [rad or m] (made ``fixed`` there, as Pinocchio's
        ``buildReducedModel`` does): the ``locked_joints`` argument and the gripper joints locked
        by default, read-only."""
        return MappingProxyType(self._locked)

    @property
    def locked_by_default(self) -> list[str]:
        """The gripper joints locked by default (``lock_grippers=True``, not named in
        ``locked_joints``), a new list."""
        return list(self._locked_by_default)

    @property
    def armature(self) -> Mapping[str, float]:
        """Rigid joint -> its rotor inertia reflected to the joint side [kg m^2] (the URDF's
        ``<actuator>`` elements, overridden by the ``armature`` argument; 0 when none), read-only."""
        return MappingProxyType(self._armature)

    @property
    def flexible(self) -> Mapping[str, FlexibleLink]:
        """Flexible link -> its :class:`FlexibleLink` (with the load overrides), read-only."""
        return MappingProxyType(self._flexible)

    @property
    def elastic_slices(self) -> Mapping[str, slice]:
        """Flexible link -> the slice of its modal coordinates in ``q``, read-only."""
        return MappingProxyType(self._elastic_slices)

    @property
    def rigid_joints(self) -> list[str]:
        """The rigid (URDF) joints in chain order: the first ``n_rigid`` coordinates (a new list)."""
        return list(self._rigid_joints)

    @property
    def base_joints(self) -> list[str]:
        """The floating base's coordinates (the first ones of ``q``, :mod:`micromacro.model.base`):
        ``base_x``, ``base_y`` [m], ``base_theta`` [rad] for a planar arm, six for a spatial one,
        none for a fixed base (a new list)."""
        return list(self._base_joints)

    @property
    def arm_joints(self) -> list[str]:
        """The rigid joints that are not the base's (a new list)."""
        return [j for j in self._rigid_joints if j not in self._base_joints]

    @property
    def coordinate_names(self) -> list[str]:
        """Names of the ``nq`` coordinates: joints, then ``"<link>:mode<k>"`` (a new list)."""
        return list(self._coordinate_names)

    @property
    def actuator_names(self) -> list[str]:
        """Names of the columns of B (a new list)."""
        return list(self._actuator_names)

    def source_tree(self) -> ET.ElementTree[ET.Element]:
        """The URDF tree this robot was built from, before its locks and expansion (a copy: edit
        it freely); its changed copies (:class:`~micromacro.model.copies.RobotCopies`) start here."""
        return copy.deepcopy(self._source.tree)

    def expanded_tree(self) -> ET.ElementTree[ET.Element]:
        """The expanded rigid-segment URDF tree (a copy: edit it freely)."""
        return copy.deepcopy(self._expanded_tree)

    def _damping_mass(
        self, unlocked: ET.ElementTree[ET.Element], locked_joints: Mapping[str, float] | None, lock_grippers: bool
    ) -> Array:
        """The elastic block of M [kg] the modal damping is set at, shape (n_elastic, n_elastic):
        M at the neutral configuration (zero joint angles, zero deflection) of the robot without
        its ``locked_joints``, so that locking a joint leaves D unchanged (the same beams, the same
        material damping). When that robot cannot be built (a locked joint Pinocchio cannot
        model), or nothing is locked or damped, this robot's own neutral configuration."""
        s = self.elastic_index
        if locked_joints and any(info.spec.damping for info in self.links):
            o = self._options
            try:
                free = FlexibleRobot(
                    unlocked,
                    gravity=False,
                    lock_grippers=lock_grippers,
                    modes=o.get("modes"),
                    shape=o.get("shape"),
                    segments=o.get("segments"),
                    max_segment_joints=o.get("max_segment_joints"),
                )
            except (URDFError, ParameterError):
                free = None
            if free is not None and free.coordinate_names[free.n_rigid :] == self.coordinate_names[s]:
                e = free.elastic_index
                return free.mass_matrix(free.neutral())[e, e]
        return self.mass_matrix(self.neutral())[s, s]

    def expanded_urdf(self, mimic: bool = True) -> str:
        """The expanded rigid-segment URDF as text (with mimic tags where they can express the
        projection, see :func:`micromacro.model.expand.with_mimic`)."""
        tree = with_mimic(self._expanded_tree, self.links) if mimic else self._expanded_tree
        return tree_bytes(copy.deepcopy(tree)).decode()

    def rigid(self) -> FlexibleRobot:
        """The same robot with every link rigid (Pinocchio's rigid model of the same URDF); built
        on the first call and shared by every later call (it is immutable too). The cache is the
        one attribute written after construction: set once, under a lock, so two threads asking
        at once get the same robot."""
        cached = self.__dict__.get("_rigid_cache")
        if cached is None:
            with self._rigid_lock:
                cached = self.__dict__.get("_rigid_cache")
                if cached is None:
                    cached = FlexibleRobot(
                        self._source.tree,
                        path=self._source.path,
                        gravity=self.gravity_enabled,
                        rigid=True,
                        end_effector=self.end_effector_frame,
                        armature=self._options.get("armature"),
                        locked_joints=self._options.get("locked_joints"),
                        lock_grippers=bool(self._options.get("lock_grippers", True)),
                        base=self._options.get("base"),  # the base options (BASE_OPTIONS) it has
                        base_mass=self._options.get("base_mass"),
                        base_inertia=self._options.get("base_inertia"),
                        base_actuators=self._options.get("base_actuators"),
                        falling=self._options.get("falling", False),
                    )
                    object.__setattr__(self, "_rigid_cache", cached)
        return cached

    def link_names(self) -> list[str]:
        return [lk.get("name", "") for lk in self._source.tree.getroot().findall("link")]

    def link_mass(self, link: str) -> float:
        for lk in self._source.tree.getroot().findall("link"):
            if lk.get("name") == link:
                return float(inertia_of(lk).mass)
        raise LinkNotFound(link, self.link_names())

    def __repr__(self) -> str:
        """A few lines: name, coordinates, the flexible links (EI [N m^2], modes, shape, segments),
        the end-effector frame and gravity; not the model's arrays."""
        links = ", ".join(
            f"{name} (EI {spec.EI:g} N m^2, {spec.modes} {spec.shape} mode{'s' if spec.modes > 1 else ''}, "
            f"{spec.segments or 'default'} segments)"
            for name, spec in self.flexible.items()
        )
        return (
            f"FlexibleRobot({self.name!r}: {self.nq} coordinates {self.coordinate_names},\n"
            f"  flexible: {links or 'none'},\n"
            f"  end effector {self.end_effector_frame!r}, gravity {'on' if self.gravity_enabled else 'off'})"
        )


def load_robot(
    path: str | os.PathLike[str],
    gravity: bool = True,
    modes: int | None = None,
    shape: str | None = None,
    segments: int | None = None,
    *,
    rigid: bool = False,
    end_effector: str | Mapping[str, object] | None = None,
    armature: Mapping[str, float] | None = None,
    locked_joints: Mapping[str, float] | None = None,
    lock_grippers: bool = True,
    max_segment_joints: int | None = None,
    base: str | None = None,
    base_mass: float | None = None,
    base_inertia: float | Sequence[float] | None = None,
    base_actuators: str | Sequence[str] | None = None,
    falling: bool = False,
) -> FlexibleRobot:
    """Load a URDF whose links may carry ``<flexible>`` descriptions.

    Args:
        path: a URDF file, or ``example-robot-data:<name>`` for a robot of that package. Mesh
            filenames (``package://``, relative) that name existing files become absolute paths.
        gravity: include gravity (the URDF's ``<gravity xyz>``, default (0, 0, -9.81) m/s^2).
        modes, shape, segments: when given, override every flexible link's own setting.
        rigid: ignore the flexible descriptions (the rigid robot).
        end_effector: the default frame of the end-effector methods: a frame's name, or
            ``{"link": LINK, "xyz": (x, y, z), "name": NAME}``: a new massless frame ``NAME``
            (default ``end_effector``) at ``xyz`` [m] of ``LINK``. Default: ``end_effector`` when
            the URDF has it, else the last frame named ``*tcp*``, ``*end_effector*`` or ``*eef*``
            that is not on a gripper's finger, else the last frame not beyond a gripper joint.
        armature: rigid joint -> rotor inertia reflected to the joint side [kg m^2] (>= 0),
            overriding the URDF's ``<actuator rotor_inertia>`` of those joints.
        locked_joints: joint -> value [rad or m]: lock those joints there (a reduced model, as
            Pinocchio's ``buildReducedModel``: the joint becomes ``fixed`` at that value, the
            rigid bodies beyond it are merged into its parent; a joint that mimics one follows it).
            Each value must lie within the joint's limits. A flexible link beyond a locked joint
            stays flexible: its root is clamped to the parent at that value (the clamped boundary
            condition of its modes), with the unlocked robot's modes and coordinates. Locking
            every joint leaves only the elastic coordinates (``n_rigid = 0``, B of shape (nq, 0)).
        lock_grippers: also lock every gripper joint (a name holding ``finger`` or ``gripper``)
            not in ``locked_joints`` at 0 clipped into its limits (logged on the ``micromacro``
            logger); ``False`` keeps them movable.
        max_segment_joints: the work budget of the flexible links' segment joints ((segments +
            1) per bending family, summed; default
            :data:`micromacro.model.expand.MAX_SEGMENT_JOINTS`), checked before the model is
            built: more is a one-line ParameterError naming the links' segments. Kept in the
            options, so that the robot's copies (``with_structure``, ...) have it too.
        base: ``"fixed"``, ``"free-floating"`` or ``"free-flying"``: the root link on a
            spacecraft (:mod:`micromacro.model.base`, docs/space.md). A floating base's pose is
            the first coordinates (``base_x``, ``base_y``, ``base_theta`` for a planar arm; six
            with z-y-x Euler angles for a spatial one); free-floating: unactuated. Default: the
            URDF's ``<floating_base>`` element (:mod:`micromacro.model.urdf`, written by
            ``micromacro flexify --base``) when it has one, whose attributes ``base_mass``,
            ``base_inertia`` and ``base_actuators`` override; else fixed. Given, it replaces the
            element.
        base_mass: the base's mass [kg] (> 0; default the URDF root link's).
        base_inertia: its inertia about its centre of mass [kg m^2]: one number (planar), three
            principal moments or six (ixx, ixy, ixz, iyy, iyz, izz); a body that can exist.
        base_actuators: a free-flying base's actuated coordinates: ``"attitude"``, ``"all"``, one
            coordinate's name or a list of them; further columns of B, ahead of the arm's.
        falling: accept gravity with a floating base whose position is not actuated (the whole
            arm falls); refused otherwise.
    """
    tree, resolved, end_effector = read_tree(path, end_effector)
    robot = FlexibleRobot(
        tree,
        path=resolved,
        gravity=gravity,
        modes=modes,
        shape=shape,
        segments=segments,
        rigid=rigid,
        end_effector=end_effector,
        armature=armature,
        locked_joints=locked_joints,
        lock_grippers=lock_grippers,
        max_segment_joints=max_segment_joints,
        base=base,
        base_mass=base_mass,
        base_inertia=base_inertia,
        base_actuators=base_actuators,
        falling=falling,
    )
    if robot.locked_by_default:
        import logging

        logging.getLogger("micromacro").info(
            "%s: gripper joint(s) locked by default: %s (lock_grippers=False keeps them movable)",
            robot.name,
            ", ".join(f"{n} = {robot.locked_joints[n]:g}" for n in robot.locked_by_default),
        )
    return robot


__all__ = ["CONVERGED_STRUCTURE", "DEFAULT_GRAVITY", "DynamicsTerms", "FlexibleRobot", "load_robot"]
