"""The sampled-data loop between its samples: one integrator state carried across the holds.

Between two control samples the plant runs alone under the held torque (zero-order hold):

    x' = f(x, tau) = [q'; M(q)^-1 (B tau - h(q, q'))]                                   (1)

Not stiff over one hold: the loop's stiff pole (-1.4e4 to -2e4 1/s on the paper's arm) is the
controller's, and the controller acts only at the samples; the plant's own fastest eigenvalue is
its highest elastic frequency. :class:`CarriedHolds` integrates it with one integrator state for
the whole run (no restart at a sample):

- **the law at a sample** t_k is one closed-loop evaluation at (t_k, x_k) (the loop's kernel,
  :meth:`~micromacro.simulation.loop.ClosedLoop.evaluate`): the law's torque tau_k and, from the
  same passes, f(x_k, tau_k) with M's Cholesky factor at x_k;
- **a change of the applied torque** at a state x (a new sample, the switch inside a hold of a
  fractional delay) changes f by [0; M^-1 B (tau' - tau)]: one solve with the factor at x
  (:func:`switch_torque`), no evaluation;
- **the steps** are an explicit embedded Runge-Kutta pair on the plant alone, each step
  min(the step control's proposal, the time to the next switch), the proposal carried from hold to
  hold (scipy's step control: safety 0.9, factors 0.2-10): a hold shorter than the accurate step is
  one step. The last stage of a step that ends at a sample (f at its end under the held torque,
  for the error estimate) is the law's evaluation there switched back to the held torque, so a
  hold of one RK23 step costs the law and two plant evaluations;
- **the method** is the lowest order that suits the hold, from the plant's eigenvalues at the
  start (:func:`choose_hold_method`): **RK23** (Bogacki-Shampine 3(2), 3 stages) when the period
  is short against the plant (T rho <= :data:`RK23_RHO_T`, rho its spectral radius), **RK45**
  (Dormand-Prince 5(4), 6 stages) up to T rho <= :data:`RK45_RHO_T`, **DOP853** (12 stages)
  beyond, each only where one step of the period lies in its stability region for every
  decaying or oscillating eigenvalue; a hold that takes more than :data:`MAX_STEPS` steps moves
  the run to the next order (one-way: the higher order is then the cheaper). The bounds on T rho
  are accuracy's: RK23's one step per 1 ms hold at T rho = 0.035 (fig3a with 5 kg m^2 of rotor
  inertia) passes its error test at rtol 1e-6 but leaves 6e-6 of the final error, against 1e-13
  with the higher orders. The **compiled Radau**
  (:class:`~micromacro.simulation.radau.CompiledRadau`) carried across the holds (its bound moved
  to each switch, f and the Jacobian's torque updated there) when a hold is longer than every
  explicit method's stability limit.

The outputs between the ends of a step come from the method's own interpolant (RK23's cubic,
DOP853's 7th-order one with its three extra stages, Radau's collocation polynomial). The
scheme it replaces (one solve_ivp per hold, restarted) is kept as the reference:
``simulate(..., holds="restart")``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.integrate._ivp.rk import RK23, RK45, RungeKutta

from ..control.protocol import TorqueController
from ..exceptions import BudgetExceeded, Diverged, ParameterError, SimulationError
from ..jit import njit
from . import explicit, kernels
from .loop import ClosedLoop, state_message
from .methods import Eigenvalues
from .plant import Plant, cholesky_solve

Array = NDArray[np.float64]

HOLD_METHODS = ("RK23", "RK45", "DOP853", "Radau")
RK23_RHO_T = 0.02  # the largest T rho (period x the plant's spectral radius) at which RK23 is chosen
RK45_RHO_T = 0.3  # ... RK45
MAX_STEPS = 4  # a hold taking more steps than this moves the run to the next explicit method (RK23, RK45, DOP853)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0  # scipy's step control


class Tableau(NamedTuple):
    """An explicit embedded Runge-Kutta pair as the holds step it (scipy's coefficients): ``a``
    (rows, rows) with the first-same-as-last row, ``b``, the stage times ``c``, the error weights
    ``e`` (and ``e3``: DOP853's second estimator), the interpolant's ``p`` (None: DOP853's own,
    three extra stages), ``stages`` (the last one evaluated at the step's end), ``exponent``
    -1 / (the estimator's order + 1), ``rows`` of the stage array."""

    a: Array
    b: Array
    c: list[float]
    e: Array
    e3: Array | None
    p: Array | None
    stages: int
    exponent: float
    rows: int


def _scipy_pair(method: type[RungeKutta]) -> Tableau:
    """The :class:`Tableau` of one of scipy's RungeKutta classes (RK23, RK45)."""
    s = method.n_stages
    return Tableau(
        a=np.ascontiguousarray(method.A, dtype=np.float64),
        b=np.ascontiguousarray(method.B, dtype=np.float64),
        c=[float(c) for c in method.C],
        e=np.ascontiguousarray(method.E, dtype=np.float64),
        e3=None,
        p=np.ascontiguousarray(method.P, dtype=np.float64),
        stages=s,
        exponent=-1.0 / (method.error_estimator_order + 1),
        rows=s + 1,
    )


TABLEAUX = {
    "RK23": _scipy_pair(RK23),  # Bogacki-Shampine 3(2)
    "RK45": _scipy_pair(RK45),  # Dormand-Prince 5(4)
    "DOP853": Tableau(
        a=explicit.A,
        b=explicit.B,
        c=explicit.C_STAGES,
        e=explicit.E5,
        e3=explicit.E3,
        p=None,
        stages=explicit.N_STAGES,
        exponent=explicit.ERROR_EXPONENT,
        rows=16,  # the 12 stages, f_new, the interpolant's 3 extra stages
    ),
}
NEXT = {"RK23": "RK45", "RK45": "DOP853"}  # the move when a hold takes more than MAX_STEPS steps


# ----------------------------------------------------------------------------- compiled algebra
@njit
def moved_torque(chol: Array, b: Array, tau_from: Array, tau_to: Array, f: Array) -> bool:
    """f = [q'; q''] (2 n,) under ``tau_from`` -> under ``tau_to`` [N m] at the same state:
    q'' += M^-1 B (tau_to - tau_from), M's Cholesky factor ``chol`` (lower triangle) at the state.
    False when a pivot is not positive."""
    n = b.shape[0]
    col = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(b.shape[1]):
            s += b[i, j] * (tau_to[j] - tau_from[j])
        col[i] = s
    if not cholesky_solve(chol, col):
        return False
    for i in range(n):
        f[n + i] += col[i]
    return True


@njit
def switch_torque(chol: Array, b: Array, tau_from: Array, tau_to: Array, f: Array) -> bool:
    """:func:`moved_torque`, then ``tau_from`` holds ``tau_to`` (f untouched when they are equal)."""
    same = True
    for j in range(b.shape[1]):
        if tau_to[j] != tau_from[j]:
            same = False
    if same:
        return True
    ok = moved_torque(chol, b, tau_from, tau_to, f)
    for j in range(b.shape[1]):
        tau_from[j] = tau_to[j]
    return ok


@njit
def embedded_error_norm(K: Array, e: Array, h: float, y: Array, y_new: Array, rtol: float, atol: Array) -> float:
    """scipy's RK error norm: rms of h K^T e over the scale atol + max(|y|, |y_new|) rtol."""
    n = y.shape[0]
    acc = 0.0
    for i in range(n):
        err = 0.0
        for j in range(e.shape[0]):
            err += K[j, i] * e[j]
        err *= h / (atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol)
        acc += err * err
    return math.sqrt(acc / n)


@njit
def rk_values(K: Array, p: Array, h: float, y_old: Array, t_old: float, ts: Array, out: Array, col: int) -> None:
    """scipy's RK interpolant (RkDenseOutput: y_old + h (K^T P) [x, x^2, ...], x = (t - t_old) / h)
    at the times ``ts`` into columns col, col + 1, ... of ``out`` (n, N)."""
    n = y_old.shape[0]
    for k in range(ts.shape[0]):
        x = (ts[k] - t_old) / h
        for i in range(n):
            v = 0.0
            xp = 1.0
            for r in range(p.shape[1]):
                xp *= x
                q = 0.0
                for j in range(K.shape[0]):
                    q += K[j, i] * p[j, r]
                v += q * xp
            out[i, col + k] = y_old[i] + h * v


# ----------------------------------------------------------------------------- stability
def stability_function(a: Array, b: Array, z: complex) -> complex:
    """R(z) = 1 + z b^T (I - z A)^-1 1 of an explicit Runge-Kutta method (A strictly lower)."""
    s = b.shape[0]
    k = np.zeros(s, dtype=complex)
    for i in range(s):
        k[i] = 1.0 + z * (a[i, :i] @ k[:i])
    return complex(1.0 + z * (b @ k))


def stable(a: Array, b: Array, period: float, eigenvalues: Eigenvalues) -> bool:
    """One step of ``period`` [s] inside the method's stability region (|R(T lambda)| <= 1) for
    every eigenvalue with a non-positive real part (the decaying and oscillating modes; a growing
    one, gravity's rigid-body modes, grows in the exact solution too)."""
    return all(abs(stability_function(a, b, period * lam)) <= 1.0 for lam in eigenvalues if lam.real <= 0.0)


def choose_hold_method(period: float, eigenvalues: Eigenvalues) -> str:
    """RK23, RK45, DOP853 or Radau for holds of ``period`` [s] on a plant with these eigenvalues
    [1/s] (module docstring): the lowest order whose T rho bound and stability region hold."""
    rho = float(np.max(np.abs(eigenvalues))) if eigenvalues.size else 0.0
    for name, bound in (("RK23", RK23_RHO_T), ("RK45", RK45_RHO_T), ("DOP853", math.inf)):
        t = TABLEAUX[name]
        s = t.stages
        if period * rho <= bound and stable(t.a[:s, :s], t.b, period, eigenvalues):
            return name
    return "Radau"


# ----------------------------------------------------------------------------- the integrator
class LoopSide:
    """The closed loop's plant as :class:`CarriedHolds` reads it (eq. 1 alone under held torques
    through the loop's kernels), and the constraint law at the samples (:meth:`law`)."""

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop = loop
        self.robot = loop.plant
        self.b = np.ascontiguousarray(loop.B, dtype=np.float64)
        self.factor = loop.data.m_plant  # where each evaluation leaves M's Cholesky factor
        self.plant_into = loop.plant_into
        self.plant_rhs = loop.plant_rhs
        self.plant_jacobian = loop.plant_structured_jacobian
        self.failed = loop.fail
        self._tau = loop.data.tau  # where the law's evaluation leaves its applied tau

    def law(self, t: float, x: Array) -> tuple[Array, Array | None]:
        """The law at (t [s], x): (its applied tau [N m] (m,), f(x, tau) (2 n,)), M's factor at x
        left in the loop's data (the closed loop's one evaluation, no reach verdict)."""
        f = self.loop.evaluate_plain(t, x)
        return self._tau.copy(), f


class PlantSide:
    """A :class:`~micromacro.simulation.plant.Plant` as :class:`CarriedHolds` reads it, under a
    controller of the protocol (``law``: its torques, no plant accelerations with them).

    Args:
        plant: the compiled plant; controller: the controller (its ``calc`` at the samples).
        budget: the plant evaluations allowed (:class:`BudgetExceeded` beyond).
    """

    def __init__(self, plant: Plant, controller: TorqueController, budget: float) -> None:
        self.plant, self.data = plant, plant.create_data()
        self.controller, self.cdata = controller, controller.create_data()
        self.robot = plant.robot
        self.b = np.ascontiguousarray(plant.model.b, dtype=np.float64)
        self.factor = self.data.m
        self.evaluations, self.budget = 0, budget

    def plant_into(self, t: float, x: Array, tau: Array, out: Array) -> None:
        """x' under ``tau`` into ``out`` (counted against the budget), M's factor in :attr:`factor`."""
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=np.array(x))
        try:
            self.plant.calc_plain(self.data, x, tau, out)
        except SimulationError as e:
            raise type(e)(str(e), time=t, state=np.array(x)) from None

    def plant_rhs(self, t: float, x: Array, tau: Array) -> Array:
        out = np.empty(x.size)
        self.plant_into(t, np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(tau), out)
        return out

    def plant_jacobian(self, t: float, x: Array, tau: Array) -> Array:
        self.plant_rhs(t, x, tau)
        return np.array(self.plant.calc_diff(self.data, x, tau, evaluated=True)[0])

    def failed(self, status: int, t: float, x: Array) -> None:
        raise SimulationError("the plant's mass matrix is not positive definite", time=t, state=np.array(x))

    def law(self, t: float, x: Array) -> tuple[Array, Array | None]:
        """The controller's torques [N m, N] (m,) at (t [s], x) (a copy), no accelerations."""
        return np.array(self.controller.calc(self.cdata, t, x), dtype=np.float64), None


class CarriedHolds:
    """The plant between the samples of one sampled run, one integrator state throughout.

    Args:
        side: the plant and the law (:class:`LoopSide`: the paper's closed loop; :class:`PlantSide`:
            a controller of the protocol).
        x0: the state at ``t_eval[0]`` [rad, m; rad/s, m/s] (2 n,).
        t_eval: the output times [s] (ascending); ``y`` (2 n, N) and ``tau_out`` (N, m) are filled.
        method: "RK23", "DOP853" or "Radau" (:func:`choose_hold_method`).
        rtol, atol: the tolerances (atol (2 n,)).
        first_step: the first step's size [s].
    """

    def __init__(
        self,
        side: LoopSide | PlantSide,
        x0: Array,
        t_eval: Array,
        *,
        method: str,
        rtol: float,
        atol: Array,
        first_step: float,
    ) -> None:
        if method not in HOLD_METHODS:
            raise ParameterError(
                f"hold method must be one of {', '.join(HOLD_METHODS)}, got {method!r}",
                name="hold_method",
                value=method,
            )
        n2 = x0.size
        self.side, self.method, self.rtol, self.atol = side, method, float(rtol), np.ascontiguousarray(atol)
        m = side.b.shape[1]
        self.t_eval = np.ascontiguousarray(t_eval, dtype=np.float64)
        self.y = np.empty((n2, self.t_eval.size))
        self.tau_out = np.empty((self.t_eval.size, m))
        self.i = 0  # the next output to write
        self.t, self.x = float(t_eval[0]), np.array(x0, dtype=np.float64)
        self.f = np.empty(n2)  # f(x, self.tau) at (t, x)
        self.tau = np.zeros(m)
        self.chol = np.empty((n2 // 2, n2 // 2))  # M's Cholesky factor at x
        self.b = side.b
        self.m_plant = side.factor  # where each evaluation leaves M's factor
        self._factor = self.m_plant  # M's factor at x: the last evaluation's, or a copy (self.chol)
        self._switch = explicit.bound(switch_torque, self.chol, self.b, self.tau.copy(), self.tau, self.f.copy())
        self._moved = explicit.bound(moved_torque, self.chol, self.b, self.tau, self.tau, self.f.copy())
        self.h_abs = float(first_step)
        self.steps = self.rejected = self.laws = 0
        self.nfev = self.njev = self.nlu = 0
        self.switches: list[tuple[float, str]] = []  # (t [s], "RK23 -> RK45") when a hold needs a higher order
        self.tol = 1e-9 * first_step  # [s] an output time this close to a step's end is at it
        self.h_floor = 1e-6 * first_step  # [s] a diverged evaluation in a step this short: the run diverged
        self._radau: Any = None
        self._stages(method)

    def _stages(self, method: str) -> None:
        """The stage arrays of ``method`` and its kernels bound to their types."""
        n2 = self.x.size
        self.ys, self.y_new = np.empty(n2), np.empty(n2)
        if method == "Radau":
            return
        self.tableau = tb = TABLEAUX[method]
        self.K = K = np.zeros((tb.rows, n2))
        if tb.e3 is None:
            self._norm = explicit.bound(embedded_error_norm, K, tb.e, 1e-3, self.x, self.y_new, 1e-6, self.atol)
        else:
            self.F = np.empty((7, n2))
            self._norm = explicit.bound(explicit.error_norm, K, tb.e, tb.e3, 1e-3, self.x, self.y_new, 1e-6, self.atol)
        a, b = tb.a, tb.b
        self.rows = list(K)
        self._stage = explicit.bound(explicit.stage_state, self.x, K, a, 1, 1e-3, self.ys)
        self._advance = explicit.bound(explicit.advance, self.x, K, b, 1e-3, self.y_new)

    # ------------------------------------------------------------------ the evaluations
    def law(self, t: float, x: Array) -> tuple[Array, Array | None]:
        """The law at (t [s], x): (tau [N m] (m,), f(x, tau) (2 n,) when the law's evaluation
        gives it, with M's factor at x, else None)."""
        self.laws += 1
        return self.side.law(t, x)

    def start(self, t: float, tau: Array, f: Array | None) -> None:
        """The run's start: f at (t, x) under ``tau`` (``f``: already evaluated by :meth:`law`)."""
        if f is None:
            self.side.plant_into(t, self.x, tau, self.f)
        else:
            self.f[:] = f
        self.tau[:] = tau
        self._factor = self.m_plant

    def switch(self, tau: Array) -> None:
        """The applied torque from here on: f at the current state moved to ``tau`` [N m]."""
        changed = self._radau is not None and not np.array_equal(tau, self.tau)
        if not self._switch(self._factor, self.b, self.tau, tau, self.f):
            self.side.failed(kernels.PLANT_NOT_PD, self.t, self.x)
        if changed:
            from .radau import R_F

            self._radau.f = self.f.copy()
            self._radau.w[R_F] = self._radau.f  # f at y, read by its error estimate

    # ------------------------------------------------------------------ the holds
    def hold(
        self, tb: float, *, closed_end: bool, law_at_end: float | None = None
    ) -> tuple[Array, Array | None] | None:
        """Integrate from the current time to ``tb`` [s] under the current torque, filling the
        outputs in [t, tb) ([t, tb] when ``closed_end``). ``law_at_end``: the sample time whose
        law the last step's final stage evaluates (the law's (tau, f) at tb returned, for the
        next hold); otherwise a plant evaluation ends each step."""
        t_eval, y = self.t_eval, self.y
        last = self.i
        n_out = t_eval.size
        while last < n_out and (closed_end or t_eval[last] < tb - self.tol):
            last += 1
        i = self.i
        while i < last and t_eval[i] <= self.t + self.tol:  # at the hold's start: the state there
            y[:, i] = self.x
            i += 1
        if last > self.i:
            self.tau_out[self.i : last] = self.tau
        self.i, self.last = i, last
        if self.method == "Radau":
            self._radau_hold(tb)
            return None if law_at_end is None else self.law(tb, self.x)
        steps_before = self.steps
        result = self._rk_hold(tb, law_at_end)
        if self.steps - steps_before > MAX_STEPS and self.method in NEXT:
            higher = NEXT[self.method]
            self.switches.append((self.t, f"{self.method} -> {higher}"))
            self.method = higher
            self._stages(higher)
        return result

    def _rk_hold(self, tb: float, law_at_end: float | None) -> tuple[Array, Array | None] | None:
        side, K, rows, x, ys, y_new = self.side, self.K, self.rows, self.x, self.ys, self.y_new
        tbl = self.tableau
        a, b, cs, stages, e, e3, exponent = tbl.a, tbl.b, tbl.c, tbl.stages, tbl.e, tbl.e3, tbl.exponent
        stage, advance, norm, plant_into = self._stage, self._advance, self._norm, side.plant_into
        tau, rtol, atol, t_eval = self.tau, self.rtol, self.atol, self.t_eval
        law_out: tuple[Array, Array | None] | None = None
        f_new = rows[stages]  # f at the step's end under the held torque (the error estimate's last stage)
        min_step = 10 * abs(math.nextafter(tb, math.inf) - tb)
        while self.t < tb:
            t = self.t
            rejected = False
            while True:
                h_abs = self.h_abs
                t_new = t + h_abs
                if t_new >= tb - 1e-3 * h_abs:  # to the switch (a remainder under 0.1 % of the step: included)
                    t_new = tb
                h = t_new - t
                if h < min_step:
                    raise SimulationError(
                        state_message(f"{self.method} step size below the spacing of numbers", t, x, side.robot),
                        time=t,
                        state=x.copy(),
                    )
                K[0] = self.f
                next_f = f_new  # f at the step's end under the torque that follows it
                tau_next = tau  # and that torque
                try:
                    for s in range(1, stages):
                        stage(x, K, a, s, h, ys)
                        plant_into(t + cs[s] * h, ys, tau, rows[s])
                    advance(x, K, b, h, y_new)
                    if law_at_end is not None and t_new == tb:
                        self.laws += 1
                        law_out = side.law(law_at_end, y_new)
                        f_law = law_out[1]
                        if f_law is None:  # the law gives no accelerations: the plant's own
                            plant_into(t_new, y_new, tau, f_new)
                        else:  # the law's evaluation, moved back to the held torque
                            f_new[:] = f_law
                            if not self._moved(self.m_plant, self.b, law_out[0], tau, f_new):
                                side.failed(kernels.PLANT_NOT_PD, t_new, y_new)
                            next_f, tau_next = f_law, law_out[0]
                    else:
                        law_out = None
                        plant_into(t_new, y_new, tau, f_new)
                except Diverged:
                    # a stage's predicted state beyond the divergence limit is not yet the solution's:
                    # a shorter step, down to the floor, where the state itself has crossed the limit
                    if h <= self.h_floor:
                        raise
                    self.h_abs = 0.25 * h
                    self.rejected += 1
                    rejected = True
                    continue
                err = norm(K, e, h, x, y_new, rtol, atol) if e3 is None else norm(K, e, e3, h, x, y_new, rtol, atol)
                if err < 1.0:
                    factor = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err**exponent)
                    if rejected:
                        factor = min(1.0, factor)
                    self.h_abs = h * factor
                    break
                self.h_abs = h * max(MIN_FACTOR, SAFETY * err**exponent)
                self.rejected += 1
                rejected = True
            self.steps += 1
            self._factor = self.m_plant
            if self.i < self.last and t_eval[self.i] <= t_new + self.tol:
                self._outputs(t, t_new, h)
            x, y_new = y_new, x  # the step's end is the state (the arrays swapped, not copied)
            self.x, self.y_new = x, y_new
            self.t = t_new
            if next_f is f_new:
                self.f[:] = f_new
            else:  # f under the law's torque: the torque held from here until the next switch
                self.f = next_f
                tau[:] = tau_next
        return law_out

    def _outputs(self, t: float, t_new: float, h: float) -> None:
        """The outputs in (t, t_new]: the step's end itself, or the interpolant."""
        i, last, t_eval = self.i, self.last, self.t_eval
        if i >= last or t_eval[i] > t_new + self.tol:
            return
        j = i
        while j < last and t_eval[j] <= t_new + self.tol:
            j += 1
        inner = j if t_eval[j - 1] < t_new - self.tol else j - 1  # the last one at the step's end
        if inner > i:
            ts = t_eval[i:inner]
            if self.tableau.p is not None:
                rk_values(self.K, self.tableau.p, h, self.x, t, ts, self.y, i)
            else:
                K, rows, x, ys = self.K, self.rows, self.x, self.ys
                np.copyto(self.chol, self.m_plant)  # the factor at the step's end, for the next switch
                self._factor = self.chol
                for s in range(explicit.N_STAGES + 1, 16):
                    explicit.stage_state(x, K, explicit.A, s, h, ys)
                    self.side.plant_into(t + explicit.C_STAGES[s] * h, ys, self.tau, rows[s])
                explicit.dense_coefficients(K, explicit.D, h, x, self.y_new, rows[explicit.N_STAGES], self.F)
                explicit.dense_values(self.F, x, t, h, ts, self.y, i)
        if inner < j:
            self.y[:, inner] = self.y_new
        self.i = j

    def _radau_hold(self, tb: float) -> None:
        ode = self._radau
        if ode is None:
            from .radau import CompiledRadau

            side, held = self.side, self.tau

            def fun(t: float, x: Array) -> Array:
                return side.plant_rhs(t, x, held)

            def jac(t: float, x: Array) -> Array:
                return side.plant_jacobian(t, x, held)

            ode = self._radau = CompiledRadau(
                fun, self.t, self.x, tb, rtol=self.rtol, atol=self.atol, jac=jac, first_step=self.h_abs
            )
            self.f = ode.f
        ode.t_bound, ode.status = tb, "running"
        t_eval, y = self.t_eval, self.y
        while ode.status == "running":
            message = ode.step()
            if ode.status == "failed":
                raise SimulationError(
                    state_message(f"Radau failed ({message}) holding to {tb:g} s", ode.t, ode.y, self.side.robot),
                    time=float(ode.t),
                    state=np.array(ode.y),
                )
            self.steps += 1
            if self.i < self.last and t_eval[self.i] <= ode.t:
                dense = ode.dense_output()
                while self.i < self.last and t_eval[self.i] <= ode.t:
                    y[:, self.i] = dense(t_eval[self.i])
                    self.i += 1
        if self.i < self.last:  # rounding at the hold's end: the state at its end
            y[:, self.i : self.last] = ode.y[:, None]
            self.i = self.last
        self.t, self.x = float(ode.t), np.array(ode.y, dtype=np.float64)
        self.f = np.array(ode.f, dtype=np.float64)
        self.nfev, self.njev, self.nlu = ode.nfev, ode.njev, ode.nlu
        # M's factor at the hold's end for the switch: one plant evaluation there
        self.side.plant_into(self.t, self.x, self.tau, np.empty_like(self.x))
        self._factor = self.m_plant
