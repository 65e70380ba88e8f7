"""Constraint torques C: the micro actuators as the artificial constraint forces, eqs. (4)-(17).

The controller holds the partition (4) of the actuators and coordinates, its constant blocks (6),
the rigid reference and the macro law; its equations are :mod:`micromacro.control.law`'s, called
with the nominal model's terms from one Pinocchio pass (:meth:`ConstraintController.torques`), as
the closed loop's kernel calls them with its own. The reach and singularity messages are
:mod:`micromacro.control.monitor`'s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError, PathError, SingularPartition
from ..model.robot import FlexibleRobot
from . import law, monitor
from .config import MEASUREMENTS, ControllerConfig, ErrorGains
from .macro import MacroComputedTorque
from .paths import ArcPath, Path
from .reference import RigidReference, micro_reach, solve_reference

__all__ = ["MEASUREMENTS", "ConstraintController", "ControllerConfig", "ErrorGains"]

Array = NDArray[np.float64]


class ConstraintController:
    """The paper's controller: macro computed torque U plus constraint torques C (eq. 13/17).

    Args:
        nominal: the controller's model of the robot (flexible).
        path: the desired end-effector path.
        config: see :class:`ControllerConfig`.
        reference: a precomputed rigid reference (solved from ``config`` when ``None``).
        initial_guess: the macro joint angles [rad] the reference's first solve starts from
            (default: the arm pointed at the first path point); a scenario passes its start pose.

    Attributes (besides the arguments):
        p: constrained axes; ax: those world axes (list).
        c_idx, u_idx: the C and U actuators (columns of B); r1, r2: rows 1 and 2 of (4).
        B22, B22_inv, B12_B22inv, Bbar, B21: the constant blocks of (6).
        simple: B12 = B21 = 0 (the paper robot, B = [I; 0]).
        partition: those blocks as :func:`micromacro.control.law.constraint_law` takes them.
        law_model: the law's constants (:class:`micromacro.control.law.LawModel`: gains, G, axes,
            partition, torque limits, reach thresholds), as the compiled law reads them.
        G: the gravity-compensation term of (17) [N m], shape (p,), read-only.
        gains: kp, kv of (14); reference: the rigid reference; macro_law: the macro torques U.
        macro_tip_frame, macro_tip_frame_id: the first constraint joint along the chain (the
            micro arm's base) and its frame id in the nominal model.
        micro_reach: the micro arm's reach [m]; reach_limit: reach_ratio times it [m].
        mobility0: the mobility of (12) on the reference at t = 0 [m/s^2 per N m];
            mobility_min: singularity_ratio times it.
    """

    def __init__(
        self,
        nominal: FlexibleRobot,
        path: Path,
        config: ControllerConfig | None = None,
        reference: RigidReference | None = None,
        initial_guess: Array | None = None,
    ) -> None:
        self.nominal = nominal
        self.path = path
        self.config = config = config or ControllerConfig()
        if config.measurement not in MEASUREMENTS:
            raise ControlError(f"unknown measurement {config.measurement!r}; valid: {', '.join(MEASUREMENTS)}")
        joints = nominal.actuator_names  # a floating base's unactuated coordinates are no actuators (model/base.py)
        rigid_joints = nominal.rigid_joints
        base_joints = nominal.base_joints
        self.p = p = len(config.axes)
        default = config.constraint_joints == _DEFAULT.constraint_joints  # the paper robot's joint3, joint4
        for j in config.constraint_joints:
            if j not in joints:
                if default:
                    raise ControlError(
                        f"the default constraint joints {list(config.constraint_joints)} are the paper robot's: "
                        f"set constraint_joints (candidates: {', '.join(joints[-p:])}, the last {p} joints; "
                        f"actuated: {', '.join(joints)})",
                        setting="constraint_joints",
                    )
                raise ControlError(f"constraint joint {j!r} is not an actuated joint; actuated: {', '.join(joints)}")
        macro_joints = partition_macro_joints(nominal, config.constraint_joints)
        if len(config.constraint_joints) == p and len(macro_joints) != p:
            msg = macro_count_message([j for j in joints if j not in base_joints], list(config.constraint_joints), p)
            if default:
                msg += (
                    f"; the default constraint joints {list(config.constraint_joints)} are the paper robot's: "
                    f"set constraint_joints (candidates: {', '.join(joints[-p:])}, the last {p} joints)"
                )
            raise ControlError(msg, setting="constraint_joints")
        if len(config.constraint_joints) != p:
            raise SingularPartition(
                f"{len(config.constraint_joints)} constraint actuators for {p} constrained axes: "
                f"choose exactly {p} of {', '.join(joints)}"
            )
        if len(config.micro_angles) != p:
            raise ControlError(
                f"micro_angles needs {p} values (one per constraint joint), got {len(config.micro_angles)}"
            )
        b = nominal.actuation_matrix
        n, m = b.shape
        self.c_idx = [joints.index(j) for j in config.constraint_joints]
        self.u_idx = [i for i in range(m) if i not in self.c_idx]
        bc = b[:, self.c_idx]
        rows2 = [i for i in range(n) if np.any(bc[i] != 0.0)]
        if len(rows2) != p:
            raise SingularPartition(
                f"the constraint actuators {list(config.constraint_joints)} drive {len(rows2)} coordinates, need {p}"
            )
        self.r2 = rows2
        self.r1 = [i for i in range(n) if i not in rows2]
        b11, b12 = b[np.ix_(self.r1, self.u_idx)], b[np.ix_(self.r1, self.c_idx)]
        b21, b22 = b[np.ix_(self.r2, self.u_idx)], b[np.ix_(self.r2, self.c_idx)]
        if abs(np.linalg.det(b22)) < 1e-12:
            raise SingularPartition(f"B22 of constraint joints {list(config.constraint_joints)} is singular")
        self.B22 = b22
        self.B22_inv = np.linalg.inv(b22)  # constant p x p, inverted once
        self.B12_B22inv = b12 @ self.B22_inv
        self.Bbar = b11 - self.B12_B22inv @ b21  # (6)
        self.B21 = b21
        self.simple = not np.any(b12) and not np.any(b21)  # the paper robot: B = [I; 0]
        self.partition = law.Partition(
            _read_only(np.array(self.r1, dtype=np.int64)),
            _read_only(np.array(self.r2, dtype=np.int64)),
            _read_only(np.array(self.B12_B22inv, dtype=np.float64)),
            _read_only(np.array(self.Bbar, dtype=np.float64)),
            _read_only(np.array(b21, dtype=np.float64)),
            _read_only(np.array(self.B22_inv, dtype=np.float64)),
            bool(self.simple),
        )
        self.ax = list(config.axes)
        self._ax = np.array(self.ax, dtype=np.int64)
        self._g = np.zeros(p) if config.G is None else np.array(config.G, dtype=float)
        if self._g.shape != (p,):
            raise ControlError(f"G must have {p} entries, got {self._g.shape}")
        if not np.all(np.isfinite(self._g)):
            raise ControlError(f"G must be finite [N m], got {self._g.tolist()}")
        self.G = self._g.copy()
        self.G.setflags(write=False)  # a closed loop copies it when built: change it with with_G()
        self.gains = config.error_gains
        self.ki = 0.0 if config.integral_gain is None else float(config.integral_gain)  # (14i) [1/s^3]
        if config.torque_limits is not None and len(config.torque_limits) != m:
            raise ControlError(
                f"torque_limits has {len(config.torque_limits)} values for {m} actuators "
                f"({', '.join(nominal.actuator_names)}): one per actuator [N m]",
                setting="torque_limits",
                value=config.torque_limits,
            )
        limits = np.full(m, np.inf) if config.torque_limits is None else np.array(config.torque_limits, float)
        limits.setflags(write=False)
        self.torque_limits = limits  # [N m] (m,), +inf: unlimited
        self.law_model = self._law_model(math.inf, 0.0)  # the reach thresholds: once measured (below)
        # the same joints among the coordinates: the micro (C) joints, the arm's macro joints (the
        # reference solves them), every U actuator's joint (the macro law's rows, in U's order)
        self.micro_idx = micro = [rigid_joints.index(j) for j in config.constraint_joints]
        macro = [rigid_joints.index(j) for j in macro_joints]
        self.macro_idx = [rigid_joints.index(joints[i]) for i in self.u_idx]
        try:
            solve_args = (nominal, path, macro, micro, np.asarray(config.micro_angles, float))
            axes, grid = config.axes, config.reference_grid
            if reference is None and nominal.base.floating:
                from .floating import solve_floating_reference

                reference = solve_floating_reference(*solve_args, axes=axes, grid=grid, initial_guess=initial_guess)
            self.reference = reference or solve_reference(
                *solve_args, sag_correction=config.sag_correction, axes=axes, grid=grid, initial_guess=initial_guess
            )
        except PathError as e:
            if type(path) is ArcPath and path.radius == _DEFAULT_ARC.radius and path.centre == _DEFAULT_ARC.centre:
                raise PathError(
                    f"{e}: the default ArcPath (radius {path.radius:g} m about the origin) is the paper robot's: "
                    "set the path (ArcPath(radius=..., centre=...), LinePath, or in a scenario [path] relative = "
                    "true with start/end offsets from the start pose)"
                ) from None
            raise
        self._check_micro_rank(self.reference.configuration(0.0))
        self.macro_law = MacroComputedTorque(nominal.rigid(), self.reference, self.macro_idx, config.macro_gains)
        self.mobility0 = self.mobility(self.reference.configuration(0.0))
        self.mobility_min = config.singularity_ratio * self.mobility0
        self.macro_tip_frame = rigid_joints[min(micro)]  # the first constraint joint along the chain
        self.macro_tip_frame_id = nominal.frame_id(self.macro_tip_frame)
        self.micro_reach = self._micro_reach()
        self.reach_limit = config.reach_ratio * self.micro_reach
        self._u, self._c = _index(self.u_idx), _index(self.c_idx)  # tau[_u] = U, tau[_c] = C
        # the reach thresholds, measured on the law itself (the mobility at the start), complete its model
        self.law_model = self._law_model(float(self.reach_limit), float(self.mobility_min))

    def __repr__(self) -> str:
        """A few lines: the robot, the path, the partition, the gains and G (not the reference)."""
        axes = "".join("xyz"[a] for a in self.ax)
        g = ", ".join(f"{v:.4g}" for v in self.G)
        return (
            f"ConstraintController(nominal {self.nominal.name!r}, {type(self.path).__name__} of "
            f"{self.path.motion_time:g} s,\n"
            f"  C on {list(self.config.constraint_joints)} for axes {axes}, U on "
            f"{[self.nominal.actuator_names[i] for i in self.u_idx]},\n"
            f"  kp {self.gains.kp:g} 1/s^2, kv {self.gains.kv:g} 1/s, G [{g}] N m, "
            f"measurement {self.config.measurement!r})"
        )

    # ---------------------------------------------------------------------------------------
    def with_G(self, G: Array) -> ConstraintController:
        """The same controller (same reference) with another gravity-compensation term G [N m] (17)."""
        cfg = dataclasses.replace(self.config, G=tuple(float(g) for g in G))
        return ConstraintController(self.nominal, self.path, cfg, reference=self.reference)

    def _law_model(self, reach_limit: float, mobility_min: float) -> law.LawModel:
        """The law's constants (:class:`micromacro.control.law.LawModel`) with the reach
        thresholds ``reach_limit`` [m] and ``mobility_min`` [m/s^2 per N m]."""
        return law.LawModel(
            float(self.gains.kp),
            float(self.gains.kv),
            self.ki,
            _read_only(self._g.copy()),
            _read_only(self._ax.copy()),
            self.partition,
            self.torque_limits,
            _read_only(np.array(self.u_idx, dtype=np.int64)),
            _read_only(np.array(self.c_idx, dtype=np.int64)),
            reach_limit,
            mobility_min,
            self.config.adaptive_parameters is not None,
        )

    def _check_micro_rank(self, q: Array, rtol: float = 1e-6) -> None:
        """Raise :class:`SingularPartition` when the constraint joints cannot move the
        end-effector in some constrained direction at ``q``: their end-effector Jacobian columns
        have rank < p. The message gives the direction(s) (world unit vectors)."""
        jac = self.nominal.end_effector_jacobian(q)[np.ix_(self.ax, self.micro_idx)]
        u, s, _ = np.linalg.svd(jac)
        weak = [k for k in range(self.p) if s[k] <= rtol * max(s[0], 1e-9)]
        if not weak:
            return
        dirs = []
        for k in weak:
            w = np.zeros(3)
            w[self.ax] = u[:, k]
            w *= np.sign(w[np.argmax(np.abs(w))])
            dirs.append([round(float(x), 4) + 0.0 for x in w])
        raise SingularPartition(
            f"the constraint joints {list(self.config.constraint_joints)} cannot move the end-effector "
            f"{self.nominal.end_effector_frame!r} in the direction {' or '.join(map(str, dirs))} (world) at "
            f"the start of the reference: their end-effector Jacobian columns have rank {self.p - len(weak)} "
            f"< p = {self.p} (singular values {np.array2string(s, precision=3)} m/rad); choose other "
            "constraint joints, micro angles or end-effector frame"
        )

    def mobility(self, q: Array) -> float:
        """sigma_min of M'^-1 [m/s^2 per N m] at rest in ``q``: how strongly the C actuators move
        the end-effector (M' of eq. 12 is the end-effector inertia they see; zero at
        singularity), :func:`micromacro.control.law.mobility`."""
        return float(law.mobility(self.effective_inertia(q)))

    def effective_inertia(self, q: Array) -> Array:
        """M' = M2 Mtilde^-1 D (12), shape (p, p), from the nominal model at rest in ``q``."""
        n = self.nominal.nq
        terms = self.nominal.dynamics_terms(q, np.zeros(n))
        z3, zp = np.zeros(3), np.zeros(self.p)
        m_prime, _ = self._law(
            terms.mass_matrix, np.zeros(n), terms.jacobian, z3, z3, np.zeros(len(self.u_idx)), zp, zp
        )
        if m_prime is None:
            raise SingularPartition("Mtilde is singular: the micro arm cannot move the end-effector")
        return m_prime

    def _law(
        self,
        m: Array,
        h: Array,
        jac: Array,
        bias: Array,
        edot: Array,
        u: Array,
        delta: Array,
        ddelta: Array,
        z: Array | None = None,
    ) -> tuple[Array | None, Array]:
        """(M', C) of :func:`micromacro.control.law.constraint_law` ((None, C) when Mtilde is
        singular) from the nominal model's M, h, the end-effector Jacobian (3, n) and Jdot q' (3,),
        Edot (3,), U, the measured (delta, delta') and the integral state z [m s] (p,; zero when
        ``None``; read only with the integral action of ``config.integral_gain``)."""
        p = self.p
        m_prime, c = np.empty((p, p)), np.empty(p)
        ok = law.constraint_law(
            self.law_model,
            np.ascontiguousarray(m, dtype=np.float64),
            np.ascontiguousarray(h, dtype=np.float64),
            np.ascontiguousarray(jac[self.ax], dtype=np.float64),  # A
            np.ascontiguousarray(bias[self.ax], dtype=np.float64),  # Adot q'
            np.ascontiguousarray(edot[self.ax], dtype=np.float64),  # Edot = p_d''
            np.ascontiguousarray(u, dtype=np.float64),
            _vector(delta, p, "delta"),
            _vector(ddelta, p, "ddelta"),
            np.zeros(p) if z is None else _vector(z, p, "z"),
            law.law_work(m.shape[0], p),
            m_prime,
            c,
        )
        return (m_prime if ok else None), c

    def torques(
        self, t: float, q: Array, v: Array, delta: Array, ddelta: Array, z: Array | None = None
    ) -> tuple[Array, Array, Array, Array]:
        """Actuator torques at time ``t`` [s] in state (q, v), eqs. (5)-(17): one Pinocchio pass of
        the nominal model and :func:`micromacro.control.law.constraint_law`, the closed loop's law.
        (The adaptive estimate's gravity correction is the closed loop's:
        :class:`micromacro.simulation.ClosedLoop`.)

        Args:
            delta: path error p_ee - p_d [m] on the constrained axes, shape (p,).
            ddelta: its rate [m/s], shape (p,).
            z: the integral state [m s] (14i), shape (p,) (zero when ``None``).

        Returns:
            (tau [N m] in actuator order, U, C, M'), U shape (m - p,), C shape (p,): the torques
            after the actuators' limits (``config.torque_limits``, :func:`micromacro.control.law.saturate`).
        """
        nom = self.nominal
        terms = nom.dynamics_terms(q, v)
        nr = nom.n_rigid
        u = self.macro_law(t, np.asarray(q[:nr], float), np.asarray(v[:nr], float))
        edot = np.asarray(self.path.acceleration(t), dtype=np.float64)
        m_prime, c = self._law(
            terms.mass_matrix,
            terms.nonlinear_effects,
            terms.jacobian,
            terms.bias_acceleration,
            edot,
            u,
            delta,
            ddelta,
            z,
        )
        if m_prime is None:
            raise SingularPartition(f"Mtilde is singular at t = {t:.4f} s: the micro arm cannot move the end-effector")
        tau = self.actuator_torques(u, c)
        law.saturate(tau, self.torque_limits)  # the effort limits, as the closed loop applies them
        return tau, tau[self._u], tau[self._c], m_prime

    def actuator_torques(self, u: Array, c: Array) -> Array:
        """tau = [U; C] (4) in actuator order [N m], shape (m,), from U (m - p,) and C (p,)."""
        tau = np.empty(len(self.u_idx) + self.p)
        tau[self._u] = u
        tau[self._c] = c
        return tau

    def actuator_torques_series(self, u: Array, c: Array) -> Array:
        """tau = [U; C] in actuator order [N m], shape (N, m), from U (N, m - p) and C (N, p)."""
        tau = np.empty((u.shape[0], len(self.u_idx) + self.p))
        tau[:, self._u] = u
        tau[:, self._c] = c
        return tau

    def split_torques(self, tau: Array) -> tuple[Array, Array]:
        """(U, C) [N m] from tau = [U; C] in actuator order, shape (..., m): the inverse of
        :meth:`actuator_torques` (U (..., m - p), C (..., p))."""
        tau = np.asarray(tau, dtype=float)
        return tau[..., self._u].copy(), tau[..., self._c].copy()

    def _micro_reach(self) -> float:
        """Sum of the micro arm's link lengths [m]: from each constraint joint to the next, and
        from the last to the end-effector (rigid nominal robot at zero angles, :func:`micro_reach`)."""
        return micro_reach(self.nominal, self.micro_idx)

    def reach_fraction(self, t: float, q: Array) -> float:
        """|p_d(t) - macro tip| / micro reach [-] (nominal kinematics at q): 1 is the edge
        (:func:`micromacro.control.law.reach_distance`)."""
        tip = self.nominal.end_effector_position(q, frame=self.macro_tip_frame)
        p_d = np.asarray(self.path.position(t), dtype=np.float64)
        return float(law.reach_distance(p_d, tip, self._ax)) / self.micro_reach

    def check_reach(self, t: float, q: Array, m_prime: Array) -> None:
        """Raise :class:`OutOfReach` when the desired point leaves the micro arm's reach or the
        micro arm nears singularity (thresholds in the config): :func:`micromacro.control.monitor.check_reach`."""
        monitor.check_reach(self, t, q, m_prime)


_DEFAULT = ControllerConfig()
_DEFAULT_ARC = ArcPath()


def partition_macro_joints(nominal: FlexibleRobot, constraint_joints: tuple[str, ...] | list[str]) -> list[str]:
    """The macro joints of the partition (the U actuators): the actuated joints that are neither
    constraint joints nor a floating base's coordinates, in the robot's order."""
    return [j for j in nominal.actuator_names if j not in constraint_joints and j not in nominal.base_joints]


def macro_count_message(joints: list[str], constraint: list[str], p: int) -> str:
    """Why a partition with ``len(joints) - p`` macro joints for ``p`` constrained axes cannot
    work (the rigid reference solves p equations for the macro angles), naming the macro joints
    and what to set."""
    macro = [j for j in joints if j not in constraint]
    if len(macro) > p:
        fix = (
            f"lock {len(macro) - p} of them with locked_joints = {{name = value}} [rad or m] "
            "(load_robot(..., locked_joints=...), --lock NAME=VALUE)"
        )
    else:
        fix = "use fewer constrained axes (axes) or fewer constraint joints, or unlock joints"
    return (
        f"the controller needs as many macro joints as constrained axes ({p}); the macro joints are "
        f"{', '.join(macro) or '(none)'} ({len(macro)}), the constraint joints {', '.join(constraint)}: {fix}"
    )


def _vector(x: object, p: int, what: str) -> Array:
    """``x`` as a float64 array of shape (p,) (ControlError otherwise)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != (p,):
        raise ControlError(f"{what} must have shape ({p},) (one value per constrained axis), got {a.shape}")
    return a


_Scalar = TypeVar("_Scalar", bound=np.generic)


def _read_only(a: NDArray[_Scalar]) -> NDArray[_Scalar]:
    a.setflags(write=False)
    return a


def _index(idx: list[int] | tuple[int, ...]) -> slice | NDArray[np.intp]:
    """A slice for consecutive indices (a view, no gather), an index array otherwise."""
    idx = [int(i) for i in idx]
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx, dtype=np.intp)
