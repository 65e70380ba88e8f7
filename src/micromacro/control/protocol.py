"""The controller protocol: torques tau = f(t, x) for any plant, in the Model/Data style.

A controller is built for one robot (it checks the robot's coordinates and actuators when it is
composed with a plant) and owns its frozen model; :meth:`TorqueController.create_data` gives the
buffers of one evaluation, :meth:`TorqueController.calc` the actuator torques [N m, N] (m,) at the
time t [s] and state x = [q; q'] (2 n,) of the plant, :meth:`TorqueController.calc_diff` their
derivative d tau / d x (m, 2 n) (for the closed loop's Jacobian: the chain rule of
:mod:`micromacro.simulation.system`). Adding a controller is one module with one subclass (and
its test); ``micromacro.control.CONTROLLERS`` names the library's.

The library's: :class:`~micromacro.control.zero.ZeroTorque`,
:class:`~micromacro.control.open_loop.OpenLoopTorques`, :class:`~micromacro.control.pd.JointPD`,
:class:`~micromacro.control.prescribed.PrescribedMotion`,
:class:`~micromacro.control.function.TorqueFunction` and the paper's
:class:`~micromacro.control.controller.ConstraintController` (integrated by its own compiled closed
loop, :mod:`micromacro.simulation.loop`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot

Array = NDArray[np.float64]

JAC_STEP = 1e-7  # relative forward-difference step of the default calc_diff


class ControllerData:
    """The buffers of one controller evaluation: ``tau`` (m,) [N m, N] and ``dtau`` (m, 2 n)."""

    def __init__(self, m: int, n: int) -> None:
        self.tau = np.zeros(m)
        self.dtau = np.zeros((m, 2 * n))
        self.work: tuple[Array, ...] = ()  # a compiled law's buffers (set by a controller's create_data)


class TorqueController:
    """Base class of the library's controllers (a subclass sets ``kind`` and implements
    :meth:`calc`; :meth:`calc_diff` defaults to forward differences of :meth:`calc`).

    Args:
        robot: the robot the controller is for (its coordinate and actuator names are checked
            against the plant's when simulated).

    Attributes:
        kind: the scenario's ``[controller] kind`` of this controller.
        n, m: the robot's coordinates and actuators.
        coordinate_names, actuator_names: the robot's.
    """

    kind = "controller"

    def __init__(self, robot: FlexibleRobot) -> None:
        if not isinstance(robot, FlexibleRobot):
            raise ControlError(
                f"{type(self).__name__} is built for a robot (micromacro.load_robot), got {type(robot).__name__}"
            )
        self.robot = robot
        self.n = robot.nq
        self.m = int(robot.actuation_matrix.shape[1])
        self.coordinate_names = list(robot.coordinate_names)
        self.actuator_names = list(robot.actuator_names)

    def check_plant(self, plant: FlexibleRobot) -> None:
        """Raise :class:`ControlError` (one line) unless ``plant`` has this controller's
        coordinates and actuators (a controller built for another robot)."""
        if list(plant.coordinate_names) != self.coordinate_names or list(plant.actuator_names) != self.actuator_names:
            raise ControlError(
                f"the {type(self).__name__} was built for a robot with coordinates {self.coordinate_names} and "
                f"actuators {self.actuator_names}; the plant has {list(plant.coordinate_names)} and "
                f"{list(plant.actuator_names)}: build the controller on the plant (or a robot of its structure)"
            )

    def create_data(self) -> ControllerData:
        """New buffers for :meth:`calc` / :meth:`calc_diff`."""
        return ControllerData(self.m, self.n)

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        """The actuator torques [N m, N] (m,) at time ``t`` [s] and state ``x`` = [q; q'] (2 n,)
        (``data.tau``, a view: copy it before the next call)."""
        raise NotImplementedError

    def calc_diff(self, data: ControllerData, t: float, x: Array) -> Array:
        """d tau / d x (m, 2 n) at (t, x) (``data.dtau``): forward differences of :meth:`calc`
        with the relative step 1e-7 max(1, |x_i|) unless the controller has its own."""
        tau0 = np.array(self.calc(data, t, x))
        xi = np.array(x, dtype=np.float64)
        for i in range(xi.size):
            step = JAC_STEP * max(1.0, abs(xi[i]))
            keep = xi[i]
            xi[i] = keep + step
            data.dtau[:, i] = (self.calc(data, t, xi) - tau0) / step
            xi[i] = keep
        self.calc(data, t, x)  # leave data.tau at (t, x)
        return data.dtau

    def describe(self) -> dict[str, object]:
        """The controller's settings for a result's metadata (JSON types)."""
        return {"kind": self.kind}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.robot.name!r}, {self.m} actuators)"


def per_actuator(value: object, controller: TorqueController, what: str, *, minimum: float | None = 0.0) -> Array:
    """A gain or value per actuator (m,): one number for all, a sequence of m numbers, or a
    mapping actuator name -> number (the others 0). :class:`ControlError` naming ``what`` otherwise."""
    names = controller.actuator_names
    if isinstance(value, dict):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ControlError(
                f"{what}: {', '.join(map(str, unknown))} is not an actuator; the actuators are {', '.join(names)}",
                setting=what,
            )
        out = np.array([float(value.get(k, 0.0)) for k in names])
    else:
        try:
            out = np.broadcast_to(np.asarray(value, dtype=float), (len(names),)).copy()
        except (TypeError, ValueError):
            raise ControlError(
                f"{what} must be one number or {len(names)} numbers (one per actuator {', '.join(names)}), "
                f"got {value!r:.60}",
                setting=what,
            ) from None
    if not np.all(np.isfinite(out)) or (minimum is not None and np.any(out < minimum)):
        bound = f" >= {minimum:g}" if minimum is not None else ""
        raise ControlError(f"{what} must be finite{bound}, got {out.tolist()}", setting=what, value=out.tolist())
    return out
