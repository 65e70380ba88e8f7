"""The mutable half of the model/data split: what one user of a robot writes into.

A :class:`~micromacro.model.robot.FlexibleRobot` is fixed at construction (geometry, inertia,
modes, P, K, D, B). Pinocchio's passes (CRBA, RNEA, forward kinematics) write their results into
a ``pinocchio.Data``; a :class:`Workspace` holds one, with the zero buffers the passes need. Give
each thread (or each loop, controller, viewer) its own: ``ws = robot.workspace()``. The robot's
query methods use one workspace per calling thread, created on first use, so a robot can be
shared between threads.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


class Workspace:
    """Pinocchio's ``Data`` of one expanded model, and the zero buffers of its passes.

    Not thread-safe: one per thread. Build it with
    :meth:`micromacro.model.robot.FlexibleRobot.workspace` (or ``Workspace(robot.model)``).

    Attributes:
        model: the expanded rigid-segment ``pinocchio.Model`` (the robot's, shared, not copied).
        data: a new ``pinocchio.Data`` of that model (written by every pass on it).
        zero: zero joint accelerations of the expanded model [rad/s^2, m/s^2], shape (model.nv,),
            read-only (the ``a = 0`` of ``rnea(q, v, 0)`` and of the bias-acceleration pass).
    """

    __slots__ = ("data", "model", "zero")

    def __init__(self, model: Any) -> None:
        self.model = model
        self.data = model.createData()
        zero: NDArray[np.float64] = np.zeros(model.nv)
        zero.setflags(write=False)
        self.zero = zero

    def __repr__(self) -> str:
        return f"Workspace(nq={self.model.nq}, nv={self.model.nv})"
