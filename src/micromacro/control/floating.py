"""The rigid reference on a floating base: the generalised Jacobian (issue 27, docs/space.md).

On a free-floating base (no external force, at rest at the start) the system's momentum stays
zero, so the generalised momenta of the unactuated base coordinates b vanish along the motion:

    M_r[b, :] q_r' = 0        (rigid model, zero momentum)

With the micro joints held at their fixed angles and the actuated base coordinates (a free-flying
base's attitude) held constant, the base rates follow from the macro joint rates,
b' = -M_r[b, b]^-1 M_r[b, m] theta_m', and the end-effector velocity is the generalised
Jacobian of Umetani and Yoshida (1989) times them:

    p_ee' = J*(q) theta_m',    J* = J_m - J_b M_r[b, b]^-1 M_r[b, m].

The reference is the solution of p_ee' = p_d'(t) on the constrained axes: an ODE in (b, theta_m)
from the start pose (the arm on the path at t = 0, base at the origin), integrated with
scipy's DOP853 at a tight tolerance and sampled on the reference's grid, then splined as the
fixed-base reference is (:class:`micromacro.control.reference.RigidReference`). The base's
angle is not a function of the arm's (the momentum constraint is not integrable): the base turns
by an amount that depends on the path taken.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..exceptions import ControlError, PathError
from ..model.robot import FlexibleRobot
from .paths import Path
from .reference import RigidReference, _initial_guess, _solve_point

__all__ = ["generalised_jacobian", "solve_floating_reference"]

Array = NDArray[np.float64]
RTOL = 1e-12  # [-] the reference ODE's tolerance (the base's rates are its integral)
ATOL = 1e-13  # [m, rad]


def generalised_jacobian(robot: FlexibleRobot, q: Array, free: list[int], driven: list[int], axes: list[int]) -> Array:
    """J* (len(axes), len(driven)) [m/rad] of the rigid ``robot`` at ``q``: the end-effector
    velocity on ``axes`` per unit rate of the ``driven`` coordinates when the ``free`` ones (the
    unactuated base) move so that their generalised momenta stay zero."""
    m = robot.mass_matrix(q)
    jac = robot.end_effector_jacobian(q)[axes]
    if not free:
        return jac[:, driven]
    coupling = np.linalg.solve(m[np.ix_(free, free)], m[np.ix_(free, driven)])
    return jac[:, driven] - jac[:, free] @ coupling


def solve_floating_reference(
    robot: FlexibleRobot,
    path: Path,
    macro: list[int],
    micro: list[int],
    micro_angles: Array,
    *,
    axes: tuple[int, ...] = (0, 1),
    grid: int = 200,
    initial_guess: Array | None = None,
) -> RigidReference:
    """The rigid reference of a floating-base robot on ``grid + 1`` points of [0, motion_time].

    Args:
        robot: the controller's nominal flexible robot (its rigid version is used).
        path: the desired end-effector path in the inertial frame.
        macro, micro: indices (among the rigid joints) of the arm's macro and micro joints.
        micro_angles: fixed relative angles of the micro joints [rad].
        axes: world axes constrained by the path (p = len(axes)).
        grid: number of grid intervals.
        initial_guess: macro joint angles [rad] to start the first solve from.

    Raises:
        ControlError: gravity on (a falling base has no rest state to start from).
        PathError: the start point out of the arm's reach, or J* singular along the path.
    """
    if robot.gravity_enabled:
        raise ControlError(
            "the rigid reference of a floating base is solved with zero momentum, without gravity: "
            "set gravity = false for a free-floating or attitude-only free-flying base"
        )
    if len(macro) != len(axes):
        raise PathError(
            f"the rigid reference needs as many macro joints as constrained axes ({len(axes)}), got {len(macro)}"
        )
    rigid = robot.rigid()
    names = robot.rigid_joints
    actuated = set(robot.actuator_names)
    free = [names.index(j) for j in robot.base_joints if j not in actuated]
    n = robot.n_rigid
    th = np.zeros(n)
    th[micro] = micro_angles
    guess = (
        np.asarray(initial_guess, dtype=float)
        if initial_guess is not None
        else _initial_guess(robot, path, macro, micro_angles, micro, axes)
    )
    th[macro] = guess[-len(macro) :] if len(guess) > len(macro) else guess
    ax = list(axes)
    th, _ = _solve_point(robot, th, macro, path.position(0.0)[ax], axes, False, 0.0)
    moving = free + list(macro)
    zero = np.zeros(len(free))

    def rates(t: float, y: Array) -> Array:
        q = th.copy()
        q[moving] = y
        m = rigid.mass_matrix(q)
        jac = rigid.end_effector_jacobian(q)[ax]
        a = np.vstack([m[np.ix_(free, moving)], jac[:, moving]])
        return np.linalg.solve(a, np.concatenate([zero, path.velocity(float(t))[ax]]))

    times = np.linspace(0.0, path.motion_time, grid + 1)
    try:
        sol = solve_ivp(rates, (0.0, float(times[-1])), th[moving], method="DOP853", t_eval=times, rtol=RTOL, atol=ATOL)
    except np.linalg.LinAlgError:
        raise PathError(
            "the generalised Jacobian of the floating-base arm is singular along the path: choose other micro "
            "angles or another path"
        ) from None
    if not sol.success:
        raise PathError(f"the floating-base reference did not integrate over the path: {sol.message}")
    joints = np.tile(th, (len(times), 1))
    joints[:, moving] = sol.y.T
    elastic = np.zeros((len(times), robot.n_elastic))
    return RigidReference(times, joints, elastic, list(macro), list(micro), np.asarray(micro_angles, float), False)
