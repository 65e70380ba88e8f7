"""What the closed loop checks and the errors its kernels' statuses stand for.

:class:`~micromacro.simulation.loop.ClosedLoop` refuses a plant whose actuation does not fit the
controller's model (:func:`check_actuation`, eq. M1's B_nom = T B_plant), takes a state as the
kernels do (:func:`state_vector`) and turns a kernel's status code into one error naming the time
and the state (:func:`raise_for_status`, :func:`state_message`); :func:`is_diverged` is the
kernels' divergence test on a stored state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError, Diverged, SimulationError, SingularPartition, StateError
from ..model.robot import FlexibleRobot
from . import kernels
from .plant import DIVERGENCE_LIMIT

if TYPE_CHECKING:
    from .loop import ClosedLoop

Array = NDArray[np.float64]


def check_actuation(plant: FlexibleRobot, nominal: FlexibleRobot, t_map: Array) -> None:
    """The plant's B must drive the actuators the controller's outputs are for: the same shape
    (same structures), or, when the structures differ, the same actuators driving the same
    coordinates as mapped by T (M1): B_nom = T B_plant (B = [I; 0] on both by default).
    :class:`ControlError` otherwise."""
    bp, bn = plant.actuation_matrix, nominal.actuation_matrix
    if (
        bp.shape == bn.shape
        and t_map.shape == (bn.shape[0], bn.shape[0])
        and np.array_equal(t_map, np.eye(bn.shape[0]))
    ):
        return
    if (
        bp.shape[1] != bn.shape[1]
        or plant.actuator_names != nominal.actuator_names
        or not np.allclose(t_map @ bp, bn, rtol=1e-12, atol=1e-12)
    ):
        raise ControlError(
            f"the plant's actuation matrix B has shape {bp.shape}, the controller's model {bn.shape} (actuators "
            f"{plant.actuator_names} and {nominal.actuator_names}): they must drive the same coordinates "
            "with the same actuators"
        )


def raise_for_status(loop: ClosedLoop, status: int, t: float, x: Array) -> None:
    """Raise the error the kernel status ``status`` of ``loop`` stands for at (t [s], x), in one
    line with the time and state: :class:`StateError` (a state of the wrong shape),
    :class:`Diverged`, :class:`SingularPartition` (Mtilde, eq. 10), :class:`SimulationError`
    (the plant's M not positive definite, a non-finite right-hand side); a reach status after the
    controller's exact check (:class:`~micromacro.exceptions.OutOfReach` with the diagnosis)."""
    if status == kernels.BAD_SHAPE:
        raise StateError(f"the state x = [q; q'] must have shape ({2 * loop.n},), got {np.shape(x)}")
    if status == kernels.DIVERGED:
        what = f"diverged: a non-finite state or a rate above {DIVERGENCE_LIMIT:g} rad/s"
        raise Diverged(state_message(what, t, x, loop.plant), time=t, state=x.copy())
    if status == kernels.MTILDE_SINGULAR:
        raise SingularPartition(
            state_message("Mtilde (10) is singular: the micro arm cannot move the end-effector", t, x, loop.plant)
            + "; choose other constraint joints or micro angles, or slow the motion"
        )
    if status == kernels.PLANT_NOT_PD:
        raise SimulationError(
            state_message("the plant's mass matrix is not positive definite", t, x, loop.plant)
            + ": a body without mass or inertia, or a flexible link with too few segments for its modes",
            time=t,
            state=x.copy(),
        )
    if status == kernels.NON_FINITE:
        raise SimulationError(
            state_message("a non-finite right-hand side from a finite state", t, x, loop.plant)
            + f": check the path at t (p_d = {loop.path.position(t).tolist()} m) and G = "
            + f"{loop.controller.G.tolist()}",
            time=t,
            state=x.copy(),
        )
    loop.controller.check_reach(t, loop.T @ x[: loop.n], loop.data.m_prime)  # raises OutOfReach with the diagnosis


def is_diverged(x: object) -> bool:
    """True when ``x`` = [q; q'] (shape (2 n,)) is a diverged state as the loop's kernels define
    it (their DIVERGED status): a non-finite coordinate, or a rate [rad/s, m/s] beyond
    :data:`DIVERGENCE_LIMIT`. False for ``None`` or a state of another shape."""
    if x is None:
        return False
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or a.size == 0 or a.size % 2:
        return False
    return bool(not np.isfinite(a).all() or np.abs(a[a.size // 2 :]).max() > DIVERGENCE_LIMIT)


def state_message(what: str, t: float, x: Array, robot: FlexibleRobot) -> str:
    n = robot.nq
    parts = ", ".join(f"{name}={val:.4g}" for name, val in zip(robot.coordinate_names, x[:n], strict=True))
    return f"{what} at t = {t:.4f} s in state q = [{parts}], |q'|max = {np.abs(x[n : 2 * n]).max():.3g}"


def state_vector(x: object) -> Array:
    """``x`` as the kernels take a state: float64, one dimension, contiguous (:class:`StateError`
    for an array of more dimensions)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise StateError(f"the state x = [q; q'] must be a vector, got an array of shape {a.shape}")
    return a


def forward_jacobian(f: Callable[[float, Array], Array], t: float, x: Array) -> Array:
    """df/dx at (t, x) by forward differences with the relative step 1e-7 max(1, |x_i|)."""
    f0 = f(t, x)
    jac = np.empty((x.size, x.size))
    for i in range(x.size):
        xi = x.copy()
        step = kernels.JAC_STEP * max(1.0, abs(x[i]))
        xi[i] += step
        jac[:, i] = (f(t, xi) - f0) / step
    return jac


def read_only(a: Array) -> Array:
    """A read-only view of ``a``."""
    view = a.view()
    view.setflags(write=False)
    return view
