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
import dataclasses
import os
import threading
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import NDArray

from ..exceptions import FrameNotFound, LinkNotFound, ParameterError, StateError, URDFError
from ..validate import as_bool, as_float_map, as_int
from .base import BaseSpec, actuated_base_joints, attach_base, base_spec, is_planar, translation_joints
from .expand import ExpandedLink, expand_tree, with_mimic
from .frames import default_end_effector, gripper_joints, lock_joints
from .geometry import check_graph, inertia_of
from .measurement import check_kind, check_stations
from .modes import SHAPES
from .passes import dynamics_and_frame
from .projection import csc, project_matrix, project_vector_of
from .urdf import (
    BASE_TAG,
    FlexibleLink,
    override,
    parse_urdf,
    read_actuators,
    read_flexible,
    read_floating_base,
    tree_bytes,
)
from .workspace import Workspace

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_WORLD = pin.Convention.WORLD  # CRBA in the world convention also leaves oMi and the joint Jacobians data.J
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)  # [m/s^2] when the URDF has no <gravity> element
# the converged plant ("actual robot", docs/converged-plant.md): two clamped-mass modes per link on
# the default segments (every mode's frequency within 0.5 % of converged); the paper arm's static
# sag within 0.1 % of 3 modes on 64 segments (tests/test_converged_plant.py)
CONVERGED_STRUCTURE: Mapping[str, object] = MappingProxyType({"modes": 2, "shape": "clamped-mass", "segments": None})


class DynamicsTerms(NamedTuple):
    """Everything one evaluation of eq. (1) and the end-effector kinematics needs, from one pass.

    Attributes:
        mass_matrix: M(q), shape (nq, nq).
        nonlinear_effects: h(q, q') [N m, N], shape (nq,).
        position: the frame's world position [m], shape (3,).
        jacobian: the Jacobian of that position [m/rad, -], shape (3, nq).
        bias_acceleration: Jdot q' [m/s^2], shape (3,).
    """

    mass_matrix: Array
    nonlinear_effects: Array
    position: Array
    jacobian: Array
    bias_acceleration: Array


@dataclass(frozen=True)
class _Source:
    tree: ET.ElementTree
    path: str | None


_HOW_TO_CHANGE = (
    "a FlexibleRobot is immutable after construction; build a changed copy with "
    "robot.with_parameters(...), robot.with_actuation(B) or robot.rigid()"
)
_NOT_STATE = ("_local", "_rigid_lock", "_rigid_cache")  # workspaces, lock, cache: made anew on unpickling


def _read_only(a: Array) -> Array:
    a.setflags(write=False)
    return a


class FlexibleRobot:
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
        tree: ET.ElementTree,
        *,
        path: str | None = None,
        gravity: bool = True,
        modes: int | None = None,
        shape: str | None = None,
        segments: int | None = None,
        rigid: bool = False,
        end_effector: str | None = None,
        actuation: Array | None = None,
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
        options: dict[str, object] = dict(gravity=gravity, modes=modes, shape=shape, segments=segments, rigid=rigid)
        locked, by_default = _locks(tree, locked_joints, as_bool(lock_grippers, "lock_grippers"))
        if locked_joints is not None:
            options["locked_joints"] = dict(as_float_map(locked_joints, "locked_joints"))
        if not lock_grippers:
            options["lock_grippers"] = False
        if max_segment_joints is not None:  # kept with the options: a copy may need the raised budget too
            options["max_segment_joints"] = max_segment_joints = as_int(max_segment_joints, "max_segment_joints", lo=1)
        base_kind, carried = _resolve_base(tree, path, base, base_mass, base_inertia, base_actuators, falling)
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
        if shape is not None and shape not in SHAPES:
            raise ParameterError(f"unknown mode shape {shape!r}; valid shapes: {', '.join(SHAPES)}")
        if modes is not None and (not isinstance(modes, int) or modes < 1):
            raise ParameterError(f"modes must be an integer >= 1, got {modes}")
        if segments is not None and (not isinstance(segments, int) or segments < 1):
            raise ParameterError(f"segments must be an integer >= 1, got {segments}")
        flexible = {} if rigid else read_flexible(tree)
        flexible = {k: override(v, modes=modes, shape=shape, segments=segments) for k, v in flexible.items()}
        self._flexible: dict[str, FlexibleLink] = flexible
        expanded_tree, links = expand_tree(tree, flexible, reference=unlocked, max_segment_joints=max_segment_joints)
        for el in expanded_tree.getroot().findall(BASE_TAG):  # the expanded file has the base's joints instead
            expanded_tree.getroot().remove(el)
        self.links: tuple[ExpandedLink, ...] = tuple(links)
        _continuous_to_revolute(expanded_tree.getroot())
        model = _build(expanded_tree, path)
        base_joints: tuple[str, ...] = ()
        if base_kind.floating:  # the root floats: base joints ahead of the arm's (model/base.py)
            expanded_tree, base_joints = attach_base(expanded_tree, base_kind, is_planar(model))
            model = _build(expanded_tree, path)
        self._expanded_tree = expanded_tree
        self._base_joints = base_joints
        for j in model.joints[1:]:
            if j.nq != 1 or j.nv != 1:
                name = model.names[j.id]
                raise URDFError(
                    f"joint {name!r} has {j.nq} configuration coordinates; "
                    "only revolute, continuous and prismatic joints are supported"
                )
        g = _gravity_of(tree.getroot())
        actuated_base = actuated_base_joints(base_kind, base_joints)
        held = set(translation_joints(base_joints)) <= set(actuated_base)
        if base_kind.floating and gravity and any(g) and not held and not base_kind.falling:
            raise ParameterError(
                f"gravity with a {base_kind.kind} base: nothing holds the base up, so the whole arm falls at "
                f"{float(np.linalg.norm(g)):g} m/s^2; set gravity = false (on orbit), "
                "or falling = true to simulate the fall",
                name="gravity",
            )
        self.gravity_enabled = bool(gravity)
        model.gravity.linear = np.asarray(g if gravity else (0.0, 0.0, 0.0), dtype=float)
        self.model = model
        self._local = threading.local()  # this thread's Workspace, created on first use
        self._rigid_lock = threading.Lock()
        virtual = {name for info in self.links for name in info.joints}
        rigid_joints = tuple(n for n in list(model.names)[1:] if n not in virtual)
        self._rigid_joints = rigid_joints
        rotor = read_actuators(tree)
        if armature is not None:
            armature = _check_armature(armature, "armature")
            rotor.update(armature)
            options["armature"] = dict(armature)
        rotor = _check_armature(rotor, "<actuator> rotor_inertia")
        for name, value in rotor.items():
            if name not in rigid_joints:
                raise LinkNotFound(name, list(rigid_joints), what="actuated joint")
            model.armature[model.idx_vs[model.getJointId(name)]] = value
        self._armature = {name: float(rotor.get(name, 0.0)) for name in rigid_joints}
        self.n_rigid = len(rigid_joints)
        self.n_elastic = sum(info.projection.shape[1] for info in self.links)
        self.nq = self.n_rigid + self.n_elastic
        self._coordinate_names = rigid_joints + tuple(c for info in self.links for c in info.coordinates)
        # q_full = P q  (constant projection)
        p = np.zeros((model.nq, self.nq))
        for i, name in enumerate(rigid_joints):
            p[model.idx_qs[model.getJointId(name)], i] = 1.0
        col = self.n_rigid
        elastic_slices: dict[str, slice] = {}
        for info in self.links:
            k = info.projection.shape[1]
            rows = [model.idx_qs[model.getJointId(n)] for n in info.joints]
            p[rows, col : col + k] = info.projection
            elastic_slices[info.name] = slice(col, col + k)
            col += k
        self._elastic_slices = elastic_slices
        self.projection = _read_only(p)
        self._csc = csc(p)  # P by columns, for M = P^T M_full P and P^T h_full (1); private, never handed out
        k_mat = np.zeros((self.nq, self.nq))
        for info in self.links:
            s = elastic_slices[info.name]
            k_mat[s, s] = info.stiffness
        self.stiffness_matrix = _read_only(k_mat)
        b = np.vstack([np.eye(self.n_rigid), np.zeros((self.n_elastic, self.n_rigid))])
        actuated = [j for j in rigid_joints if j not in base_joints or j in actuated_base]
        b = b[:, [rigid_joints.index(j) for j in actuated]]  # a free-floating base: no columns there
        if actuation is not None:
            b = np.array(actuation, dtype=float)
            if b.ndim != 2 or b.shape[0] != self.nq or not np.all(np.isfinite(b)):
                raise ParameterError(
                    f"the actuation matrix B must be a finite ({self.nq}, m) array (one row per coordinate "
                    f"{list(self._coordinate_names)}), got shape {b.shape}"
                )
            options["actuation"] = b.tolist()
        self.actuation_matrix = _read_only(b)
        self._options = options
        self._actuator_names = tuple(actuated) if b.shape[1] == len(actuated) else rigid_joints
        frames = [f.name for f in model.frames]
        default = end_effector or default_end_effector(frames, tree.getroot(), grippers)
        self.end_effector_frame = default
        self._frame_id = self._frame(default)
        self.damping_matrix = _read_only(
            self._modal_damping(self._damping_mass(unlocked, locked_joints, as_bool(lock_grippers, "lock_grippers")))
        )
        # the sensors of this robot as a plant (model/measurement.py): kept with the options
        options["elastic_measurement"] = check_kind(elastic_measurement)
        lengths = {info.name: info.geometry.length for info in self.links}
        options["strain_stations"] = {k: list(v) for k, v in check_stations(strain_stations, lengths).items()} or None
        if elastic_measurement is None and strain_stations is None:
            del options["elastic_measurement"], options["strain_stations"]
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

    # ------------------------------------------------------------------ workspaces
    def workspace(self) -> Workspace:
        """A new :class:`~micromacro.model.workspace.Workspace` (Pinocchio ``Data`` and zero
        buffers) for this robot's expanded model: for a caller that runs its own Pinocchio passes
        (a loop, a viewer). One per thread."""
        return Workspace(self.model)

    def _workspace(self) -> Workspace:
        """The calling thread's workspace of the query methods (created on first use)."""
        try:
            return self._local.workspace  # type: ignore[no-any-return]
        except AttributeError:
            ws = self._local.workspace = Workspace(self.model)
            return ws

    @property
    def data(self) -> Any:
        """Deprecated: the calling thread's ``pinocchio.Data`` of the query methods (the next
        query overwrites it). Use ``robot.workspace().data``, your own workspace."""
        warnings.warn(
            "FlexibleRobot.data is deprecated: use robot.workspace() (a Workspace of your own, "
            "with .data and .zero); robot.data is the calling thread's workspace of the query methods",
            DeprecationWarning,
            stacklevel=2,
        )
        return self._workspace().data

    # ------------------------------------------------------------------ helpers
    @property
    def name(self) -> str:
        return self._source.tree.getroot().get("name", "robot")

    @property
    def source_path(self) -> str | None:
        return self._source.path

    @property
    def source_xml(self) -> str:
        if self._source_xml is None:  # the source tree is never modified: serialised once
            object.__setattr__(self, "_source_xml", tree_bytes(copy.deepcopy(self._source.tree)).decode())
        return self._source_xml  # type: ignore[return-value]

    @property
    def options(self) -> dict[str, object]:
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

    @property
    def elastic_index(self) -> slice:
        return slice(self.n_rigid, self.nq)

    def frame_id(self, name: str) -> int:
        """Pinocchio's id of frame ``name`` in the expanded model; :class:`FrameNotFound` lists the
        frames there are."""
        return self._frame(name)

    @property
    def end_effector_frame_id(self) -> int:
        """Pinocchio's id of the end-effector frame."""
        return self._frame_id

    def expanded_tree(self) -> ET.ElementTree:
        """The expanded rigid-segment URDF tree (a copy: edit it freely)."""
        return copy.deepcopy(self._expanded_tree)

    def with_actuation(self, actuation: Array) -> FlexibleRobot:
        """The same robot with another actuation matrix B (nq, m) of eq. (1) (default: one
        actuator per rigid joint, B = [I; 0])."""
        opts = {k: v for k, v in self._options.items() if k != "actuation"}
        return FlexibleRobot(
            self._source.tree, path=self._source.path, end_effector=self.end_effector_frame, actuation=actuation, **opts
        )  # type: ignore[arg-type]

    def with_base(
        self,
        base: str | None = None,
        base_mass: float | None = None,
        base_inertia: float | Sequence[float] | None = None,
        base_actuators: str | Sequence[str] | None = None,
        falling: bool | None = None,
    ) -> FlexibleRobot:
        """A copy on another base (:func:`load_robot`'s base arguments; ``None`` keeps this
        robot's): e.g. the plant's base of another mass [kg] or inertia [kg m^2] than the model's."""
        given = {"base": base, "base_mass": base_mass, "base_inertia": base_inertia}
        given.update(base_actuators=base_actuators, falling=falling)
        opts = dict(self._options)
        if base == "fixed":
            for k in ("base", "base_mass", "base_inertia", "base_actuators", "falling"):
                opts.pop(k, None)
        opts.update({k: v for k, v in given.items() if v is not None})
        return FlexibleRobot(self._source.tree, path=self._source.path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]

    def with_structure(
        self,
        modes: int | Mapping[str, int] | None = None,
        shape: str | Mapping[str, str] | None = None,
        segments: int | Mapping[str, int | None] | None = None,
        *,
        elastic_measurement: str | None = None,
        strain_stations: Mapping[str, Sequence[float]] | None = None,
        max_segment_joints: int | None = None,
    ) -> FlexibleRobot:
        """A copy with another discretisation of its flexible links, and the sensors it has as a
        plant (docs/converged-plant.md).

        Args:
            modes, shape, segments: one value for every flexible link, or a table link -> value
                (links not named keep theirs). ``segments`` may be ``None`` in a table: the
                default for the link's modes (:func:`micromacro.model.expand.default_segments`);
                a new ``modes`` or ``shape`` without ``segments`` also takes the default.
            elastic_measurement: how a controller built on another model measures its elastic
                coordinates on this robot: ``"tip"``, ``"strain"`` or ``"exact"``
                (:mod:`micromacro.model.measurement`); ``None`` keeps this robot's.
            strain_stations: flexible link -> stations x [m] from its root (``"strain"``).
            max_segment_joints: the copy's budget of segment joints (:func:`load_robot`; ``None``
                keeps this robot's).

        Raises:
            LinkNotFound: a table names a link that is not flexible.
            ParameterError: an invalid value (one line naming the link), or more segment joints
                than the budget.
        """
        from .urdf import TAG, to_element

        names = list(self._flexible)
        per_link: dict[str, dict[str, object]] = {k: {} for k in names}
        for key, value in (("modes", modes), ("shape", shape), ("segments", segments)):
            if value is None:
                continue
            table = value if isinstance(value, Mapping) else dict.fromkeys(names, value)
            for link, v in table.items():
                if link not in per_link:
                    raise LinkNotFound(link, names, what="flexible link")
                per_link[link][key] = v
        tree = copy.deepcopy(self._source.tree)
        root = tree.getroot()
        for el in root.findall(TAG):
            root.remove(el)
        for link, spec in self._flexible.items():
            changes = per_link[link]
            if changes.get("shape") is not None and changes["shape"] not in SHAPES:
                raise ParameterError(
                    f"link {link!r}: unknown mode shape {changes['shape']!r}; valid shapes: {', '.join(SHAPES)}"
                )
            new_segments = changes.get("segments", spec.segments if not ({"modes", "shape"} & set(changes)) else None)
            spec = dataclasses.replace(
                spec,
                modes=changes.get("modes", spec.modes),  # type: ignore[arg-type]
                shape=changes.get("shape", spec.shape),  # type: ignore[arg-type]
                segments=new_segments,  # type: ignore[arg-type]
            )
            spec.validate(link)
            root.append(to_element(link, spec))
        opts = {k: v for k, v in self._options.items() if k not in ("modes", "shape", "segments")}
        if elastic_measurement is not None:
            opts["elastic_measurement"] = elastic_measurement
        if strain_stations is not None:
            opts["strain_stations"] = strain_stations
        if max_segment_joints is not None:
            opts["max_segment_joints"] = max_segment_joints
        return FlexibleRobot(tree, path=self._source.path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]

    def converged(self, elastic_measurement: str | None = None) -> FlexibleRobot:
        """This robot as the converged plant, the recommended "actual robot": every flexible link
        on :data:`CONVERGED_STRUCTURE` (two clamped-mass modes, the default segments), measured
        by a controller on another model through ``elastic_measurement`` (default ``"tip"``)."""
        return self.with_structure(**CONVERGED_STRUCTURE, elastic_measurement=elastic_measurement)  # type: ignore[arg-type]

    def _frame(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise FrameNotFound(name, [f.name for f in self.model.frames if "__" not in f.name])
        ids = [i for i, f in enumerate(self.model.frames) if f.name == name]
        if len(ids) > 1:  # a fixed joint named as a link (Z1's gripperStator): the link's frame
            return self.model.getFrameId(name, pin.FrameType.BODY)
        return ids[0]

    def _check(self, x: object, what: str) -> Array:
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise StateError(f"{what} must be a numeric array of shape ({self.nq},), got {x!r}") from None
        if a.shape != (self.nq,):
            raise StateError(
                f"{what} must have shape ({self.nq},) for coordinates {self.coordinate_names}, got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            bad = [self._coordinate_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise StateError(f"{what} is not finite at {', '.join(bad)}")
        return a

    def full_configuration(self, q: Array) -> Array:
        """The expanded model's configuration ``P q`` [rad], shape (model.nq,)."""
        return self.projection @ self._check(q, "q")

    def _damping_mass(
        self, unlocked: ET.ElementTree, locked_joints: Mapping[str, float] | None, lock_grippers: bool
    ) -> Array:
        """The elastic block of M [kg] the modal damping is set at, shape (n_elastic, n_elastic):
        M at the neutral configuration (zero joint angles, zero deflection) of the robot without
        its ``locked_joints``, so that locking a joint leaves D unchanged (the same beams, the same
        material damping). When that robot cannot be built (a locked joint Pinocchio cannot
        model), or nothing is locked or damped, this robot's own neutral configuration."""
        s = self.elastic_index
        if locked_joints and any(info.spec.damping for info in self.links):
            keys = ("modes", "shape", "segments", "max_segment_joints")
            opts = {k: self._options[k] for k in keys if k in self._options}
            try:
                free = FlexibleRobot(unlocked, gravity=False, lock_grippers=lock_grippers, **opts)  # type: ignore[arg-type]
            except (URDFError, ParameterError):
                free = None
            if free is not None and free.coordinate_names[free.n_rigid :] == self.coordinate_names[s]:
                e = free.elastic_index
                return free.mass_matrix(free.neutral())[e, e]
        return self.mass_matrix(self.neutral())[s, s]

    def _modal_damping(self, m: Array) -> Array:
        """D from each link's modal damping ratio: D_LL = M_LL Phi diag(2 zeta w) Phi^T M_LL,
        (Phi, w) the link's locked modes at the configuration of ``m`` (others locked too); ``m``
        is the elastic block of M there [kg], shape (n_elastic, n_elastic) (:meth:`_damping_mass`)."""
        d = np.zeros((self.nq, self.nq))
        for info in self.links:
            s = self._elastic_slices[info.name]
            if info.spec.damping == 0.0:
                continue
            e = slice(s.start - self.n_rigid, s.stop - self.n_rigid)
            mll, kll = m[e, e], self.stiffness_matrix[s, s]
            w2, phi = scipy.linalg.eigh(kll, mll)
            mp = mll @ phi
            d[s, s] = mp @ np.diag(2.0 * info.spec.damping * np.sqrt(w2)) @ mp.T
        return d

    # ------------------------------------------------------------------ joint limits
    def joint_limits(self) -> dict[str, tuple[float, float] | None]:
        """Rigid joint -> its URDF ``<limit lower upper>`` [rad or m]; ``None`` for a continuous
        joint or one without limits."""
        from .frames import joint_limits

        joints = {j.get("name"): j for j in self._source.tree.getroot().findall("joint")}
        return {n: joint_limits(joints[n]) if n in joints else None for n in self._rigid_joints}

    def outside_limits(self, q: Array) -> list[str]:
        """One line per rigid joint of ``q`` outside its limits: ``"joint = value outside
        [lower, upper] rad"`` (an empty list when ``q`` is within them)."""
        q = self._check(q, "q")
        out = []
        for i, (name, lim) in enumerate(self.joint_limits().items()):
            if lim is not None and not (lim[0] - 1e-9 <= q[i] <= lim[1] + 1e-9):
                out.append(f"{name} = {q[i]:.6g} outside [{lim[0]:.6g}, {lim[1]:.6g}]")
        return out

    def default_pose(self) -> Array:
        """A configuration within the joint limits, zero deflection, shape (nq,): each joint at 0
        when 0 lies in the middle 80 % of its range (or it has none), else at the middle of its
        range [rad or m]."""
        q = self.neutral()
        for i, lim in enumerate(self.joint_limits().values()):
            if lim is None:
                continue
            lo, hi = lim
            if not (lo + 0.1 * (hi - lo) <= 0.0 <= hi - 0.1 * (hi - lo)):
                q[i] = 0.5 * (lo + hi)
        return q

    # ------------------------------------------------------------------ API
    def neutral(self) -> Array:
        """Zero joint angles and zero deflection, shape (nq,)."""
        return np.zeros(self.nq)

    def mass_matrix(self, q: Array) -> Array:
        """M(q) [kg m^2, kg m, kg], shape (nq, nq), from Pinocchio's CRBA (eq. 1)."""
        qf = self.full_configuration(q)
        return project_matrix(pin.crba(self.model, self._workspace().data, qf), self._csc)

    def nonlinear_effects(self, q: Array, v: Array) -> Array:
        """h(q, q') = Coriolis/centrifugal + gravity (if on) + K e + D e' [N m, N], shape (nq,)."""
        qf = self.full_configuration(q)
        vf = self.projection @ self._check(v, "v")
        ws = self._workspace()
        h = project_vector_of(pin.rnea(ws.model, ws.data, qf, vf, ws.zero), self._csc)
        return h + self.stiffness_matrix @ q + self.damping_matrix @ v

    def gravity_vector(self, q: Array) -> Array:
        """Generalised gravity forces [N m, N], shape (nq,) (zero with gravity off)."""
        qf = self.full_configuration(q)
        return project_vector_of(pin.computeGeneralizedGravity(self.model, self._workspace().data, qf), self._csc)

    def end_effector_position(self, q: Array, frame: str | None = None) -> Array:
        """Position of the frame (default: the end-effector) in the world [m], shape (3,)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        data = self._workspace().data
        pin.framesForwardKinematics(self.model, data, qf)
        return data.oMf[fid].translation.copy()

    def end_effector_jacobian(self, q: Array, frame: str | None = None) -> Array:
        """Jacobian of the frame's world position [m/rad, -], shape (3, nq)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        j = pin.computeFrameJacobian(self.model, self._workspace().data, qf, fid, _LWA)
        return j[:3] @ self.projection

    def end_effector_bias_acceleration(self, q: Array, v: Array, frame: str | None = None) -> Array:
        """Jdot q' [m/s^2], shape (3,): the frame's acceleration at zero q''."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        vf = self.projection @ self._check(v, "v")
        ws = self._workspace()
        pin.forwardKinematics(ws.model, ws.data, qf, vf, ws.zero)
        return pin.getFrameClassicalAcceleration(ws.model, ws.data, fid, _LWA).linear.copy()

    def dynamics_terms(self, q: Array, v: Array, frame: str | None = None) -> DynamicsTerms:
        """M, h, the frame's position, Jacobian and Jdot q' at (q, q') from one Pinocchio pass
        (the same numbers as :meth:`mass_matrix`, :meth:`nonlinear_effects`,
        :meth:`end_effector_position`, :meth:`end_effector_jacobian` and
        :meth:`end_effector_bias_acceleration`, which make five passes)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        q, v = self._check(q, "q"), self._check(v, "v")
        qf, vf = self.projection @ q, self.projection @ v
        ws = self._workspace()
        mf, hf, jac, bias, pos = dynamics_and_frame(ws.model, ws.data, qf, vf, ws.zero, fid)
        return DynamicsTerms(
            project_matrix(mf, self._csc),
            project_vector_of(hf, self._csc) + self.stiffness_matrix @ q + self.damping_matrix @ v,  # (1)
            pos.copy(),
            jac[:3] @ self.projection,
            bias.copy(),
        )

    def frame_placement(self, q: Array, frame: str) -> pin.SE3:
        """World placement of any frame of the expanded model (segments included)."""
        fid = self._frame(frame)
        data = self._workspace().data
        pin.framesForwardKinematics(self.model, data, self.full_configuration(q))
        return data.oMf[fid].copy()

    def energy(self, q: Array, v: Array) -> float:
        """Total mechanical energy [J]: kinetic + gravity potential + elastic ``e^T K e / 2``."""
        q = self._check(q, "q")
        v = self._check(v, "v")
        kinetic = 0.5 * float(v @ self.mass_matrix(q) @ v)
        potential = float(pin.computePotentialEnergy(self.model, self._workspace().data, self.projection @ q))
        return kinetic + potential + 0.5 * float(q @ self.stiffness_matrix @ q)

    def natural_frequencies(self, q: Array, locked: bool = True) -> Array:
        """Natural frequencies [Hz], ascending, linearised at ``q`` without gravity stiffness.

        Args:
            q: configuration, shape (nq,).
            locked: clamp the actuated joints (the elastic block of M and K); otherwise the
                joints are free and the zero frequencies of the rigid motion are dropped.
        """
        m = self.mass_matrix(q)
        k = self.stiffness_matrix
        if self.n_elastic == 0:
            return np.zeros(0)
        if locked:
            s = self.elastic_index
            w2 = scipy.linalg.eigh(k[s, s], m[s, s], eigvals_only=True)
        else:
            w2 = scipy.linalg.eigh(k, m, eigvals_only=True)
            w2 = np.sort(w2)[self.n_rigid :]
        return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * np.pi)

    def static_equilibrium(self, q: Array, tol: float = 1e-12, max_iter: int = 50, warm: bool = False) -> Array:
        """``q`` with the elastic coordinates at rest under gravity, joints locked at ``q``'s
        angles: solves ``K e + g_e(theta, e) = 0`` by Newton's method with the exact Jacobian
        ``K + P^T (dg/dq_full) P`` (Pinocchio's gravity derivatives). ``tol``: on the residual,
        relative to the elastic gravity load (and at least 1 N); ``warm``: start from ``q``'s own
        elastic coordinates instead of zero."""
        q = self._check(q, "q").copy()
        s = self.elastic_index
        k = self.stiffness_matrix[s, s]
        if not warm:
            q[s] = 0.0
        model, data, p, pt = self.model, self._workspace().data, self.projection[:, s], self.projection[:, s].T
        for _ in range(max_iter):
            qf = p.dot(q[s]) + self.projection[:, : self.n_rigid].dot(q[: self.n_rigid])
            g = pt.dot(pin.computeGeneralizedGravity(model, data, qf))
            r = k.dot(q[s]) + g
            if not np.all(np.isfinite(r)):
                break
            if np.linalg.norm(r) < tol * max(1.0, float(np.linalg.norm(g))):
                return q
            jac = k + pt.dot(pin.computeGeneralizedGravityDerivatives(model, data, qf)).dot(p)
            q[s] -= np.linalg.solve(jac, r)
        raise ParameterError("static equilibrium did not converge: is the structure too soft for its load?")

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
                        armature=self._options.get("armature"),  # type: ignore[arg-type]
                        locked_joints=self._options.get("locked_joints"),  # type: ignore[arg-type]
                        lock_grippers=bool(self._options.get("lock_grippers", True)),
                        **{k: v for k, v in self._options.items() if k in _BASE_OPTIONS},  # type: ignore[arg-type]
                    )
                    object.__setattr__(self, "_rigid_cache", cached)
        return cached  # type: ignore[no-any-return]

    def with_parameters(
        self,
        *,
        masses: dict[str, float] | None = None,
        lengths: dict[str, float] | None = None,
        EI: dict[str, float] | None = None,
        damping: dict[str, float] | None = None,
        payload_mass: float | None = None,
        gravity: bool | None = None,
        EI_transverse: dict[str, float] | None = None,
        armature: dict[str, float] | None = None,
        payload_link: str = "payload",
    ) -> FlexibleRobot:
        """A copy with other physical parameters (the URDF is edited, then re-expanded).

        Args:
            masses: link -> mass [kg] (its inertia tensor scales with it).
            lengths: link -> length [m]: a longer beam of the same material (mass, inertia,
                visuals and everything attached beyond it follow; EI is unchanged).
            EI: flexible link -> EI [N m^2] of its (first) bending plane. A link that also bends
                out of that plane keeps its ``EI_transverse``: set it too to change both.
            damping: flexible link -> modal damping ratio [-].
            payload_mass: mass [kg] of the link ``payload_link`` (default ``payload``).
            gravity: switch gravity on or off.
            EI_transverse: flexible link -> EI [N m^2] of its second bending plane (a link
                flexified with two bending families: ``micromacro flexify --EI-transverse``).
            armature: rigid joint -> rotor inertia reflected to the joint side [kg m^2] (>= 0);
                the joints not named keep theirs.
            payload_link: the link whose mass ``payload_mass`` sets.

        Raises:
            LinkNotFound: ``payload_link`` (or a link of ``masses``, ...) is not a link of the
                robot (the message lists the links).
        """
        from .edits import edit_tree

        masses = dict(masses or {})
        if payload_mass is not None:
            if payload_link not in self.link_names():
                raise LinkNotFound(payload_link, self.link_names(), what="payload link (set payload_link)")
            masses[payload_link] = payload_mass
        tree = edit_tree(
            self._source.tree,
            masses=masses,
            lengths=lengths or {},
            ei=EI or {},
            damping=damping or {},
            ei_transverse=EI_transverse or {},
        )
        opts = dict(self._options)
        if gravity is not None:
            opts["gravity"] = gravity
        if armature is not None:
            opts["armature"] = {**dict(opts.get("armature") or {}), **_check_armature(armature, "armature")}  # type: ignore[call-overload]
        return FlexibleRobot(tree, path=self._source.path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]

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


_BASE_OPTIONS = ("base", "base_mass", "base_inertia", "base_actuators", "falling")


def _resolve_base(
    tree: ET.ElementTree,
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
    try:
        return base_spec(**merged, falling=falls), True  # type: ignore[arg-type]
    except ParameterError as e:
        raise URDFError(f"<{BASE_TAG}> of {path or 'the URDF'}: {e}") from None


def _check_armature(value: object, where: str) -> dict[str, float]:
    """``value`` as joint -> finite rotor inertia >= 0 [kg m^2] (:class:`ParameterError` otherwise)."""
    return as_float_map(value, where, lo=0.0, unit="[kg m^2]")


def _add_end_effector(tree: ET.ElementTree, spec: Mapping[str, object]) -> str:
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


def _locks(
    tree: ET.ElementTree, locked_joints: Mapping[str, float] | None, lock_grippers: bool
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


def _gravity_of(root: ET.Element) -> tuple[float, float, float]:
    el = root.find("gravity")
    if el is None:
        return DEFAULT_GRAVITY
    try:
        g = tuple(float(v) for v in el.get("xyz", "").split())
    except ValueError:
        g = ()
    if len(g) != 3:
        raise URDFError(f"<gravity xyz={el.get('xyz')!r}> must hold three numbers [m/s^2]")
    return g  # type: ignore[return-value]


def _build(tree: ET.ElementTree, path: str | None) -> Any:
    """Pinocchio's model of the expanded ``tree`` (a URDFError naming the file when it cannot)."""
    xml = tree_bytes(copy.deepcopy(tree)).decode()
    try:
        return pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as e:
        raise URDFError(f"Pinocchio cannot build {path or 'the URDF'}: {e}") from None


def _continuous_to_revolute(root: ET.Element) -> None:
    """Pinocchio models a continuous joint with (cos, sin); we need one angle per joint."""
    for j in root.findall("joint"):
        if j.get("type") == "continuous":
            j.set("type", "revolute")
            if j.find("limit") is None:
                ET.SubElement(j, "limit", lower="-1e3", upper="1e3", effort="0", velocity="0")
            else:
                j.find("limit").set("lower", "-1e3")  # type: ignore[union-attr]
                j.find("limit").set("upper", "1e3")  # type: ignore[union-attr]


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
    text = str(path)
    if text.startswith("example-robot-data:"):
        from .example_robots import example_robot_urdf

        text = str(example_robot_urdf(text.split(":", 1)[1]))
    tree = parse_urdf(text)
    from .example_robots import resolve_mesh_paths

    resolve_mesh_paths(tree, Path(text).resolve().parent)  # package:// and relative meshes -> files
    if isinstance(end_effector, Mapping):
        end_effector = _add_end_effector(tree, end_effector)
    robot = FlexibleRobot(
        tree,
        path=str(Path(text).resolve()),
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
