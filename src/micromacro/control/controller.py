"""Constraint torques C: the micro actuators as the artificial constraint forces, eqs. (4)-(17).

With the actuators split as tau = [U; C] (the last p actuators, any choice of them, are C) and
the coordinates split so that B22 (p x p) is the block of B coupling C to the coordinates it
drives (rows 2), eq. (4):

    M = [M1; M2],  h = [h1; h2],  B = [[B11, B12], [B21, B22]]
    Mbar = M1 - B12 B22^-1 M2,  hbar = h1 - B12 B22^-1 h2,  Bbar = B11 - B12 B22^-1 B21   (6)
    Mtilde = [Mbar; A],  htilde = [hbar; Adot q' - Edot],  Btilde = [Bbar; 0],  D = [0; I]  (10)
    M' = M2 Mtilde^-1 D,  h' = M2 Mtilde^-1 (Btilde U - htilde) + h2 - B21 U               (12)
    C = B22^-1 [ M' (-kv delta' - kp delta) - G + h' ]                                    (13, 17)

A = dg/dq is the end-effector Jacobian's constrained rows, Adot q' its bias acceleration and
Edot = p_d''. With an exact model delta'' + kv delta' + kp delta = 0 (14).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ControlError, OutOfReach, SingularPartition
from ..model.robot import FlexibleRobot
from .config import MEASUREMENTS, ControllerConfig, ErrorGains
from .macro import MacroComputedTorque
from .paths import Path
from .reference import RigidReference, solve_reference

__all__ = ["MEASUREMENTS", "ConstraintController", "ControllerConfig", "ErrorGains"]

Array = NDArray[np.float64]


class ConstraintController:
    """The paper's controller: macro computed torque U plus constraint torques C (eq. 13/17).

    Args:
        nominal: the controller's model of the robot (flexible).
        path: the desired end-effector path.
        config: see :class:`ControllerConfig`.
        reference: a precomputed rigid reference (solved from ``config`` when ``None``).
    """

    def __init__(
        self,
        nominal: FlexibleRobot,
        path: Path,
        config: ControllerConfig | None = None,
        reference: RigidReference | None = None,
    ) -> None:
        self.nominal = nominal
        self.path = path
        self.config = config = config or ControllerConfig()
        if config.measurement not in MEASUREMENTS:
            raise ControlError(f"unknown measurement {config.measurement!r}; valid: {', '.join(MEASUREMENTS)}")
        joints = nominal.rigid_joints
        for j in config.constraint_joints:
            if j not in joints:
                raise ControlError(f"constraint joint {j!r} is not an actuated joint; actuated: {', '.join(joints)}")
        self.p = p = len(config.axes)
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
        self._simple = not np.any(b12) and not np.any(b21)  # the paper robot: B = [I; 0]
        self.ax = list(config.axes)
        self.G = np.zeros(p) if config.G is None else np.array(config.G, dtype=float)
        if self.G.shape != (p,):
            raise ControlError(f"G must have {p} entries, got {self.G.shape}")
        if not np.all(np.isfinite(self.G)):
            raise ControlError(f"G must be finite [N m], got {self.G.tolist()}")
        self.G.setflags(write=False)  # a closed loop copies it when built: change it with with_G()
        self.gains = config.error_gains
        micro = list(self.c_idx)
        macro = [i for i in range(nominal.n_rigid) if i not in micro]
        self.reference = reference or solve_reference(
            nominal,
            path,
            macro,
            micro,
            np.asarray(config.micro_angles, float),
            axes=config.axes,
            sag_correction=config.sag_correction,
            grid=config.reference_grid,
        )
        self._check_micro_rank(self.reference.configuration(0.0))
        self.macro_law = MacroComputedTorque(nominal.rigid(), self.reference, macro, config.macro_gains)
        self.mobility0 = self.mobility(self.reference.configuration(0.0))
        self.macro_tip_frame = joints[min(self.c_idx)]  # the first constraint joint along the chain
        self.micro_reach = self._micro_reach()
        self._tip_fid = nominal._frame(self.macro_tip_frame)
        self._u, self._c = _index(self.u_idx), _index(self.c_idx)  # tau[_u] = U, tau[_c] = C

    # ---------------------------------------------------------------------------------------
    def with_G(self, G: Array) -> ConstraintController:
        """The same controller (same reference) with another gravity-compensation term G [N m] (17)."""
        cfg = dataclasses.replace(self.config, G=tuple(float(g) for g in G))
        return ConstraintController(self.nominal, self.path, cfg, reference=self.reference)

    def _check_micro_rank(self, q: Array, rtol: float = 1e-6) -> None:
        """Raise :class:`SingularPartition` when the constraint joints cannot move the
        end-effector in some constrained direction at ``q``: their end-effector Jacobian columns
        have rank < p. The message gives the direction(s) (world unit vectors)."""
        jac = self.nominal.end_effector_jacobian(q)[np.ix_(self.ax, self.c_idx)]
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
        """sigma_min of M'^-1 [m/s^2 per N m]: how strongly the C actuators move the
        end-effector (M' of eq. 12 is the end-effector inertia they see; zero at singularity)."""
        return _mobility(self.effective_inertia(q))

    def effective_inertia(self, q: Array) -> Array:
        """M' = M2 Mtilde^-1 D (12), shape (p, p), from the nominal model at rest in ``q``."""
        m = self.nominal.mass_matrix(q)
        a = self.nominal.end_effector_jacobian(q)[self.ax]
        mt = self._mtilde(m, a)
        d = np.zeros((m.shape[0], self.p))
        d[-self.p :] = np.eye(self.p)
        try:
            x = np.linalg.solve(mt, d)
        except np.linalg.LinAlgError:
            raise SingularPartition("Mtilde is singular: the micro arm cannot move the end-effector") from None
        return m[self.r2] @ x

    def _mtilde(self, m: Array, a: Array) -> Array:
        mbar = m[self.r1] if self._simple else m[self.r1] - self.B12_B22inv @ m[self.r2]
        return np.vstack([mbar, a])

    def torques(self, t: float, q: Array, v: Array, delta: Array, ddelta: Array) -> tuple[Array, Array, Array, Array]:
        """Actuator torques at time ``t`` [s] in state (q, v), eqs. (5)-(17) in numpy.

        This is the readable form; the closed loop evaluates the same equations compiled
        (:mod:`micromacro.simulation.kernels`), and the tests hold the two together.

        Args:
            delta: path error p_ee - p_d [m] on the constrained axes, shape (p,).
            ddelta: its rate [m/s], shape (p,).

        Returns:
            (tau [N m] in actuator order, U, C, M'), U shape (m - p,), C shape (p,).
        """
        nom, p, r2 = self.nominal, self.p, self.r2
        terms = nom.dynamics_terms(q, v)
        m, h = terms.mass_matrix, terms.nonlinear_effects
        a, adq = terms.jacobian[self.ax], terms.bias_acceleration[self.ax]  # A, Adot q'
        nr = nom.n_rigid
        u = self.macro_law(t, np.asarray(q[:nr], float), np.asarray(v[:nr], float))
        hbar = h[self.r1] - self.B12_B22inv @ h[r2]  # (6)
        htilde = np.concatenate([hbar, adq - self.path.acceleration(t)[self.ax]])  # (10), Edot = p_d''
        bt_u = np.concatenate([self.Bbar @ u, np.zeros(p)])  # Btilde U (10)
        d = np.zeros((m.shape[0], p))
        d[-p:] = np.eye(p)  # D = [0; I] (10)
        try:
            sol = np.linalg.solve(self._mtilde(m, a), np.column_stack([d, bt_u - htilde]))
        except np.linalg.LinAlgError:
            raise SingularPartition(
                f"Mtilde is singular at t = {t:.4f} s: the micro arm cannot move the end-effector"
            ) from None
        m_prime = m[r2] @ sol[:, :p]  # M' = M2 Mtilde^-1 D (12)
        h_prime = m[r2] @ sol[:, p] + h[r2] - self.B21 @ u  # h' = M2 Mtilde^-1 (Btilde U - htilde) + h2 - B21 U (12)
        w = -self.gains.kv * np.asarray(ddelta, float) - self.gains.kp * np.asarray(delta, float)  # (14)
        c = np.linalg.solve(self.B22, m_prime @ w + h_prime - self.G)  # (13), (17)
        tau = np.empty(len(self.u_idx) + p)
        tau[self._u] = u
        tau[self._c] = c
        return tau, u, c, m_prime

    def _micro_reach(self) -> float:
        """Sum of the micro arm's link lengths [m]: from each constraint joint to the next, and
        from the last to the end-effector (rigid nominal robot at zero angles)."""
        rigid = self.nominal.rigid()
        q0 = rigid.neutral()
        names = [self.nominal.rigid_joints[i] for i in sorted(self.c_idx)]
        points = [rigid.end_effector_position(q0, frame=n) for n in names] + [rigid.end_effector_position(q0)]
        return float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(points)))

    def reach_fraction(self, t: float, q: Array) -> float:
        """|p_d(t) - macro tip| / micro reach [-] (nominal kinematics at q): 1 is the edge."""
        tip = self.nominal.end_effector_position(q, frame=self.macro_tip_frame)
        return float(np.linalg.norm((self.path.position(t) - tip)[self.ax])) / self.micro_reach

    def check_reach(self, t: float, q: Array, m_prime: Array) -> None:
        """Raise :class:`OutOfReach` when the desired point leaves the micro arm's reach or the
        micro arm nears singularity (thresholds in the config)."""
        frac = self.reach_fraction(t, q)
        if frac > self.config.reach_ratio:
            joint = self._worst_joint(q)
            ang = float(q[self.nominal.rigid_joints.index(joint)])
            raise OutOfReach(
                f"the desired path leaves the micro arm's reach at t = {t:.3f} s: the path point is "
                f"{frac * self.micro_reach:.3f} m from the macro tip, {100 * frac:.1f}% of the micro arm's "
                f"{self.micro_reach:.3f} m reach (limit {100 * self.config.reach_ratio:.0f}%); {joint} = "
                f"{math.degrees(ang):.1f} deg, {math.degrees(abs(math.remainder(ang, math.pi))):.1f} deg from "
                "folding the micro arm straight: the macro arm deviates farther than the micro arm reaches - "
                "slow the motion (smaller w)",
                time=t,
                joint=joint,
            )
        mob = _mobility(m_prime)
        if mob < self.config.singularity_ratio * self.mobility0:
            raise OutOfReach(self._reach_message(t, q, mob), time=t, joint=self._worst_joint(q))

    def _worst_joint(self, q: Array) -> str:
        """The micro joint (after the first) whose angle is nearest to folding the arm straight."""
        names = self.nominal.rigid_joints
        chain = sorted(self.c_idx)
        micro = chain[1:] or chain
        dist = [abs(math.remainder(float(q[i]), math.pi)) for i in micro]
        return names[micro[int(np.argmin(dist))]]

    def _reach_message(self, t: float, q: Array, mob: float) -> str:
        names = self.nominal.rigid_joints
        joint = self._worst_joint(q)
        ang = float(q[names.index(joint)])
        dist = math.degrees(abs(math.remainder(ang, math.pi)))
        return (
            f"the micro arm nears singularity at t = {t:.3f} s: {joint} = {math.degrees(ang):.1f} deg, "
            f"{dist:.1f} deg from folding the micro arm straight; its end-effector mobility fell to "
            f"{mob / self.mobility0:.3f} of its value at the start (limit {self.config.singularity_ratio}): "
            "the macro arm deviates farther than the micro arm can reach - slow the motion (smaller w) "
            "or soften the macro law"
        )


def _mobility(m_prime: Array) -> float:
    """sigma_min(M'^-1) = 1 / sigma_max(M') [m/s^2 per N m] (zero at singularity)."""
    return 1.0 / max(float(np.linalg.svd(m_prime, compute_uv=False).max()), 1e-300)


def _index(idx: list[int] | tuple[int, ...]) -> slice | NDArray[np.intp]:
    """A slice for consecutive indices (a view, no gather), an index array otherwise."""
    idx = [int(i) for i in idx]
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx, dtype=np.intp)
