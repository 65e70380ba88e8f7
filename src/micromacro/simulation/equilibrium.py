"""The closed loop's static equilibrium: the rest state the controller holds at a given time."""

from __future__ import annotations

import numpy as np
from scipy.optimize import root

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
) -> tuple[Array, Array]:
    """The closed loop's static equilibrium at time ``t`` [s] (default: after the motion), by a
    nonlinear solve of ``B tau(t, q, 0) - h_plant(q, 0) = 0`` (n equations in q).

    Returns (q, delta) [rad/m, m]. Raises :class:`SimulationError` if no equilibrium is found.
    """
    path = controller.path
    t = path.motion_time + 1.0 if t is None else t
    loop = ClosedLoop(plant, controller, path)
    zero = np.zeros(plant.nq)
    if q_guess is None:
        q_guess = loop.plant_configuration(controller.reference.configuration(t))
        if plant.gravity_enabled and plant.n_elastic:
            q_guess = plant.static_equilibrium(q_guess)

    def residual(q: Array) -> Array:
        qdd, *_ = loop.accelerations(t, q, zero)
        return plant.mass_matrix(q) @ qdd  # = B tau - h at rest

    scale = max(1.0, float(np.abs(plant.gravity_vector(q_guess)).max()))  # [N m]
    sol = root(residual, q_guess, method="hybr", options={"xtol": 1e-13})
    worst = float(np.abs(residual(sol.x)).max())
    if worst > 1e-9 * scale and worst > 1e-9 * scale + _rounding_floor(plant, controller, sol.x):
        # no rest state: most often because the path point is beyond the micro arm's reach there
        frac = max(controller.reach_fraction(t, loop.T @ q_guess), controller.reach_fraction(t, loop.T @ sol.x))
        if frac > controller.config.reach_ratio:
            raise OutOfReach(
                f"no closed-loop rest state at t = {t:.3f} s: the path point is {frac * controller.micro_reach:.3f} m "
                f"from the macro tip, {100 * frac:.0f}% of the micro arm's {controller.micro_reach:.3f} m reach "
                f"(limit {100 * controller.config.reach_ratio:.0f}%)",
                time=t,
                joint=controller.nominal.rigid_joints[max(controller.c_idx)],
            )
        raise SimulationError(
            f"no closed-loop static equilibrium found at t = {t:.3f} s: {sol.message}", time=t, state=sol.x
        )
    delta, _ = loop.measure(t, sol.x, zero)
    return sol.x, delta
