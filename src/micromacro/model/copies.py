"""A :class:`~micromacro.model.robot.FlexibleRobot`'s changed copies, each rebuilt from the URDF
it was built from and its load options: another actuation matrix B of eq. (1), another base,
another discretisation of its flexible links (and the converged plant), other physical
parameters. :class:`RobotCopies` is the robot's base class; its methods read the robot through
its public API (:meth:`~micromacro.model.robot.FlexibleRobot.source_tree`, ``options``, ...).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Literal, TypeVar, cast

from numpy.typing import NDArray

from ..exceptions import LinkNotFound, ParameterError
from .assembly import BASE_OPTIONS, check_armature
from .modes import SHAPES

if TYPE_CHECKING:
    import numpy as np

    from .robot import FlexibleRobot

    Array = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class _Structure:
    """A discretisation of every flexible link (:meth:`RobotCopies.with_structure`'s arguments)."""

    modes: int
    shape: str
    segments: int | None


# the converged plant ("actual robot", docs/converged-plant.md): two clamped-mass modes per link on
# the default segments (every mode's frequency within 0.5 % of converged); the paper arm's static
# sag within 0.1 % of 3 modes on 64 segments (tests/test_converged_plant.py)
_CONVERGED = _Structure(modes=2, shape="clamped-mass", segments=None)
CONVERGED_STRUCTURE: Mapping[str, object] = MappingProxyType(dataclasses.asdict(_CONVERGED))
_STRUCTURE: tuple[Literal["modes", "shape", "segments"], ...] = ("modes", "shape", "segments")
_T = TypeVar("_T")


def _per_link(value: _T | Mapping[str, _T] | None, names: Sequence[str]) -> dict[str, _T]:
    """flexible link -> its value of one of :meth:`RobotCopies.with_structure`'s arguments: the
    table's links, or every link for one value, or none for ``None``; :class:`LinkNotFound` for a
    link of the table that is not in ``names``."""
    if value is None:
        return {}
    table = value if isinstance(value, Mapping) else dict.fromkeys(names, value)
    for link in table:
        if link not in names:
            raise LinkNotFound(link, list(names), what="flexible link")
    return dict(table)


class RobotCopies:
    """The changed copies of a :class:`~micromacro.model.robot.FlexibleRobot` (its base class):
    each a new robot from the same URDF with the load options changed."""

    def _robot(self) -> FlexibleRobot:
        # this class is FlexibleRobot's base only: every instance is a FlexibleRobot
        return cast("FlexibleRobot", self)

    def with_actuation(self, actuation: Array) -> FlexibleRobot:
        """The same robot with another actuation matrix B (nq, m) of eq. (1) (default: one
        actuator per rigid joint, B = [I; 0])."""
        robot = self._robot()
        opts = robot.options
        opts["actuation"] = actuation
        return type(robot)(robot.source_tree(), path=robot.source_path, end_effector=robot.end_effector_frame, **opts)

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
        robot = self._robot()
        opts = robot.options
        if base == "fixed":
            for k in BASE_OPTIONS:
                opts.pop(k, None)
        if base is not None:
            opts["base"] = base
        if base_mass is not None:
            opts["base_mass"] = base_mass
        if base_inertia is not None:
            opts["base_inertia"] = base_inertia
        if base_actuators is not None:
            opts["base_actuators"] = base_actuators
        if falling is not None:
            opts["falling"] = falling
        return type(robot)(robot.source_tree(), path=robot.source_path, end_effector=robot.end_effector_frame, **opts)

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

        robot = self._robot()
        names = list(robot.flexible)
        new_modes, new_shape = _per_link(modes, names), _per_link(shape, names)
        new_segments: dict[str, int | None] = _per_link(segments, names)
        tree = robot.source_tree()
        root = tree.getroot()
        for el in root.findall(TAG):
            root.remove(el)
        for link, spec in robot.flexible.items():
            if new_shape.get(link) is not None and new_shape[link] not in SHAPES:
                raise ParameterError(
                    f"link {link!r}: unknown mode shape {new_shape[link]!r}; valid shapes: {', '.join(SHAPES)}"
                )
            restructured = link in new_modes or link in new_shape  # the default segments, unless given
            spec = dataclasses.replace(
                spec,
                modes=new_modes.get(link, spec.modes),
                shape=new_shape.get(link, spec.shape),
                segments=new_segments.get(link, None if restructured else spec.segments),
            )
            spec.validate(link)
            root.append(to_element(link, spec))
        opts = robot.options
        for k in _STRUCTURE:
            opts.pop(k, None)
        if elastic_measurement is not None:
            opts["elastic_measurement"] = elastic_measurement
        if strain_stations is not None:
            opts["strain_stations"] = strain_stations
        if max_segment_joints is not None:
            opts["max_segment_joints"] = max_segment_joints
        return type(robot)(tree, path=robot.source_path, end_effector=robot.end_effector_frame, **opts)

    def converged(self, elastic_measurement: str | None = None) -> FlexibleRobot:
        """This robot as the converged plant, the recommended "actual robot": every flexible link
        on :data:`CONVERGED_STRUCTURE` (two clamped-mass modes, the default segments), measured
        by a controller on another model through ``elastic_measurement`` (default ``"tip"``)."""
        c = _CONVERGED
        return self.with_structure(c.modes, c.shape, c.segments, elastic_measurement=elastic_measurement)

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

        robot = self._robot()
        masses = dict(masses or {})
        if payload_mass is not None:
            if payload_link not in robot.link_names():
                raise LinkNotFound(payload_link, robot.link_names(), what="payload link (set payload_link)")
            masses[payload_link] = payload_mass
        tree = edit_tree(
            robot.source_tree(),
            masses=masses,
            lengths=lengths or {},
            ei=EI or {},
            damping=damping or {},
            ei_transverse=EI_transverse or {},
        )
        opts = robot.options
        if gravity is not None:
            opts["gravity"] = gravity
        if armature is not None:
            opts["armature"] = {**dict(opts.get("armature") or {}), **check_armature(armature, "armature")}
        return type(robot)(tree, path=robot.source_path, end_effector=robot.end_effector_frame, **opts)
