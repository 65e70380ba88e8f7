"""The rigid-body passes of one closed-loop evaluation behind one small interface.

An engine computes, from the segment-joint states that :func:`micromacro.simulation.kernels.prepare`
wrote into the loop's data, the arrays :func:`micromacro.simulation.kernels.closed_loop` needs (:data:`PASSES`, in that
order): the nominal model's M, h, end-effector Jacobian, Jdot q' and macro-tip position, the plant's
M and h, the measured end-effector position and velocity, and the rigid macro model's RNEA.
:class:`PinocchioEngine` is the library's; another engine (MuJoCo, in ``benchmarks/mujoco_peer.py``)
plugs into :class:`micromacro.simulation.ClosedLoop` in its place. An engine owns its workspaces
(one per loop and thread) and declares the joint order of its models through its projections.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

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

DERIVATIVES = (
    "dh_nom_dq",  # d rnea(q, q', a) / d q_full (nv_nom, nv_nom), nominal model, at the law's a = P_nom q''_law
    "dh_nom_dv",  # d rnea(q, q', a) / d q_full' (nv_nom, nv_nom)
    "dacc_dq",  # d (J a + Jdot q') / d q_full (3, nv_nom): the end-effector's classical acceleration at that a
    "dacc_dv",  # d (J a + Jdot q') / d q_full' (3, nv_nom)
    "dh_plant_dq",  # d rnea(q, q', a) / d q_full (nv_plant, nv_plant) at the plant's a = P q'' (see below)
    "dh_plant_dv",  # d rnea(q, q', a) / d q_full' (nv_plant, nv_plant)
    "dp_sensor_dq",  # d (measured position) / d q_full (3, nv_sensor): the measured point's Jacobian [m/rad]
    "dv_sensor_dq",  # d (measured velocity) / d q_full (3, nv_sensor) [1/s]
    "dtau_rigid_dq",  # d rnea_rigid(theta, theta', acc) / d theta (nr, nr), acc held
    "dtau_rigid_dv",  # d rnea_rigid / d theta' (nr, nr)
    "m_rigid",  # the rigid model's M (nr, nr), upper triangle (d rnea_rigid / d acc)
)  # views of the engine's derivative Data and workspaces: valid until its next derivatives()
Derivatives = tuple[Array, ...]


class Engine(Protocol):
    """What :class:`~micromacro.simulation.ClosedLoop` needs of a rigid-body engine.

    Attributes:
        projections: (P of the plant, P of the nominal model): q_full = P q in the engine's
            joint order, shapes (nv_plant, n) and (nv_nom, n).

    An engine may also declare ``fixed_types = True``: the arrays of :meth:`evaluate` have the
    same types (float64, dimensions, memory layout) at every evaluation, so that the loop binds
    its kernel to them once (:func:`micromacro.simulation.kernels.compiled`) instead of numba
    typing them at each call (~1 us). Without it (the default) the loop dispatches.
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


@runtime_checkable
class EngineWithDerivatives(Protocol):
    """An :class:`Engine` with analytic derivatives, as :class:`PinocchioEngine` has (what
    :meth:`~micromacro.simulation.ClosedLoop.structured_jacobian` and
    :meth:`~micromacro.simulation.ClosedLoop.plant_structured_jacobian` use; engines without them:
    finite differences)."""

    def derivatives(self, *passes_and_accelerations: Array) -> Derivatives: ...

    def plant_derivatives(self, q_plant: Array, v_plant: Array, a_plant: Array) -> tuple[Array, Array]: ...


class PinocchioEngine:
    """Pinocchio's passes on each model's own ``Data`` (the robots' ``data`` stay free for the
    user's queries): the nominal model's :func:`micromacro.model.passes.dynamics_and_frame` (with
    its macro tip's position), the plant's CRBA and RNEA, the measured frame's placement and velocity (the plant's
    end-effector, or the nominal one's with ``nominal-kinematics``), the rigid model's RNEA."""

    fixed_types = True  # the passes are Pinocchio's Data arrays (and a frame's vectors): the same types always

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
        # the derivatives' own Data (the passes' arrays of the evaluation they linearise stay valid)
        self._dn, self._dp, self._dr = mn.createData(), mp.createData(), rigid.createData()
        self._sensor_nominal = sensor[0] is mn
        frame = sensor[0].frames[sensor[2]]
        self._sensor_point = (frame.parentJoint, frame.placement)
        self._ee_point = (
            mn.frames[nom.end_effector_frame_id].parentJoint,
            mn.frames[nom.end_effector_frame_id].placement,
        )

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

    def derivatives(
        self,
        q_plant: Array,
        v_plant: Array,
        q_nom: Array,
        v_nom: Array,
        theta: Array,
        dtheta: Array,
        acc: Array,
        a_plant: Array,
        a_nom: Array,
    ) -> Derivatives:
        """The passes' derivatives at the state :meth:`evaluate` was given (its arguments first,
        in its order), for the closed loop's structured Jacobian
        (:meth:`micromacro.simulation.ClosedLoop.structured_jacobian`), in the order of
        :data:`DERIVATIVES`, on this engine's second set of ``Data`` (the arrays of the last
        :meth:`evaluate` stay valid). All analytic: Pinocchio's RNEA derivatives and the point
        derivatives they leave behind (as after computeForwardKinematicsDerivatives).

        Each model's RNEA is differentiated at an acceleration held fixed, so that M needs no
        derivative of its own: the plant's at its acceleration ``a_plant`` = P q'' [rad/s^2] (eq. 1
        solved for q'': M dq'' = B dtau - d(M q'' + h) at fixed q''), the nominal model's at the
        law's planned ``a_nom`` = P_nom q''_law (the law solves eqs. 6, 8, 10 for q''_law and reads
        C from eq. 12; :func:`micromacro.control.law.constraint_law_derivative`), and the
        end-effector's classical acceleration J a + Jdot q' with it. The measured point's
        position and velocity, the rigid model's RNEA at its acc.
        """
        mn, _, _, _, _, mp, _, _, _, _, mr, _ = self._bound
        dn, dp, dr = self._dn, self._dp, self._dr
        dh_nom_dq, dh_nom_dv, _ = pin.computeRNEADerivatives(mn, dn, q_nom, v_nom, a_nom)  # views of dn
        _, a_dq, a_dv, _ = pin.getPointClassicAccelerationDerivatives(mn, dn, *self._ee_point, LWA)
        if self._sensor_nominal:
            s_dq, s_dv = pin.getPointVelocityDerivatives(mn, dn, *self._sensor_point, LWA)
        dh_plant_dq, dh_plant_dv, _ = pin.computeRNEADerivatives(mp, dp, q_plant, v_plant, a_plant)
        if not self._sensor_nominal:
            s_dq, s_dv = pin.getPointVelocityDerivatives(mp, dp, *self._sensor_point, LWA)
        dtr_dq, dtr_dv, m_r = pin.computeRNEADerivatives(mr, dr, theta, dtheta, acc)
        return dh_nom_dq, dh_nom_dv, a_dq, a_dv, dh_plant_dq, dh_plant_dv, s_dv, s_dq, dtr_dq, dtr_dv, m_r

    def plant_frame_position(self, frame_id: int) -> Array:
        """The world position [m] (3,) of the plant's frame ``frame_id`` at the configuration of
        the last :meth:`evaluate` (from the placements its CRBA left; a view, valid until the next
        evaluation)."""
        mp, dp = self._bound[5], self._bound[6]
        return pin.updateFramePlacement(mp, dp, frame_id).translation

    def plant_derivatives(self, q_plant: Array, v_plant: Array, a_plant: Array) -> tuple[Array, Array]:
        """(d rnea / d q_full, d rnea / d q_full') of the plant at (q_plant, v_plant, a_plant)
        [rad, rad/s, rad/s^2] (segment joints; views of the derivatives' Data, valid until their
        next pass), for the plant's own Jacobian under held torques."""
        mp, dp = self._bound[5], self._dp
        dq, dv, _ = pin.computeRNEADerivatives(mp, dp, q_plant, v_plant, a_plant)
        return dq, dv
