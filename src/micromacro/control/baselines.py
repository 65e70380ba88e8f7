"""The baseline controllers, built for one case: what the paper's method is compared with.

Each baseline tracks the same :class:`~micromacro.control.task.JointTask` (the paper
controller's rigid reference: the micro joints at their reference angles, the macro joints putting
the end-effector on the path; :func:`~micromacro.control.task.joint_task`) on the controller's
model of the robot, and runs on the plant through the controller protocol:

=====================  ====================  =================================================
kind                   class                 what
=====================  ====================  =================================================
``"pd"``               JointPD               joint PD along the reference (no feedforward)
``"computed-torque"``  RigidComputedTorque   rigid computed torque on every rigid joint
``"damping"``          StrainRateDamping     joint PD, feedforward, root strain-rate feedback
``"shaped"``           ShapedComputedTorque  computed torque, macro reference ZV/ZVD-shaped
``"composite"``        CompositeController   slow computed torque, fast elastic stabiliser
``"lqr"``              DiscreteLQR           discrete LQR at ``rate_hz`` about the start
=====================  ====================  =================================================

:func:`build_baseline` makes one from the nominal model and the task, :func:`baselines_for` all
of them from the paper's controller (the form a comparison command needs). docs/controllers.md
gives each one's source, parameters and test.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot
from .composite import CompositeController
from .computed_torque import RigidComputedTorque
from .controller import ConstraintController
from .damping import StrainRateDamping
from .lqr import DiscreteLQR
from .pd import JointPD, collocated_joints
from .protocol import TorqueController
from .shaping import ShapedComputedTorque
from .task import JointGains, JointTask, joint_gains, joint_task

BASELINES: dict[str, type] = {
    "pd": JointPD,
    "computed-torque": RigidComputedTorque,
    "damping": StrainRateDamping,
    "shaped": ShapedComputedTorque,
    "composite": CompositeController,
    "lqr": DiscreteLQR,
}

DEFAULT_RATE_HZ = 1000.0  # [Hz] the LQR's design rate unless given


def joint_pd(
    nominal: FlexibleRobot, task: JointTask, gains: JointGains | None = None, *, plant: FlexibleRobot | None = None
) -> JointPD:
    """The joint PD (:class:`~micromacro.control.pd.JointPD`) along the task's reference (its
    knots, splined the same way: clamped), with kp_j = J_j Kp_j [N m/rad], kd_j = J_j Kd_j
    [N m s/rad] from the task's joint gains (default ``task.gains``) and the rigid arm's inertia
    J_j = M_r(q_r(0))_jj about each actuated joint; built on ``plant`` (default ``nominal``),
    whose joint coordinates it reads."""
    nr = nominal.n_rigid
    if task.n_rigid != nr:
        raise ControlError(f"the task has {task.n_rigid} rigid joints; {nominal.name!r} has {nr}", setting="task")
    g = task.gains if gains is None else joint_gains(gains.kp, gains.kd, nr)
    joint = collocated_joints(nominal)
    q0 = task.state(float(task.joints.knots[0]))[0][:nr]
    inertia = np.diag(nominal.rigid().mass_matrix(q0))
    kp = [float(inertia[c] * g.kp[c]) for c in joint]
    kd = [float(inertia[c] * g.kd[c]) for c in joint]
    times = task.reference.times
    positions = task.reference.joints[:, joint]
    return JointPD(nominal if plant is None else plant, kp, kd, trajectory=(times, positions))


def build_baseline(
    kind: str,
    nominal: FlexibleRobot,
    task: JointTask,
    *,
    plant: FlexibleRobot | None = None,
    gains: JointGains | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    **settings: Any,  # Any: the class's own keyword arguments, checked there
) -> TorqueController:
    """The baseline ``kind`` (:data:`BASELINES`) of ``task`` on the controller's model ``nominal``.

    Args:
        kind: "pd", "computed-torque", "damping", "shaped", "composite" or "lqr".
        nominal: the controller's model of the robot.
        task: the joint task (:func:`~micromacro.control.task.joint_task`).
        plant: the robot whose state the controller reads (default ``nominal``).
        gains: the joint error gains (default ``task.gains``; not used by "lqr").
        rate_hz: the LQR's design rate [Hz] (only "lqr").
        settings: the class's own keyword arguments (``damping_ratio``, ``shaper``, ``modes``,
            ``fast_damping``, ``state_scale``, ...).

    Raises:
        ControlError: an unknown kind (the kinds listed), or the class's own errors.
    """
    if kind not in BASELINES:
        raise ControlError(f"unknown baseline {kind!r}; valid: {', '.join(BASELINES)}", setting="kind")
    valid = settings_of(kind)
    unknown = [k for k in settings if k not in valid]
    if unknown:
        raise ControlError(
            f"baseline {kind!r}: unknown setting(s) {', '.join(unknown)}; valid: {', '.join(valid) or '(none)'}",
            setting=unknown[0],
        )
    if kind == "pd":
        return joint_pd(nominal, task, gains, plant=plant)
    if kind == "lqr":
        return DiscreteLQR(nominal, task, rate_hz, plant=plant, **settings)
    return BASELINES[kind](nominal, task, gains, plant=plant, **settings)


def settings_of(kind: str) -> list[str]:
    """The keyword settings of the baseline ``kind`` besides those :func:`build_baseline` takes
    itself (its class's keyword-only arguments; none for "pd")."""
    if kind == "pd":
        return []
    params = inspect.signature(BASELINES[kind]).parameters.values()  # its __init__'s, without self
    return [p.name for p in params if p.kind is p.KEYWORD_ONLY and p.name not in ("plant", "rate_hz")]


def baselines_for(
    controller: ConstraintController,
    kinds: Iterable[str] = tuple(BASELINES),
    *,
    plant: FlexibleRobot | None = None,
    gains: JointGains | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    settings: Mapping[str, Mapping[str, Any]] | None = None,  # Any: each checked by its kind's class
) -> dict[str, TorqueController]:
    """kind -> baseline for the paper controller's case: its nominal model, its task
    (:func:`~micromacro.control.task.joint_task`, ``gains`` default: its macro PD and error
    gains), read on ``plant``; ``settings``: kind -> that kind's keyword arguments."""
    task = joint_task(controller, gains)
    extra = dict(settings or {})
    unknown = [k for k in extra if k not in BASELINES]
    if unknown:
        raise ControlError(f"settings for unknown baseline(s) {', '.join(unknown)}; valid: {', '.join(BASELINES)}")
    return {
        kind: build_baseline(kind, controller.nominal, task, plant=plant, rate_hz=rate_hz, **dict(extra.get(kind, {})))
        for kind in kinds
    }
