"""The paper's gravity-compensation procedure, eqs. (17)-(19), as docs/method.md reads it ("What G
is and how the rest errors are measured").

1. Run the uncompensated loop (G = 0) until the arm is at rest at the final point of the
   maneuver; delta_st is the rest error there, and G1 = M' kp delta_st (18), M' of eq. (12) from
   that rest state.
2. Run with G1; delta_ss is the rest error left at the final point; G2 = G1 + M' kp delta_ss
   (19), M' from that rest state.
3. The compensated runs are the ones with G1 (Fig. 5) and G2 (Fig. 6).

"At rest" means every coordinate rate below ``rest_velocity`` (with sensor noise, which keeps the
joints jittering: the path error's mean no longer changing,
:func:`micromacro.simulation.sensors.rest_speed`): the macro arm needs about ten seconds after the
motion to settle, longer than the paper's "four time constants" of (14). The closed-loop static
equilibrium at the final point is also available as a direct nonlinear solve
(:func:`closed_loop_equilibrium`); the two must agree.

This module sits above the simulator: the controller never imports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control.controller import ConstraintController
from ..exceptions import ControlError, NotAtRest
from ..model.measurement import coordinate_map
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult
from ..simulation.equilibrium import closed_loop_equilibrium
from ..simulation.integrate import simulate
from ..simulation.sensors import rest_speed
from ..validate import as_float

Array = NDArray[np.float64]
DEFAULT_REST_VELOCITY = 1e-6  # [rad/s, m/s] every coordinate rate below this counts as at rest
DEFAULT_SETTLE = 15.0  # [s] simulated after the motion before checking for rest
DEFAULT_MAX_SETTLE = 120.0  # [s] the longest settle tried (doubling from DEFAULT_SETTLE)


def run_to_rest(
    plant: FlexibleRobot,
    controller: ConstraintController,
    *,
    settle: float = DEFAULT_SETTLE,
    rest_velocity: float = DEFAULT_REST_VELOCITY,
    max_settle: float = DEFAULT_MAX_SETTLE,
    **simulate_options: Any,  # Any: simulate's keyword options, checked there
) -> SimulationResult:
    """Simulate the maneuver and then until the arm is at rest (doubling ``settle`` [s] up to
    ``max_settle`` [s]); raise :class:`NotAtRest` if it never comes to rest.

    Raises:
        ParameterError: ``settle``, ``rest_velocity`` or ``max_settle`` not a number > 0, or
            ``max_settle`` shorter than ``settle`` (before any work).
        NotAtRest: still moving after ``max_settle``.
    """
    settle = as_float(settle, "settle", lo=0.0, lo_open=True, unit="[s]")
    rest_velocity = as_float(rest_velocity, "rest_velocity", lo=0.0, lo_open=True, unit="[rad/s, m/s]")
    max_settle = as_float(max_settle, "max_settle", lo=settle, unit="[s] (at least settle)")
    while True:
        t_final = controller.path.motion_time + settle
        result = simulate(plant, controller, t_final=t_final, **simulate_options)
        speed = rest_speed(result, controller.config.sensors)  # with sensor noise: the mean rate (rest_speed)
        if speed < rest_velocity:
            result.metadata["rest"] = {
                "velocity_tolerance": rest_velocity,
                "final_max_velocity": speed,
                "settle_s": settle,
            }
            return result
        if settle * 2 > max_settle:
            raise NotAtRest(
                f"the arm is not at rest {settle:.0f} s after the motion (max rate {speed:.3g} > {rest_velocity:.1g}); "
                "raise max_settle or the structural damping",
                time=t_final,
                state=np.concatenate([result.q[-1], result.v[-1]]),
            )
        settle *= 2


@dataclass(repr=False)
class Compensation:
    """The outcome of the procedure.

    Attributes:
        delta_st: rest error of the uncompensated loop at the final point [m], shape (p,).
        delta_ss: rest error of the G1 loop at the final point [m], shape (p,).
        G1, G2: the compensation terms of (18) and (19) [N m], shape (p,).
        runs: ``uncompensated``, ``G1`` and (with two stages) ``G2`` results.
    """

    delta_st: Array
    delta_ss: Array | None
    G1: Array
    G2: Array | None
    runs: dict[str, SimulationResult] = field(default_factory=dict)

    def __repr__(self) -> str:
        """One line: the rest errors and gravity terms, the runs by name (not their arrays)."""

        def vec(a: Array | None) -> str:
            return "None" if a is None else "[" + ", ".join(f"{float(v):.4g}" for v in np.ravel(a)) + "]"

        return (
            f"Compensation(delta_st={vec(self.delta_st)} m, delta_ss={vec(self.delta_ss)} m, G1={vec(self.G1)} N m, "
            f"G2={vec(self.G2)} N m, runs={sorted(self.runs)})"
        )


def gravity_term(
    controller: ConstraintController, rest: SimulationResult, delta: Array, plant: FlexibleRobot | None = None
) -> Array:
    """M' kp delta [N m] with M' (12) of the controller's model at the rest state of ``rest``
    (the plant's state mapped to the controller's coordinates, q_nom = T q, when ``plant`` is
    given: :func:`micromacro.model.measurement.coordinate_map`)."""
    q = rest.q[-1]
    if plant is not None:
        q = coordinate_map(plant, controller.nominal) @ q
    m_prime = controller.effective_inertia(q)
    return m_prime @ (controller.gains.kp * np.asarray(delta))


def integral_term(controller: ConstraintController, rest: SimulationResult) -> Array:
    """M' ki z [N m] (p,) at the last sample of ``rest`` (a run with integral action, 14i): at a
    rest with zero error the integral term the law applies, M' (-ki z) in C = B22^-1 [M' w + h'],
    is -G of (17), so M' ki z is the G the paper's procedure estimates (docs/method.md)."""
    states = rest.metadata.get("controller_states")
    if controller.config.integral_gain is None or not isinstance(states, dict):
        raise ControlError("integral_term needs a run with integral action (controller setting integral_gain)")
    z = np.asarray(states["values"][-1][: controller.p], dtype=float)
    return controller.effective_inertia(rest.q[-1]) @ (controller.ki * z)


def compensate(
    plant: FlexibleRobot,
    controller: ConstraintController,
    *,
    stages: int = 2,
    **rest_options: Any,  # Any: run_to_rest's keyword options, checked there
) -> Compensation:
    """Run the paper's procedure: ``stages`` = 1 estimates G from delta_st (Fig. 5), 2 from
    delta_st and delta_ss (Fig. 6). The controller's own G is ignored (started from zero)."""
    if stages not in (1, 2):
        raise ControlError(f"compensation stages must be 1 (delta_st, Fig. 5) or 2 (delta_ss, Fig. 6), got {stages}")
    base = controller.with_G(np.zeros(controller.p))
    first = run_to_rest(plant, base, **rest_options)
    delta_st = first.delta[-1].copy()
    g1 = gravity_term(base, first, delta_st, plant)  # (18)
    second = run_to_rest(plant, base.with_G(g1), **rest_options)
    out = Compensation(delta_st=delta_st, delta_ss=None, G1=g1, G2=None, runs={"uncompensated": first, "G1": second})
    if stages == 2:
        delta_ss = second.delta[-1].copy()
        g2 = g1 + gravity_term(base, second, delta_ss, plant)  # (19)
        out.delta_ss, out.G2 = delta_ss, g2
        out.runs["G2"] = run_to_rest(plant, base.with_G(g2), **rest_options)
    return out


__all__ = ["Compensation", "closed_loop_equilibrium", "compensate", "gravity_term", "integral_term", "run_to_rest"]
