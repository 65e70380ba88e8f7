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
from typing import TYPE_CHECKING

from numpy.typing import NDArray

from ..exceptions import LinkNotFound, ParameterError
from .assembly import check_armature
from .modes import SHAPES

if TYPE_CHECKING:
    import numpy as np

    from .robot import FlexibleRobot

    Array = NDArray[np.float64]

# the converged plant ("actual robot", docs/converged-plant.md): two clamped-mass modes per link on
# the default segments (every mode's frequency within 0.5 % of converged); the paper arm's static
# sag within 0.1 % of 3 modes on 64 segments (tests/test_converged_plant.py)
CONVERGED_STRUCTURE: Mapping[str, object] = MappingProxyType({"modes": 2, "shape": "clamped-mass", "segments": None})


class RobotCopies:
    """The changed copies of a :class:`~micromacro.model.robot.FlexibleRobot` (its base class):
    each a new robot from the same URDF with the load options changed."""

    def with_actuation(self: FlexibleRobot, actuation: Array) -> FlexibleRobot:
        """The same robot with another actuation matrix B (nq, m) of eq. (1) (default: one
        actuator per rigid joint, B = [I; 0])."""
        opts = {k: v for k, v in self.options.items() if k != "actuation"}
        return type(self)(
            self.source_tree(), path=self.source_path, end_effector=self.end_effector_frame, actuation=actuation, **opts
        )  # type: ignore[arg-type]

    def with_base(
        self: FlexibleRobot,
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
        opts = dict(self.options)
        if base == "fixed":
            for k in ("base", "base_mass", "base_inertia", "base_actuators", "falling"):
                opts.pop(k, None)
        opts.update({k: v for k, v in given.items() if v is not None})
        return type(self)(self.source_tree(), path=self.source_path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]

    def with_structure(
        self: FlexibleRobot,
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

        names = list(self.flexible)
        per_link: dict[str, dict[str, object]] = {k: {} for k in names}
        for key, value in (("modes", modes), ("shape", shape), ("segments", segments)):
            if value is None:
                continue
            table = value if isinstance(value, Mapping) else dict.fromkeys(names, value)
            for link, v in table.items():
                if link not in per_link:
                    raise LinkNotFound(link, names, what="flexible link")
                per_link[link][key] = v
        tree = self.source_tree()
        root = tree.getroot()
        for el in root.findall(TAG):
            root.remove(el)
        for link, spec in self.flexible.items():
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
        opts = {k: v for k, v in self.options.items() if k not in ("modes", "shape", "segments")}
        if elastic_measurement is not None:
            opts["elastic_measurement"] = elastic_measurement
        if strain_stations is not None:
            opts["strain_stations"] = strain_stations
        if max_segment_joints is not None:
            opts["max_segment_joints"] = max_segment_joints
        return type(self)(tree, path=self.source_path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]

    def converged(self: FlexibleRobot, elastic_measurement: str | None = None) -> FlexibleRobot:
        """This robot as the converged plant, the recommended "actual robot": every flexible link
        on :data:`CONVERGED_STRUCTURE` (two clamped-mass modes, the default segments), measured
        by a controller on another model through ``elastic_measurement`` (default ``"tip"``)."""
        return self.with_structure(**CONVERGED_STRUCTURE, elastic_measurement=elastic_measurement)  # type: ignore[arg-type]

    def with_parameters(
        self: FlexibleRobot,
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
            self.source_tree(),
            masses=masses,
            lengths=lengths or {},
            ei=EI or {},
            damping=damping or {},
            ei_transverse=EI_transverse or {},
        )
        opts = dict(self.options)
        if gravity is not None:
            opts["gravity"] = gravity
        if armature is not None:
            opts["armature"] = {**dict(opts.get("armature") or {}), **check_armature(armature, "armature")}  # type: ignore[call-overload]
        return type(self)(tree, path=self.source_path, end_effector=self.end_effector_frame, **opts)  # type: ignore[arg-type]
