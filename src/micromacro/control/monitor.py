"""Watching the micro arm: the reach and singularity test of :func:`micromacro.control.law.reach_status`
turned into :class:`~micromacro.exceptions.OutOfReach` errors that say when, which joint and how far."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..exceptions import OutOfReach
from . import law

if TYPE_CHECKING:
    from .controller import ConstraintController

Array = NDArray[np.float64]


def check_reach(controller: ConstraintController, t: float, q: Array, m_prime: Array) -> None:
    """Raise :class:`OutOfReach` when the desired point at ``t`` [s] leaves the micro arm's reach
    or the micro arm nears singularity at ``q`` with effective inertia ``m_prime`` (p, p) of
    eq. (12) (thresholds in the controller's config); the test is :func:`law.reach_status`."""
    ctrl = controller
    tip = ctrl.nominal.end_effector_position(q, frame=ctrl.macro_tip_frame)
    p_d = np.ascontiguousarray(ctrl.path.position(t), dtype=np.float64)
    m_prime = np.ascontiguousarray(m_prime, dtype=np.float64)
    ax = np.asarray(ctrl.ax, dtype=np.int64)
    status = law.reach_status(p_d, tip, ax, ctrl.reach_limit, m_prime, ctrl.mobility_min)
    if status == law.OUT_OF_REACH:
        frac = law.reach_distance(p_d, tip, ax) / ctrl.micro_reach
        joint = worst_joint(ctrl, q)
        ang = float(q[ctrl.nominal.rigid_joints.index(joint)])
        raise OutOfReach(
            f"the desired path leaves the micro arm's reach at t = {t:.3f} s: the path point is "
            f"{frac * ctrl.micro_reach:.3f} m from the macro tip, {100 * frac:.1f}% of the micro arm's "
            f"{ctrl.micro_reach:.3f} m reach (limit {100 * ctrl.config.reach_ratio:.0f}%); {joint} = "
            f"{math.degrees(ang):.1f} deg, {math.degrees(abs(math.remainder(ang, math.pi))):.1f} deg from "
            "folding the micro arm straight: the macro arm deviates farther than the micro arm reaches - "
            "slow the motion (smaller w)",
            time=t,
            joint=joint,
        )
    if status == law.CHECK_MOBILITY:  # p > 2: the bound was inconclusive, decide exactly
        status = law.NEAR_SINGULAR if law.mobility(m_prime) < ctrl.mobility_min else law.OK
    if status == law.NEAR_SINGULAR:
        raise OutOfReach(reach_message(ctrl, t, q, law.mobility(m_prime)), time=t, joint=worst_joint(ctrl, q))


def worst_joint(controller: ConstraintController, q: Array) -> str:
    """The micro joint (after the first) whose angle [rad] at ``q`` is nearest to folding the arm
    straight."""
    names = controller.nominal.rigid_joints
    chain = sorted(controller.micro_idx)
    micro = chain[1:] or chain
    dist = [abs(math.remainder(float(q[i]), math.pi)) for i in micro]
    return names[micro[int(np.argmin(dist))]]


def reach_message(controller: ConstraintController, t: float, q: Array, mob: float) -> str:
    """The near-singularity message at ``t`` [s] and ``q``, mobility ``mob`` [m/s^2 per N m]."""
    names = controller.nominal.rigid_joints
    joint = worst_joint(controller, q)
    ang = float(q[names.index(joint)])
    dist = math.degrees(abs(math.remainder(ang, math.pi)))
    return (
        f"the micro arm nears singularity at t = {t:.3f} s: {joint} = {math.degrees(ang):.1f} deg, "
        f"{dist:.1f} deg from folding the micro arm straight; its end-effector mobility fell to "
        f"{mob / controller.mobility0:.3f} of its value at the start (limit {controller.config.singularity_ratio}): "
        "the macro arm deviates farther than the micro arm can reach - slow the motion (smaller w) "
        "or soften the macro law"
    )
