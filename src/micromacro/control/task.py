"""The baselines' common task: a rest-to-rest joint-space reference with the end-effector on the path.

Every baseline controller (:mod:`micromacro.control.baselines`) tracks the same
:class:`JointTask`, made from the paper's controller by :func:`joint_task`: its rigid reference
(:mod:`micromacro.control.reference`), in which the micro joints keep their reference angles and
the macro joint angles put the end-effector on the path. Without gravity that reference is the
rigid arm's inverse kinematics along the path; with gravity (``sag_correction``, the default
then) the macro angles are those for which the nominal flexible arm, at its static sag with the
joints locked, has the end-effector on the path, so that a joint controller holding the reference
at rest holds the end-effector on the path. The task carries, as compiled cubic splines
(:mod:`micromacro.control.trajectory`, clamped: at rest at both ends),

- q_r(t) [rad] of the rigid joints (the reference's own grid and spline, unchanged),
- e_r(t) [m] of the elastic coordinates: the nominal static sag along it (zero without gravity),

and the joint error gains (:class:`JointGains`) the baselines share by default: on the macro
joints the paper's macro PD (``macro_kp``, ``macro_kd``), on the micro joints its error dynamics
(14) (``kp``, ``kv``).

:func:`inverse_dynamics` is the nominal model's feedforward along the task (eq. 1, actuated rows),
:class:`TaskController` the base class of the baselines: built on the controller's model of the
robot (``nominal``) and reading the plant's state, which may have other elastic coordinates,
through the constant measurement map q_nom = T q_plant of :func:`micromacro.model.measurement.coordinate_map`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError, ParameterError
from ..jit import entry_point
from ..model.measurement import coordinate_map, same_structure
from ..model.robot import FlexibleRobot
from .controller import ConstraintController
from .paths import Path
from .pd import collocated_joints
from .protocol import ControllerData, TorqueController
from .reference import RigidReference
from .trajectory import Spline, evaluate, spline

Array = NDArray[np.float64]


class JointGains(NamedTuple):
    """The joint error dynamics e'' + kd e' + kp e = 0 per rigid joint (e = q_r - q).

    Attributes:
        kp: (n_rigid,) [1/s^2], > 0.
        kd: (n_rigid,) [1/s], > 0.
    """

    kp: Array
    kd: Array


def joint_gains(kp: object, kd: object, n_rigid: int) -> JointGains:
    """:class:`JointGains` from one number or ``n_rigid`` numbers each (read-only arrays);
    :class:`ControlError` naming the gain unless finite and > 0."""
    out = []
    for name, value, unit in (("kp", kp, "[1/s^2]"), ("kd", kd, "[1/s]")):
        try:
            a = np.broadcast_to(np.asarray(value, dtype=float), (n_rigid,)).copy()
        except (TypeError, ValueError):
            raise ControlError(
                f"the joint gain {name} must be one number or {n_rigid} numbers {unit} (one per rigid joint), "
                f"got {value!r:.60}",
                setting=name,
            ) from None
        if not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise ControlError(
                f"the joint gain {name} must be finite and > 0 {unit}, got {a.tolist()}", setting=name, value=a.tolist()
            )
        a.setflags(write=False)
        out.append(a)
    return JointGains(out[0], out[1])


@dataclass(frozen=True)
class JointTask:
    """The rest-to-rest joint-space task (module docstring). Build it with :func:`joint_task`.

    Attributes:
        path: the end-effector path the reference follows.
        reference: the paper controller's rigid reference it is made from.
        joints: q_r(t) [rad] of the rigid joints, a clamped cubic spline (n_rigid columns).
        elastic: e_r(t) [m], the nominal static sag along q_r (n_elastic columns; zero without gravity).
        macro, micro: the macro and micro joints (indices among the rigid joints).
        gains: the joint error gains the baselines use by default (:class:`JointGains`).
    """

    path: Path
    reference: RigidReference
    joints: Spline
    elastic: Spline
    macro: tuple[int, ...]
    micro: tuple[int, ...]
    gains: JointGains

    @property
    def n_rigid(self) -> int:
        """The rigid joints."""
        return int(self.joints.first.shape[0])

    @property
    def n_elastic(self) -> int:
        """The elastic coordinates of the reference's nominal model."""
        return int(self.elastic.first.shape[0])

    @property
    def motion_time(self) -> float:
        """The end of the reference's motion [s] (at rest after it)."""
        return float(self.joints.knots[-1])

    def state(self, t: float) -> tuple[Array, Array, Array]:
        """The reference (q_r, q_r', q_r'') at ``t`` [s] of the nominal coordinates [theta_r; e_r],
        each shape (n_rigid + n_elastic,) [rad, m; /s; /s^2]."""
        nr, ne = self.n_rigid, self.n_elastic
        q, v, a = np.zeros(nr + ne), np.zeros(nr + ne), np.zeros(nr + ne)
        evaluate(self.joints, float(t), q[:nr], v[:nr], a[:nr])
        if ne:
            evaluate(self.elastic, float(t), q[nr:], v[nr:], a[nr:])
        return q, v, a

    def start(self) -> Array:
        """The reference's rest state at the start x_r(0) = [q_r(0); 0] (2 (n_rigid + n_elastic),)."""
        q = self.state(float(self.joints.knots[0]))[0]
        return np.concatenate([q, np.zeros(q.size)])

    def describe(self) -> dict[str, object]:
        """The task for a result's metadata (JSON types)."""
        return {
            "reference": "the paper controller's rigid reference"
            + (" (sag-corrected)" if self.reference.sag_corrected else ""),
            "motion_time_s": self.motion_time,
            "macro": list(self.macro),
            "micro": list(self.micro),
            "micro_angles_rad": self.reference.micro_angles.tolist(),
            "kp_per_s2": self.gains.kp.tolist(),
            "kd_per_s": self.gains.kd.tolist(),
        }


def joint_task(controller: ConstraintController, gains: JointGains | None = None) -> JointTask:
    """The :class:`JointTask` of the paper's controller: its rigid reference and path, its
    macro/micro partition, and by default its gains (macro joints: ``macro_gains``; micro joints:
    the error gains kp, kv of (14))."""
    ref = controller.reference
    macro, micro = tuple(int(i) for i in ref.macro), tuple(int(i) for i in ref.micro)
    nr = ref.joints.shape[1]
    if gains is None:
        kp, kd = np.zeros(nr), np.zeros(nr)
        mg, eg = controller.config.macro_gains, controller.gains
        kp[list(macro)], kd[list(macro)] = mg.kp, mg.kd
        kp[list(micro)], kd[list(micro)] = eg.kp, eg.kv
        gains = joint_gains(kp, kd, nr)
    else:
        gains = joint_gains(gains.kp, gains.kd, nr)
    return task_of(ref, controller.path, gains)


def task_of(reference: RigidReference, path: Path, gains: JointGains) -> JointTask:
    """The :class:`JointTask` of a rigid reference (its grid splined, clamped) and its path."""
    joints = spline(reference.times, reference.joints, "the rigid reference")
    ne = reference.elastic.shape[1]
    elastic = (
        spline(reference.times, reference.elastic, "the reference's static sag")
        if ne
        else spline([0.0], np.zeros((1, 0)), "the reference's static sag")
    )
    return JointTask(
        path,
        reference,
        joints,
        elastic,
        tuple(int(i) for i in reference.macro),
        tuple(int(i) for i in reference.micro),
        gains,
    )


def at_rest_ends(s: Spline, first: Array, last: Array) -> Spline:
    """``s`` with the values ``first``, ``last`` held before and after its knots (read-only)."""
    a, b = np.array(first, dtype=np.float64), np.array(last, dtype=np.float64)
    a.setflags(write=False)
    b.setflags(write=False)
    return Spline(s.knots, s.pieces, a, b)


def inverse_dynamics(nominal: FlexibleRobot, task: JointTask) -> Spline:
    """The nominal model's feedforward torques [N m, N] along the task, a spline (m columns):
    on each knot of the reference, the actuated rows of eq. (1),
    tau_r = (M(q_r) q_r'' + h(q_r, q_r'))_j for the coordinate j each actuator drives
    (:func:`micromacro.control.pd.collocated_joints`), at the reference configuration
    [theta_r; e_r] with its rates and accelerations; interpolated (not-a-knot) between the knots,
    and the static torques (q_r' = q_r'' = 0: gravity) held before and after the motion. Without
    gravity it vanishes at rest; with gravity, at rest, it holds the sagged arm on the reference
    (the elastic rows balance by the sag's definition).

    Raises:
        ControlError: the task's reference has another number of elastic coordinates than ``nominal``.
    """
    check_task(nominal, task)
    joint = collocated_joints(nominal)
    knots = task.joints.knots
    rows = np.empty((knots.size, joint.size))
    for k, t in enumerate(knots):
        q, v, a = task.state(float(t))
        rows[k] = (nominal.mass_matrix(q) @ a + nominal.nonlinear_effects(q, v))[joint]
    s = spline(knots, rows, "the feedforward", at_rest=False)
    rest = [nominal.nonlinear_effects(task.state(float(t))[0], np.zeros(nominal.nq))[joint] for t in knots[[0, -1]]]
    return at_rest_ends(s, rest[0], rest[1])


def check_task(nominal: FlexibleRobot, task: JointTask) -> None:
    """:class:`ControlError` unless ``task`` has ``nominal``'s rigid and elastic coordinates."""
    if task.n_rigid != nominal.n_rigid or task.n_elastic != nominal.n_elastic:
        raise ControlError(
            f"the task's reference has {task.n_rigid} rigid joints and {task.n_elastic} elastic coordinates; the "
            f"controller's model {nominal.name!r} has {nominal.n_rigid} and {nominal.n_elastic}: make the task from "
            "the paper controller of the same nominal model (joint_task)",
            setting="task",
        )


_F64 = np.dtype(np.float64)


def plain(x: object) -> Array:
    """``x`` itself when it is a writable, aligned, C-contiguous float64 vector (the integrators'
    stage arrays), else such a copy: the argument type the bound entry points take."""
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype == _F64 and x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, dtype=np.float64)


class Bound:
    """A compiled function called through its entry point (:func:`micromacro.jit.entry_point`)
    after its first call: numba's type dispatch on a nested NamedTuple model costs some 15 us a
    call. The caller passes arguments of the same types every time (its model, its own buffers,
    a :func:`plain` state and a float time)."""

    def __init__(self, dispatcher: Any) -> None:
        self.dispatcher = dispatcher
        self._entry: Callable[..., Any] | None = None

    def __call__(self, *args: object) -> Any:
        f = self._entry
        if f is not None:
            return f(*args)
        out = self.dispatcher(*args)
        self._entry = entry_point(self.dispatcher, args) or self.dispatcher
        return out

    def __getstate__(self) -> dict[str, object]:
        """The dispatcher only: the entry point is bound again after the first call (a pickled
        controller goes to a worker process)."""
        return {"dispatcher": self.dispatcher}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.dispatcher, self._entry = state["dispatcher"], None


class TaskController(TorqueController):
    """Base class of the baselines: a controller of a :class:`JointTask` designed on ``nominal``.

    Args:
        nominal: the controller's model of the robot (the design model; its rigid joints are the
            task's).
        task: the joint task (:func:`joint_task`).
        plant: the robot whose state the controller reads (default ``nominal``): another
            structure (other modes, shapes) is read through q_nom = T q_plant
            (:func:`micromacro.model.measurement.coordinate_map`, the plant's
            ``elastic_measurement``); the torques are the nominal design's.

    Attributes:
        nominal, task: the arguments.
        joint: the coordinate each actuator drives (m,) (:func:`~micromacro.control.pd.collocated_joints`).
        coordinate_map: T (nominal.nq, plant.nq), or ``None`` when the plant has the nominal coordinates.
        model: the compiled law's constants (each baseline's own NamedTuple, set by the subclass).
    """

    model: tuple[object, ...]

    def __init__(self, nominal: FlexibleRobot, task: JointTask, plant: FlexibleRobot | None = None) -> None:
        super().__init__(nominal if plant is None else plant)
        if task.n_rigid != nominal.n_rigid:
            raise ControlError(
                f"the task has {task.n_rigid} rigid joints; the controller's model {nominal.name!r} has "
                f"{nominal.n_rigid} ({', '.join(nominal.rigid_joints)})",
                setting="task",
            )
        self.nominal = nominal
        self.task = task
        self.joint = collocated_joints(nominal)
        if list(self.robot.actuator_names) != list(nominal.actuator_names):
            raise ControlError(
                f"the plant's actuators {self.actuator_names} differ from the controller's model's "
                f"{list(nominal.actuator_names)}",
                setting="plant",
            )
        self.coordinate_map: Array | None = None
        if plant is not None and plant is not nominal and not same_structure(plant, nominal):
            try:
                t_map = coordinate_map(plant, nominal)
            except ParameterError as e:
                raise ControlError(str(e), setting="plant") from None
            t_map.setflags(write=False)
            self.coordinate_map = t_map
            self._t2 = np.kron(np.eye(2), t_map)  # x_nom = blockdiag(T, T) x

    def nominal_state(self, x: Array) -> Array:
        """The nominal model's state [T q; T q'] (2 nominal.nq,) of the plant's ``x``, a
        :func:`plain` vector."""
        return plain(x) if self.coordinate_map is None else self._t2 @ np.asarray(x, dtype=np.float64)

    def plant_derivative(self, dtau: Array, out: Array) -> Array:
        """d tau / d x_plant (m, 2 n) into ``out`` from d tau / d x_nom ``dtau`` (chain rule
        through blockdiag(T, T))."""
        if self.coordinate_map is None:
            out[:] = dtau
        else:
            np.dot(dtau, self._t2, out=out)
        return out

    def linear_calc(self, torques: Callable[..., None], data: ControllerData, t: float, x: Array) -> Array:
        """:meth:`calc` of a baseline whose compiled ``torques(model, t, x_nom, tau, *data.work)``
        writes its torques (the damping and the LQR: a constant gain about the task)."""
        torques(self.model, float(t), self.nominal_state(x), data.tau, *data.work)
        return data.tau

    def linear_calc_diff(
        self, torques: Callable[..., None], derivative: Array, data: ControllerData, t: float, x: Array
    ) -> Array:
        """:meth:`calc_diff` of such a baseline: its constant ``derivative`` (m, 2 nominal.nq)
        through the coordinate map (``data`` left at (t, x))."""
        self.linear_calc(torques, data, t, x)
        return self.plant_derivative(derivative, data.dtau)

    def describe(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind, "nominal": self.nominal.name, "task": self.task.describe()}
        if self.coordinate_map is not None:
            out["measured_through"] = "coordinate_map"
        return out
