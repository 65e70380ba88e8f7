"""The closed loop's static equilibrium: the rest state the controller holds at a given time."""

from __future__ import annotations

import numpy as np
from scipy.optimize import root

from ..control import adaptive
from ..control.controller import ConstraintController
from ..exceptions import (
    MicromacroError,
    OutOfReach,
    SimulationError,
)
from ..model.measurement import coordinate_map
from ..model.robot import FlexibleRobot
from ..threads import one_blas_thread
from .loop import Array, ClosedLoop

_ROUNDING_ULPS = 1e3  # [-] of rounding error the residual may carry at the solution
_POSITION_SCALE = 1.0  # [m, rad] the coordinates' magnitude, for the rounding floor


def _rounding_floor(plant: FlexibleRobot, controller: ConstraintController, q: Array) -> float:
    """[N m] the residual's rounding floor at ``q``: the error term M' kp delta (12, 14) and the
    macro PD term M kp_macro (theta_r - theta) are differences of positions known to about one
    ulp, amplified by the gains (at kp = 1e6 on fig3a the converged residual is 9e-10 N m, 1e4
    times its value at kp = 100); so a high-gain loop's exact rest state is still accepted."""
    try:
        m_prime = float(np.abs(controller.effective_inertia(coordinate_map(plant, controller.nominal) @ q)).max())
    except MicromacroError:  # M' undefined there (a singular partition): no floor, the solve failed
        return 0.0
    m_plant = float(np.abs(plant.mass_matrix(q)).max())  # [kg, kg m^2]
    amplification = controller.gains.kp * m_prime + controller.config.macro_gains.kp * m_plant
    return _ROUNDING_ULPS * float(np.finfo(float).eps) * amplification * _POSITION_SCALE


@one_blas_thread
def closed_loop_equilibrium(
    plant: FlexibleRobot,
    controller: ConstraintController,
    q_guess: Array | None = None,
    t: float | None = None,
    loop: ClosedLoop | None = None,
) -> tuple[Array, Array]:
    """The closed loop's static equilibrium at time ``t`` [s] (default: after the motion), by a
    nonlinear solve of ``B tau(t, q, 0) - h_plant(q, 0) = 0`` (n equations in q). ``loop``: the
    plain closed loop of this plant and controller on its path to evaluate (default: a new one).

    Returns (q, delta) [rad/m, m]. Raises :class:`SimulationError` if no equilibrium is found.
    """
    path = controller.path
    t = path.motion_time + 1.0 if t is None else t
    loop = ClosedLoop(plant, controller, path) if loop is None else loop
    zero = np.zeros(plant.nq)
    if q_guess is None:
        q_guess = loop.plant_configuration(controller.reference.configuration(t))
        if plant.gravity_enabled and plant.n_elastic:
            q_guess = plant.static_equilibrium(q_guess)

    def residual(q: Array) -> Array:
        qdd, *_ = loop.accelerations(t, q, zero)
        return plant.mass_matrix(q) @ qdd  # = B tau - h at rest

    def residual_jacobian(q: Array) -> Array:
        """d(residual)/dq ~ M(q) dq''/dq at q' = 0 (the structured Jacobian's block; the term
        dM/dq q'' vanishes at the rest state)."""
        jac = loop.structured_jacobian(t, np.concatenate([q, zero]))
        return plant.mass_matrix(q) @ jac[plant.nq :, : plant.nq]

    scale = max(1.0, float(np.abs(plant.gravity_vector(q_guess)).max()))  # [N m]
    sol = root(residual, q_guess, method="hybr", options={"xtol": 1e-13})
    worst = float(np.abs(residual(sol.x)).max())
    if worst > 1e-9 * scale and worst > 1e-9 * scale + _rounding_floor(plant, controller, sol.x):
        # hybr's own difference Jacobian can stall where its ~1e-8 steps meet the residual's rounding
        # at high gains (kp = 1e6): once more with the loop's Jacobian
        again = root(residual, q_guess, jac=residual_jacobian, method="hybr", options={"xtol": 1e-13})
        worst_again = float(np.abs(residual(again.x)).max())
        if worst_again < worst:
            sol, worst = again, worst_again
    if worst > 1e-9 * scale and worst > 1e-9 * scale + _rounding_floor(plant, controller, sol.x):
        # no rest state: most often because the path point is beyond the micro arm's reach there
        _check_reach(controller, t, loop.T @ q_guess, loop.T @ sol.x, "no closed-loop rest state")
        raise SimulationError(
            f"no closed-loop static equilibrium found at t = {t:.3f} s: {sol.message}", time=t, state=sol.x
        )
    delta, _ = loop.measure(t, sol.x, zero)
    return sol.x, delta


def _check_reach(controller: ConstraintController, t: float, q_a: Array, q_b: Array, what: str) -> None:
    """Raise OutOfReach when a failed rest solve's path point at ``t`` [s] is beyond the micro
    arm's reach from the start or the end of the solve (controller coordinates ``q_a``, ``q_b``):
    the most common reason there is no rest state."""
    frac = max(controller.reach_fraction(t, q_a), controller.reach_fraction(t, q_b))
    if frac > controller.config.reach_ratio:
        raise OutOfReach(
            f"{what} at t = {t:.3f} s: the path point is {frac * controller.micro_reach:.3f} m from the macro "
            f"tip, {100 * frac:.0f}% of the micro arm's {controller.micro_reach:.3f} m reach "
            f"(limit {100 * controller.config.reach_ratio:.0f}%)",
            time=t,
            joint=controller.nominal.rigid_joints[max(controller.micro_idx)],
        )


@one_blas_thread
def augmented_equilibrium(
    plant: FlexibleRobot,
    controller: ConstraintController,
    q_guess: Array | None = None,
    t: float | None = None,
    extra_guess: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The rest state of the augmented loop (integral action or adaptation) at time ``t`` [s]:
    (q [rad, m], the controller states [z; theta_hat], delta [m]).

    At rest the controller states stop only where the path error is zero (z' = delta, 14i;
    theta_hat' = gamma b^T lambda delta, A3), so the rest state has delta = 0: a nonlinear solve of
    ``B tau - h_plant = 0`` (n equations) and ``delta = 0`` (p) for q and p controller unknowns:
    z with integral action; otherwise theta_hat = theta_0 + gamma b(q)^T eta with eta (p,), the
    point that the gradient law (A3) reaches from the nominal values at a fixed q (the rest before
    t = 0). Starts from the uncompensated rest state (z = 0, theta_hat = theta_0) and the paper's
    estimate G = M' kp delta_st of the term to build (eq. 18), or from ``q_guess`` and
    ``extra_guess`` (a settled state's controller states) when both are given.

    Raises:
        SimulationError: no rest state with zero error found (the message says why).
    """
    path = controller.path
    t = path.motion_time + 1.0 if t is None else t
    loop = ClosedLoop(plant, controller, path)
    n = plant.nq
    zero = np.zeros(n)
    extra0 = loop.rest_extra
    est, nz = loop.estimate, loop.n_integral
    if q_guess is None:
        q_guess = controller.reference.configuration(t)
        if plant.gravity_enabled and plant.n_elastic:
            q_guess = plant.static_equilibrium(q_guess)

    def forces(q: Array, extra: Array) -> Array:
        qdd, *_ = loop.accelerations(t, q, zero, extra)
        return plant.mass_matrix(q) @ qdd  # = B tau - h at rest

    def forces_at_start(q: Array) -> Array:
        return forces(q, extra0)

    if extra_guess is None:
        start = root(forces_at_start, q_guess, method="hybr", options={"xtol": 1e-13})
        q0 = start.x if start.success else q_guess
    else:
        q0 = np.asarray(q_guess, dtype=float)
    delta0, _ = loop.measure(t, q0, zero)
    loop.accelerations(t, q0, zero, extra0)
    m_prime = loop.M_prime.copy()
    g_paper = m_prime @ (controller.gains.kp * delta0)  # (18): the term to build, as the paper measures it

    def directions(q: Array) -> Array:
        """d theta_hat / d eta = gamma b(q)^T (k, p) at rest in q (A3)."""
        assert est is not None
        loop.accelerations(t, q, zero, extra0)
        y_c = adaptive.constraint_regressor(
            est.regressor(q), loop.nominal_mass_matrix, loop.mtilde, controller.partition
        )
        return est.gain * np.linalg.solve(loop.M_prime, y_c).T  # (A3): theta_hat' = gamma b^T s

    def extras(q: Array, unknown: Array) -> Array:
        if nz:
            return np.concatenate([unknown, extra0[nz:]])
        return extra0 + directions(q) @ unknown

    if extra_guess is not None:  # a settled state's: z, or theta_hat's component along gamma b^T
        guess = (
            np.asarray(extra_guess[:nz], dtype=float)
            if nz
            else np.linalg.lstsq(directions(q0), np.asarray(extra_guess, dtype=float) - extra0, rcond=None)[0]
        )
    elif nz:
        guess = np.linalg.solve(m_prime, g_paper) / controller.ki  # M' ki z = G (docs/method.md)
    else:
        d = directions(q0)
        assert est is not None
        y_c = adaptive.constraint_regressor(
            est.regressor(q0), loop.nominal_mass_matrix, loop.mtilde, controller.partition
        )
        guess = np.linalg.lstsq(y_c @ d, g_paper, rcond=None)[0]  # Y_c (theta_hat - theta_0) = G
    scale = max(1.0, float(np.abs(plant.gravity_vector(q0)).max()))  # [N m]
    weight = scale / max(float(np.abs(delta0).max()), 1e-6)  # [N m per m]: both residuals alike

    def residual(u: Array) -> Array:
        q, unknown = u[:n], u[n:]
        delta, _ = loop.measure(t, q, zero)
        return np.concatenate([forces(q, extras(q, unknown)), weight * delta])

    sol = root(residual, np.concatenate([q0, guess]), method="hybr", options={"xtol": 1e-13})
    q, unknown = sol.x[:n], sol.x[n:]
    extra = extras(q, unknown)
    worst = float(np.abs(forces(q, extra)).max())
    delta, _ = loop.measure(t, q, zero)
    floor = _rounding_floor(plant, controller, q) + controller.ki * float(np.abs(m_prime).max()) * 1e-12
    if worst > 1e-9 * scale + floor or float(np.abs(delta).max()) > 1e-9:
        _check_reach(controller, t, loop.T @ q0, loop.T @ q, "no closed-loop rest state with zero error")
        raise SimulationError(
            f"no rest state with zero path error found at t = {t:.3f} s for the augmented loop "
            f"(force residual {worst:.3g} N m, error {float(np.abs(delta).max()):.3g} m): {sol.message}",
            time=t,
            state=sol.x,
        )
    return q, extra, delta
