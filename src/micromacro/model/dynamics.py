"""The numpy query API of a :class:`~micromacro.model.robot.FlexibleRobot`: eq. (1) and the
end-effector kinematics at a given state, from Pinocchio's passes on the expanded model,

    M(q) = P^T M_full(P q) P,   h(q, q') = P^T rnea(P q, P q', 0) + K q + D q'      (1)

with P by columns and h's K q + D q' the compiled :mod:`micromacro.model.projection`'s (the
plant and the closed loop call the same functions), and the linearised analyses on them (natural
frequencies, the static equilibrium under gravity), and the joint limits a configuration is
checked against (the source URDF's ``<limit>``). :class:`RobotDynamics` is the robot's base
class: it runs the passes on the calling thread's :class:`~micromacro.model.workspace.Workspace`
and reads the attributes the robot's constructor sets (declared below).
"""

from __future__ import annotations

import threading
import warnings
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import NDArray

from ..exceptions import FrameNotFound, ParameterError, StateError
from .passes import dynamics_and_frame
from .projection import Csc, modal_vector_of, project_matrix, project_vector_of
from .workspace import Workspace

Array = NDArray[np.float64]
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class DynamicsTerms(NamedTuple):
    """Everything one evaluation of eq. (1) and the end-effector kinematics needs, from one pass.

    Attributes:
        mass_matrix: M(q), shape (nq, nq).
        nonlinear_effects: h(q, q') [N m, N], shape (nq,).
        position: the frame's world position [m], shape (3,).
        jacobian: the Jacobian of that position [m/rad, -], shape (3, nq).
        bias_acceleration: Jdot q' [m/s^2], shape (3,).
    """

    mass_matrix: Array
    nonlinear_effects: Array
    position: Array
    jacobian: Array
    bias_acceleration: Array


class RobotDynamics:
    """M, h, the end-effector's position, Jacobian and bias acceleration, energy and the
    linearised analyses of a :class:`~micromacro.model.robot.FlexibleRobot` (its base class)."""

    model: Any
    projection: Array
    stiffness_matrix: Array
    n_rigid: int
    n_elastic: int
    nq: int
    # set by the robot's constructor: P by columns, [K D], the end-effector's frame id, the
    # coordinates' names, the per-thread workspaces
    _csc: Csc
    _kd: Array
    _frame_id: int
    _coordinate_names: tuple[str, ...]
    _local: threading.local
    _rigid_joints: tuple[str, ...]
    _source: Any  # the source URDF tree (.tree) and its path

    @property
    def elastic_index(self) -> slice:
        return slice(self.n_rigid, self.nq)

    # ------------------------------------------------------------------ workspaces
    def workspace(self) -> Workspace:
        """A new :class:`~micromacro.model.workspace.Workspace` (Pinocchio ``Data`` and zero
        buffers) for this robot's expanded model: for a caller that runs its own Pinocchio passes
        (a loop, a viewer). One per thread."""
        return Workspace(self.model)

    def _workspace(self) -> Workspace:
        """The calling thread's workspace of the query methods (created on first use)."""
        try:
            return self._local.workspace
        except AttributeError:
            ws = self._local.workspace = Workspace(self.model)
            return ws

    @property
    def data(self) -> Any:
        """Deprecated: the calling thread's ``pinocchio.Data`` of the query methods (the next
        query overwrites it). Use ``robot.workspace().data``, your own workspace."""
        warnings.warn(
            "FlexibleRobot.data is deprecated: use robot.workspace() (a Workspace of your own, "
            "with .data and .zero); robot.data is the calling thread's workspace of the query methods",
            DeprecationWarning,
            stacklevel=2,
        )
        return self._workspace().data

    def frame_id(self, name: str) -> int:
        """Pinocchio's id of frame ``name`` in the expanded model; :class:`FrameNotFound` lists the
        frames there are."""
        return self._frame(name)

    @property
    def end_effector_frame_id(self) -> int:
        """Pinocchio's id of the end-effector frame."""
        return self._frame_id

    def _frame(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise FrameNotFound(name, [f.name for f in self.model.frames if "__" not in f.name])
        ids = [i for i, f in enumerate(self.model.frames) if f.name == name]
        if len(ids) > 1:  # a fixed joint named as a link (Z1's gripperStator): the link's frame
            return self.model.getFrameId(name, pin.FrameType.BODY)
        return ids[0]

    def _check(self, x: object, what: str) -> Array:
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise StateError(f"{what} must be a numeric array of shape ({self.nq},), got {x!r}") from None
        if a.shape != (self.nq,):
            raise StateError(
                f"{what} must have shape ({self.nq},) for coordinates {list(self._coordinate_names)}, got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            bad = [self._coordinate_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise StateError(f"{what} is not finite at {', '.join(bad)}")
        return a

    def full_configuration(self, q: Array) -> Array:
        """The expanded model's configuration ``P q`` [rad], shape (model.nq,)."""
        return self.projection @ self._check(q, "q")

    # ------------------------------------------------------------------ joint limits
    def joint_limits(self) -> dict[str, tuple[float, float] | None]:
        """Rigid joint -> its URDF ``<limit lower upper>`` [rad or m]; ``None`` for a continuous
        joint or one without limits."""
        from .frames import joint_limits

        joints = {j.get("name"): j for j in self._source.tree.getroot().findall("joint")}
        return {n: joint_limits(joints[n]) if n in joints else None for n in self._rigid_joints}

    def outside_limits(self, q: Array) -> list[str]:
        """One line per rigid joint of ``q`` outside its limits: ``"joint = value outside
        [lower, upper] rad"`` (an empty list when ``q`` is within them)."""
        q = self._check(q, "q")
        out = []
        for i, (name, lim) in enumerate(self.joint_limits().items()):
            if lim is not None and not (lim[0] - 1e-9 <= q[i] <= lim[1] + 1e-9):
                out.append(f"{name} = {q[i]:.6g} outside [{lim[0]:.6g}, {lim[1]:.6g}]")
        return out

    def default_pose(self) -> Array:
        """A configuration within the joint limits, zero deflection, shape (nq,): each joint at 0
        when 0 lies in the middle 80 % of its range (or it has none), else at the middle of its
        range [rad or m]."""
        q = self.neutral()
        for i, lim in enumerate(self.joint_limits().values()):
            if lim is None:
                continue
            lo, hi = lim
            if not (lo + 0.1 * (hi - lo) <= 0.0 <= hi - 0.1 * (hi - lo)):
                q[i] = 0.5 * (lo + hi)
        return q

    # ------------------------------------------------------------------ API
    def neutral(self) -> Array:
        """Zero joint angles and zero deflection, shape (nq,)."""
        return np.zeros(self.nq)

    def mass_matrix(self, q: Array) -> Array:
        """M(q) [kg m^2, kg m, kg], shape (nq, nq), from Pinocchio's CRBA (eq. 1)."""
        qf = self.full_configuration(q)
        return project_matrix(pin.crba(self.model, self._workspace().data, qf), self._csc)

    def nonlinear_effects(self, q: Array, v: Array) -> Array:
        """h(q, q') = Coriolis/centrifugal + gravity (if on) + K e + D e' [N m, N], shape (nq,)."""
        q, v = self._check(q, "q"), self._check(v, "v")
        ws = self._workspace()
        return self._modal_vector(pin.rnea(ws.model, ws.data, self.projection @ q, self.projection @ v, ws.zero), q, v)

    def _modal_vector(self, h_full: Array, q: Array, v: Array) -> Array:
        """h = P^T h_full + K q + D q' (1) [N m, N] (n,) from the expanded model's RNEA ``h_full``."""
        return modal_vector_of(h_full, self._csc, self._kd, np.concatenate([q, v]))

    def gravity_vector(self, q: Array) -> Array:
        """Generalised gravity forces [N m, N], shape (nq,) (zero with gravity off)."""
        qf = self.full_configuration(q)
        return project_vector_of(pin.computeGeneralizedGravity(self.model, self._workspace().data, qf), self._csc)

    def end_effector_position(self, q: Array, frame: str | None = None) -> Array:
        """Position of the frame (default: the end-effector) in the world [m], shape (3,)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        data = self._workspace().data
        pin.framesForwardKinematics(self.model, data, qf)
        return data.oMf[fid].translation.copy()

    def end_effector_jacobian(self, q: Array, frame: str | None = None) -> Array:
        """Jacobian of the frame's world position [m/rad, -], shape (3, nq)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        j = pin.computeFrameJacobian(self.model, self._workspace().data, qf, fid, _LWA)
        return j[:3] @ self.projection

    def end_effector_bias_acceleration(self, q: Array, v: Array, frame: str | None = None) -> Array:
        """Jdot q' [m/s^2], shape (3,): the frame's acceleration at zero q''."""
        fid = self._frame_id if frame is None else self._frame(frame)
        qf = self.full_configuration(q)
        vf = self.projection @ self._check(v, "v")
        ws = self._workspace()
        pin.forwardKinematics(ws.model, ws.data, qf, vf, ws.zero)
        return pin.getFrameClassicalAcceleration(ws.model, ws.data, fid, _LWA).linear.copy()

    def dynamics_terms(self, q: Array, v: Array, frame: str | None = None) -> DynamicsTerms:
        """M, h, the frame's position, Jacobian and Jdot q' at (q, q') from one Pinocchio pass
        (the same numbers as :meth:`mass_matrix`, :meth:`nonlinear_effects`,
        :meth:`end_effector_position`, :meth:`end_effector_jacobian` and
        :meth:`end_effector_bias_acceleration`, which make five passes)."""
        fid = self._frame_id if frame is None else self._frame(frame)
        q, v = self._check(q, "q"), self._check(v, "v")
        qf, vf = self.projection @ q, self.projection @ v
        ws = self._workspace()
        mf, hf, jac, bias, pos = dynamics_and_frame(ws.model, ws.data, qf, vf, ws.zero, fid)
        return DynamicsTerms(
            project_matrix(mf, self._csc),
            self._modal_vector(hf, q, v),
            pos.copy(),
            jac[:3] @ self.projection,
            bias.copy(),
        )

    def frame_placement(self, q: Array, frame: str) -> pin.SE3:
        """World placement of any frame of the expanded model (segments included)."""
        fid = self._frame(frame)
        data = self._workspace().data
        pin.framesForwardKinematics(self.model, data, self.full_configuration(q))
        return data.oMf[fid].copy()

    def energy(self, q: Array, v: Array) -> float:
        """Total mechanical energy [J]: kinetic + gravity potential + elastic ``e^T K e / 2``."""
        q = self._check(q, "q")
        v = self._check(v, "v")
        kinetic = 0.5 * float(v @ self.mass_matrix(q) @ v)
        potential = float(pin.computePotentialEnergy(self.model, self._workspace().data, self.projection @ q))
        return kinetic + potential + 0.5 * float(q @ self.stiffness_matrix @ q)

    def natural_frequencies(self, q: Array, locked: bool = True) -> Array:
        """Natural frequencies [Hz], ascending, linearised at ``q`` without gravity stiffness.

        Args:
            q: configuration, shape (nq,).
            locked: clamp the actuated joints (the elastic block of M and K); otherwise the
                joints are free and the zero frequencies of the rigid motion are dropped.
        """
        m = self.mass_matrix(q)
        k = self.stiffness_matrix
        if self.n_elastic == 0:
            return np.zeros(0)
        if locked:
            s = self.elastic_index
            w2 = scipy.linalg.eigh(k[s, s], m[s, s], eigvals_only=True)
        else:
            w2 = scipy.linalg.eigh(k, m, eigvals_only=True)
            w2 = np.sort(w2)[self.n_rigid :]
        return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * np.pi)

    def static_equilibrium(self, q: Array, tol: float = 1e-12, max_iter: int = 50, warm: bool = False) -> Array:
        """``q`` with the elastic coordinates at rest under gravity, joints locked at ``q``'s
        angles: solves ``K e + g_e(theta, e) = 0`` by Newton's method with the exact Jacobian
        ``K + P^T (dg/dq_full) P`` (Pinocchio's gravity derivatives). ``tol``: on the residual,
        relative to the elastic gravity load (and at least 1 N); ``warm``: start from ``q``'s own
        elastic coordinates instead of zero."""
        q = self._check(q, "q").copy()
        s = self.elastic_index
        k = self.stiffness_matrix[s, s]
        if not warm:
            q[s] = 0.0
        model, data, p, pt = self.model, self._workspace().data, self.projection[:, s], self.projection[:, s].T
        for _ in range(max_iter):
            qf = p.dot(q[s]) + self.projection[:, : self.n_rigid].dot(q[: self.n_rigid])
            g = pt.dot(pin.computeGeneralizedGravity(model, data, qf))
            r = k.dot(q[s]) + g
            if not np.all(np.isfinite(r)):
                break
            if np.linalg.norm(r) < tol * max(1.0, float(np.linalg.norm(g))):
                return q
            jac = k + pt.dot(pin.computeGeneralizedGravityDerivatives(model, data, qf)).dot(p)
            q[s] -= np.linalg.solve(jac, r)
        raise ParameterError("static equilibrium did not converge: is the structure too soft for its load?")
