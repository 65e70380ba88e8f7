"""The singular-perturbation composite controller: slow rigid tracking plus a fast elastic stabiliser.

Siciliano and Book, "A singular perturbation approach to control of lightweight flexible
manipulators", Int. J. Robotics Research 7(4), 1988. With H = M^-1 in blocks over the rigid (1)
and elastic (2) coordinates, f = h - K q - D q' the nonlinear terms without the elastic forces,
and the stiffness K = K~ / eps^2 large, eq. (1) separates into

- the slow subsystem (eps -> 0): the rigid arm, with the elastic coordinates on the quasi-steady
  manifold e_s, where e'' = 0:

      K e_s = (B tau)_2 - f2 - M21 M11^-1 ((B tau_s)_1 - f1)                              (SP1)

- the fast subsystem in e_f = e - e_s about it (the slow state frozen, the fast time scale):

      [e_f; e']' = A_f [e_f; e'] + B_f tau_f,
      A_f = [[0, I], [-H22 K, -H22 D]],  B_f = [0; (H B)_2 S_f]                             (SP2)

  (S_f the actuators of the fast control, by default the macro joints': the macro links' modes
  are theirs to damp).

The composite control is tau = tau_s + S_f tau_f (Siciliano and Book, sec. 3), with

- tau_s the rigid computed torque along the task (:class:`~micromacro.control.computed_torque.RigidComputedTorque`),
- tau_f = -F [e - e_s; e'], F placing the eigenvalues of A_f - B_f F (scipy's ``place_poles``) at
  the designed poles: by default each mode of (SP2) keeps its undamped frequency w_i (the square
  roots of the eigenvalues of H22 K) with the damping ratio ``fast_damping``,
  s = w_i (-zeta_f +- j sqrt(1 - zeta_f^2)).

(SP2) and F are designed at the task's start (the nominal model's M at [q_r(0); e_r(0)]); the
manifold (SP1) is evaluated at each call from the nominal model's M and h at the measured state
(:meth:`micromacro.simulation.plant.Plant.terms`, one Pinocchio pass) and the slow torques.
``tests/test_baselines.py`` checks the eigenvalues of A_f - B_f F, with (SP2) rebuilt from the
robot's mass matrix in the test, against the designed poles.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple, cast

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ControlError
from ..jit import njit
from ..model.robot import FlexibleRobot
from ..simulation.plant import Plant, PlantData, cholesky, cholesky_solve
from .computed_torque import RigidComputedTorque
from .protocol import ControllerData
from .task import Bound, JointGains, JointTask, TaskController, check_task

Array = NDArray[np.float64]


class FastSubsystem(NamedTuple):
    """(SP2) at one configuration: ``a`` A_f (2 ne, 2 ne) [1/s^2, 1/s], ``b`` B_f (2 ne, k)
    [1/(kg s^2)-like: e'' per N m], ``frequencies`` the undamped w_i [rad/s] (ne,), ascending."""

    a: Array
    b: Array
    frequencies: Array


def fast_subsystem(nominal: FlexibleRobot, q: Array, actuators: list[int]) -> FastSubsystem:
    """(SP2) of ``nominal`` at the configuration ``q`` (nq,) for the fast control on the
    ``actuators`` (columns of B)."""
    n, nr, ne = nominal.nq, nominal.n_rigid, nominal.n_elastic
    h = np.linalg.inv(nominal.mass_matrix(q))
    s = slice(nr, n)
    k, d = nominal.stiffness_matrix[s, s], nominal.damping_matrix[s, s]
    hb = h @ nominal.actuation_matrix
    a = np.block([[np.zeros((ne, ne)), np.eye(ne)], [-h[s, s] @ k, -h[s, s] @ d]])
    b = np.vstack([np.zeros((ne, len(actuators))), hb[s][:, actuators]])
    w2 = np.linalg.eigvals(h[s, s] @ k)
    return FastSubsystem(a, b, np.sort(np.sqrt(np.abs(w2.real))))


def designed_poles(frequencies: Array, damping: float) -> Array:
    """w_i (-zeta +- j sqrt(1 - zeta^2)) [1/s] for each frequency w_i [rad/s], (2 ne,)."""
    if not (math.isfinite(damping) and 0.0 < damping < 1.0):
        raise ControlError(f"fast_damping must lie in (0, 1), got {damping!r}", setting="fast_damping")
    root = math.sqrt(1.0 - damping * damping)
    return np.concatenate([w * np.array([-damping + 1j * root, -damping - 1j * root]) for w in frequencies])


def _same_poles(a: ArrayLike, b: ArrayLike, rtol: float = 1e-6) -> bool:
    """Whether the pole sets ``a`` and ``b`` agree to ``rtol`` of the largest magnitude (each pole
    of ``a`` matched to its nearest unmatched one of ``b``)."""
    left = list(np.asarray(b, dtype=complex))
    scale = max(1.0, float(np.max(np.abs(b))))
    for p in np.asarray(a, dtype=complex):
        i = int(np.argmin([abs(p - q) for q in left]))
        if abs(p - left[i]) > rtol * scale:
            return False
        left.pop(i)
    return True


class CompositeModel(NamedTuple):
    """The fast control's constants (read-only arrays): ``nr`` rigid joints, ``k`` K_ee (ne, ne)
    [N/m], ``k_inv`` its inverse, ``d`` D_ee [N s/m], ``b`` B (n, m), ``fast`` the fast
    actuators (k,), ``gain`` F (k, 2 ne) [N m/m, N m s/m]."""

    nr: int
    k: Array
    k_inv: Array
    d: Array
    b: Array
    fast: NDArray[np.int64]
    gain: Array


@njit
def fast_torques(model: CompositeModel, x: Array, m: Array, h: Array, tau: Array) -> bool:
    """tau += S_f tau_f, tau_f = -F [e - e_s; e'] with e_s of (SP1) from the nominal model's M
    (``m``, read) and h (``h``) at x = [q; q'] (2 n,) and the slow torques in ``tau``
    (m,) [N m]. False when M11 is not positive definite."""
    nr, n = model.nr, x.shape[0] // 2
    ne = n - nr
    bt = np.zeros(n)  # B tau_s
    for i in range(n):
        for j in range(tau.shape[0]):
            bt[i] += model.b[i, j] * tau[j]
    f = h.copy()  # f = h - K q - D q' on the elastic rows
    for i in range(ne):
        for k in range(ne):
            f[nr + i] -= model.k[i, k] * x[nr + k] + model.d[i, k] * x[n + nr + k]
    acc = np.empty(nr)  # M11^-1 ((B tau_s)_1 - f1)
    for i in range(nr):
        acc[i] = bt[i] - f[i]
    m11 = np.ascontiguousarray(m[:nr, :nr])
    if not cholesky(m11) or not cholesky_solve(m11, acc):
        return False
    r = np.empty(ne)  # K e_s = (B tau)_2 - f2 - M21 acc   (SP1)
    for i in range(ne):
        s = bt[nr + i] - f[nr + i]
        for k in range(nr):
            s -= m[nr + i, k] * acc[k]
        r[i] = s
    xf = np.empty(2 * ne)
    for i in range(ne):
        s = 0.0
        for k in range(ne):
            s += model.k_inv[i, k] * r[k]
        xf[i] = x[nr + i] - s
        xf[ne + i] = x[n + nr + i]
    for a in range(model.fast.shape[0]):
        s = 0.0
        for c in range(2 * ne):
            s += model.gain[a, c] * xf[c]
        tau[model.fast[a]] -= s
    return True


class CompositeData(ControllerData):
    """:class:`ControllerData` with the slow law's buffers and the nominal plant's (M, h)."""

    def __init__(self, m: int, n: int, slow: ControllerData, plant: PlantData) -> None:
        super().__init__(m, n)
        self.slow, self.plant = slow, plant


class CompositeController(TaskController):
    """The composite controller tau = tau_s + S_f tau_f (module docstring).

    Args:
        nominal: the controller's model (flexible: the design model and the manifold's M, h).
        task: the joint task.
        gains: the slow computed torque's Kp [1/s^2], Kd [1/s] per rigid joint (default ``task.gains``).
        fast_damping: the damping ratio of the designed fast poles [-] (default 0.9).
        fast_poles: instead, the 2 ne poles [1/s] to place (complex pairs conjugate).
        fast_actuators: the actuators of the fast control (names; default: the macro joints').
        plant: the robot whose state is read (default ``nominal``).

    Attributes:
        slow: the slow control (the rigid computed torque on the nominal coordinates).
        fast: (SP2) at the start (:class:`FastSubsystem`); poles: the placed poles [1/s];
        gain: F (k, 2 ne); fast_actuators: their indices (columns of B).
    """

    model: CompositeModel

    kind = "composite"

    def __init__(
        self,
        nominal: FlexibleRobot,
        task: JointTask,
        gains: JointGains | None = None,
        *,
        fast_damping: float = 0.9,
        fast_poles: object = None,
        fast_actuators: list[str] | None = None,
        plant: FlexibleRobot | None = None,
    ) -> None:
        super().__init__(nominal, task, plant)
        check_task(nominal, task)
        if nominal.n_elastic == 0:
            raise ControlError(
                f"the composite controller needs a flexible controller's model; {nominal.name!r} has no elastic "
                "coordinates (use the computed torque)",
                setting="nominal",
            )
        names = list(nominal.actuator_names)
        if fast_actuators is None:
            fast = [j for j, c in enumerate(self.joint) if int(c) in task.macro]
        else:
            unknown = [a for a in fast_actuators if a not in names]
            if unknown:
                raise ControlError(
                    f"fast_actuators: {', '.join(unknown)} is not an actuator; the actuators are {', '.join(names)}",
                    setting="fast_actuators",
                )
            fast = [names.index(a) for a in fast_actuators]
        self.fast_actuators = fast
        self.slow = RigidComputedTorque(nominal, task, gains)
        q0 = task.state(float(task.joints.knots[0]))[0]
        self.fast = fast_subsystem(nominal, q0, fast)
        ne = nominal.n_elastic
        if fast_poles is None:
            self.fast_damping: float | None = float(fast_damping)
            poles = designed_poles(self.fast.frequencies, self.fast_damping)
        else:
            self.fast_damping = None
            poles = np.asarray(fast_poles, dtype=complex).ravel()
            if poles.size != 2 * ne or not np.all(np.isfinite(poles)):
                raise ControlError(
                    f"fast_poles must be {2 * ne} finite poles [1/s] (two per elastic coordinate), got {poles.size}",
                    setting="fast_poles",
                )
        from scipy.signal import place_poles  # here: scipy.signal takes ~1 s to import (every command paid it)

        try:
            with warnings.catch_warnings():  # YT's robustness iterations: the placement is checked below
                warnings.simplefilter("ignore", UserWarning)
                placed = place_poles(self.fast.a, self.fast.b, poles)
        except ValueError as e:
            raise ControlError(
                f"the fast subsystem's poles cannot be placed at {np.round(poles, 3).tolist()} with the actuators "
                f"{[names[j] for j in fast]}: {e}",
                setting="fast_poles",
            ) from None
        self.gain = np.ascontiguousarray(placed.gain_matrix, dtype=np.float64)
        self.poles = np.linalg.eigvals(self.fast.a - self.fast.b @ self.gain)
        if not _same_poles(self.poles, poles):
            raise ControlError(
                f"the fast subsystem's poles could not be placed at {np.round(poles, 3).tolist()} (got "
                f"{np.round(self.poles, 3).tolist()}): choose other fast_poles or fast_actuators",
                setting="fast_poles",
            )
        s = nominal.elastic_index
        k = np.array(nominal.stiffness_matrix[s, s], dtype=np.float64)
        arrays = (  # a tuple: each item keeps its dtype for the model's fields
            k,
            scipy.linalg.inv(k),
            np.array(nominal.damping_matrix[s, s], dtype=np.float64),
            np.array(nominal.actuation_matrix, dtype=np.float64),
            np.array(fast, dtype=np.int64),
            self.gain,
        )
        for a in arrays:
            a.setflags(write=False)
        self.model = CompositeModel(nominal.n_rigid, *arrays)
        self._plant = Plant(nominal)
        self._fast = Bound(fast_torques)

    def __getstate__(self) -> dict[str, object]:
        """The controller without its compiled plant (rebuilt when unpickled)."""
        state = dict(self.__dict__)
        del state["_plant"]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._plant = Plant(self.nominal)

    def create_data(self) -> CompositeData:
        return CompositeData(self.m, self.n, self.slow.create_data(), self._plant.create_data())

    def calc(self, data: ControllerData, t: float, x: Array) -> Array:
        data = cast(CompositeData, data)  # made by create_data
        xn = self.nominal_state(x)
        slow = self.slow.calc(data.slow, t, xn)
        data.tau[:] = slow
        m, h = self._plant.terms(data.plant, xn)
        if not self._fast(self.model, xn, m, h, data.tau):
            raise ControlError(f"the nominal model's M11 is not positive definite at t = {t:.6g} s")
        return data.tau

    def describe(self) -> dict[str, object]:
        out = super().describe()
        out.update(
            kp_per_s2=self.slow.model.kp.tolist(),
            kd_per_s=self.slow.model.kd.tolist(),
            fast_actuators=[self.actuator_names[j] for j in self.fast_actuators],
            fast_frequencies_rad_per_s=self.fast.frequencies.tolist(),
            fast_damping=self.fast_damping,
            fast_poles=[[float(p.real), float(p.imag)] for p in self.poles],
        )
        return out
