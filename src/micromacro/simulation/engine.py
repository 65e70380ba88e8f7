"""The rigid-body passes of one closed-loop evaluation behind one small interface.

An engine computes, from the segment-joint states that :func:`micromacro.simulation.kernels.prepare`
wrote, the arrays :func:`micromacro.simulation.kernels.closed_loop` needs (:data:`PASSES`, in that
order): the nominal model's M, h, end-effector Jacobian, Jdot q' and macro-tip position, the plant's
M and h, the measured end-effector position and velocity, and the rigid macro model's RNEA.
:class:`PinocchioEngine` is the library's; another engine (MuJoCo, in ``benchmarks/mujoco_peer.py``)
plugs into :class:`micromacro.simulation.ClosedLoop` in its place. An engine owns its workspaces
(one per loop and thread) and declares the joint order of its models through its projections.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..control.controller import ConstraintController
from ..model.passes import LWA, WORLD, dynamics_and_frame
from ..model.robot import FlexibleRobot

Array = NDArray[np.float64]

PASSES = (
    "m_nom",  # the nominal model's M_full (nv_nom, nv_nom) [kg m^2, ...]
    "h_nom",  # its rnea(q, q', 0) (nv_nom,) [N m, N]
    "jac_nom",  # its end-effector Jacobian (6 or 3, nv_nom), world-aligned [m/rad, -]
    "bias_nom",  # its end-effector Jdot q' (3,) [m/s^2]
    "tip_nom",  # its macro-tip position (3,) [m]
    "m_plant",  # the plant's M_full (nv_plant, nv_plant)
    "h_plant",  # its rnea(q, q', 0) (nv_plant,)
    "p_sensor",  # the measured end-effector position (3,) [m]
    "v_sensor",  # and velocity (3,) [m/s]
    "tau_rigid",  # the rigid macro model's rnea(theta, theta', acc) (nr,) [N m]
)
Passes = tuple[Array, Array, Array, Array, Array, Array, Array, Array, Array, Array]


class Engine(Protocol):
    """What :class:`~micromacro.simulation.ClosedLoop` needs of a rigid-body engine.

    Attributes:
        projections: (P of the plant, P of the nominal model): q_full = P q in the engine's
            joint order, shapes (nv_plant, n) and (nv_nom, n).
    """

    projections: tuple[Array, Array]

    def evaluate(
        self, q_plant: Array, v_plant: Array, q_nom: Array, v_nom: Array, theta: Array, dtheta: Array, acc: Array
    ) -> Passes:
        """The arrays of :data:`PASSES` at the segment-joint states (q_plant, v_plant) [rad, rad/s]
        of the plant, (q_nom, v_nom) of the nominal model, and the rigid macro model's
        (theta [rad], dtheta [rad/s], acc [rad/s^2]). They may be views of the engine's
        workspace, valid until its next evaluation."""
        ...

    def plant(self, q_plant: Array, v_plant: Array) -> tuple[Array, Array]:
        """The plant's passes alone: (M_full, rnea(q, q', 0)) at its segment-joint state
        (q_plant [rad], v_plant [rad/s]), as ``m_plant`` and ``h_plant`` of :meth:`evaluate`."""
        ...


class PinocchioEngine:
    """Pinocchio's passes on each model's own ``Data`` (the robots' ``data`` stay free for the
    user's queries): the nominal model's :func:`micromacro.model.passes.dynamics_and_frame` (with
    its macro tip's position), the plant's CRBA and RNEA, the measured frame's placement and velocity (the plant's
    end-effector, or the nominal one's with ``nominal-kinematics``), the rigid model's RNEA."""

    def __init__(self, plant: FlexibleRobot, controller: ConstraintController) -> None:
        nom = controller.nominal
        self.projections = (plant.projection, nom.projection)
        mn, dn = nom.model, nom.model.createData()
        mp, dp = plant.model, plant.model.createData()
        rigid = controller.macro_law.rigid.model
        if controller.config.measurement == "nominal-kinematics":
            sensor = (mn, dn, nom.end_effector_frame_id)
        else:
            sensor = (mp, dp, plant.end_effector_frame_id)
        self._bound = (  # what one evaluation reads, in one tuple (fewer attribute lookups)
            mn, dn, np.zeros(nom.model.nv), nom.end_effector_frame_id, controller.macro_tip_frame_id,
            mp, dp, *sensor, rigid, rigid.createData(),
        )  # fmt: skip

    def evaluate(
        self, q_plant: Array, v_plant: Array, q_nom: Array, v_nom: Array, theta: Array, dtheta: Array, acc: Array
    ) -> Passes:
        """See :meth:`Engine.evaluate`: views of this engine's ``Data``."""
        mn, dn, zero, fid, tip, mp, dp, ms, ds, fs, mr, dr = self._bound
        m_nom, h_nom, jac, bias, tip_nom = dynamics_and_frame(mn, dn, q_nom, v_nom, zero, fid, tip)
        m_pl = pin.crba(mp, dp, q_plant, WORLD)  # also the placements the sensor's frame reads
        h_pl = pin.nonLinearEffects(mp, dp, q_plant, v_plant)  # also the joint velocities
        p_s = pin.updateFramePlacement(ms, ds, fs).translation
        v_s = pin.getFrameVelocity(ms, ds, fs, LWA).linear
        tau_r = pin.rnea(mr, dr, theta, dtheta, acc)
        return m_nom, h_nom, jac, bias, tip_nom, m_pl, h_pl, p_s, v_s, tau_r

    def plant(self, q_plant: Array, v_plant: Array) -> tuple[Array, Array]:
        """See :meth:`Engine.plant`: views of this engine's plant ``Data``."""
        mp, dp = self._bound[5], self._bound[6]
        return pin.crba(mp, dp, q_plant, WORLD), pin.nonLinearEffects(mp, dp, q_plant, v_plant)
