"""Pinocchio's passes of one evaluation on one model, in one place.

Eq. (1) and the end-effector kinematics of eqs. (7)-(10) need, at (q_full, q_full'): the joint
space inertia M_full (CRBA), the bias forces h_full = rnea(q, q', 0) (Coriolis, centrifugal,
gravity), and a frame's world position, Jacobian J and bias acceleration Jdot q'. One forward
kinematics pass with zero acceleration leaves Jdot q' in ``data.a``; CRBA in the world
convention leaves the placements and joint Jacobians that the frame queries read.
:meth:`micromacro.model.robot.FlexibleRobot.dynamics_terms` and the closed loop's Pinocchio
engine (:mod:`micromacro.simulation.engine`) both call :func:`dynamics_and_frame`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

Array = NDArray[np.float64]
WORLD = pin.Convention.WORLD
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def dynamics_and_frame(
    model: Any, data: Any, qf: Array, vf: Array, zero: Array, frame_id: int, position_frame: int | None = None
) -> tuple[Array, Array, Array, Array, Array]:
    """(M_full, h_full, J, Jdot q', p) at (qf, vf) on ``data``: J and Jdot q' of frame ``frame_id``,
    p the world position of ``position_frame`` (default: the same frame; the closed loop asks for
    its macro tip, whose position it needs, and reads the end-effector's from its sensor).

    Shapes (nv segment joints): M_full (nv, nv) [kg m^2, ...], h_full (nv,) [N m, N], J (6, nv)
    world-aligned [m/rad, -], Jdot q' (3,) [m/s^2], p (3,) [m]. The arrays are views into
    ``data``: copy them before the next pass on the same ``data``. ``zero``: zeros (nv,).
    """
    pin.forwardKinematics(model, data, qf, vf, zero)  # data.a: Jdot q'
    mf = pin.crba(model, data, qf, WORLD)  # also the world placements and joint Jacobians
    hf = pin.nonLinearEffects(model, data, qf, vf)  # rnea(P q, P q', 0)
    jac = pin.getFrameJacobian(model, data, frame_id, LWA)
    bias = pin.getFrameClassicalAcceleration(model, data, frame_id, LWA).linear
    pos = pin.updateFramePlacement(model, data, frame_id if position_frame is None else position_frame).translation
    return mf, hf, jac, bias, pos
