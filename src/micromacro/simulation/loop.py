"""Closed-loop simulation: the actual robot (plant) under the controller built on the nominal one.

    M_a(q) q'' + h_a(q, q') = B tau,  tau = [U; C] = controller(t, q, q', delta, delta')   (1)

integrated by :func:`micromacro.simulation.simulate`. The closed loop is stiff: the macro PD acts through the
rigid model's inertia on joints whose own inertia in the flexible plant is small (an eigenvalue near
-1.4e4 1/s on the paper robot), so explicit Runge-Kutta needs ~1e5 evaluations per simulated
second. The default is Radau (compiled: :mod:`micromacro.simulation.radau`) with the loop's structured
Jacobian (:meth:`ClosedLoop.structured_jacobian`): at an end-effector accuracy of 1e-6 m on fig6a's
compensated motion it needs within 10 % of the fewest right-hand-side evaluations of RK23, RK45,
DOP853, LSODA, Radau and BDF (``python benchmarks/run.py``: LSODA's, 138 per simulated second
against 151), and, being
A-stable, it lets the settled arm come to rest: BDF's higher orders are not stable near the
imaginary axis, and on lightly damped closed loops (a fig6a variant: poles -0.25 +- 6.8i 1/s)
its large rest-phase steps sustain a 1e-5 rad/s oscillation that never decays.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control import adaptive, law
from ..control.controller import ConstraintController
from ..control.paths import PATH_PYTHON, Path, compiled_path, kinematics
from ..exceptions import BudgetExceeded, ControlError, MicromacroError, PathError, StateError
from ..model.measurement import coordinate_map, nominal_model
from ..model.robot import FlexibleRobot
from . import kernels, precompile
from .engine import PASSES, Engine, EngineWithDerivatives, PinocchioEngine
from .loop_checks import (
    check_actuation,
    forward_jacobian,
    is_diverged,
    raise_for_status,
    read_only,
    state_message,
    state_vector,
)
from .plant import DIVERGENCE_LIMIT, Plant, PlantData, plant_model

Array = NDArray[np.float64]
_JAC_STEP = kernels.JAC_STEP  # relative finite-difference step of the closed-loop Jacobian
_TIP = PASSES.index("tip_nom")


_F64 = np.dtype(np.float64)
_log = logging.getLogger("micromacro")
_warmed = False  # the kernels have run once in this process (compiled, or loaded from numba's cache)


def _warm_up(loop: ClosedLoop, second: precompile.Worker | None = None) -> None:
    """The first loop a process builds: its compiled object built and its kernels bound and
    evaluated once, so that numba's compilation (seconds, on the first run after installation
    only) happens here (:func:`micromacro.simulation.precompile.compiling`: announced when it is
    long, the ``second`` process waited for, or stopped when this fails)."""
    global _warmed
    _warmed = True
    with precompile.compiling(second):
        try:
            loop.compiled_loop = kernels.Loop(loop.model, loop.data)  # compiles kernels.bind
            loop._bind()
            q0 = loop.plant_configuration(loop.controller.reference.configuration(0.0))
            x = np.concatenate([q0, np.zeros(loop.n), loop.rest_extra])
            loop._rhs(0.0, x, diagnose=False)
        except MicromacroError:
            pass  # a state the loop cannot evaluate: the compilation has happened all the same


class ClosedLoop:
    """The right-hand side x' = f(t, x) of the closed loop, x = [q; q'] (shape (2 n,)); with integral
    action or adaptation x = [q; q'; z; theta_hat] (shape (:attr:`size`,), docs/method.md "Beyond
    the paper"), whose extra states only :meth:`__call__` / :meth:`evaluate` carry
    (:meth:`reference_rhs` and :meth:`plant_rhs` are the plain loop's).

    One evaluation: :func:`micromacro.simulation.kernels.prepare` (segment-joint states, the macro
    law's acceleration, the path), the engine's passes on the nominal model, the plant and the
    rigid macro model (:class:`~micromacro.simulation.engine.PinocchioEngine` by default, each on
    its own ``Data``), then :func:`micromacro.simulation.kernels.closed_loop` (eqs. 1, 2, 5-17,
    :mod:`micromacro.control.law`'s). :meth:`reference_rhs` evaluates the same right-hand side
    through the public API (:meth:`~micromacro.control.controller.ConstraintController.torques`
    and :meth:`micromacro.simulation.plant.Plant.calc`). :meth:`plant_rhs` is the plant alone
    under given torques (the sampled-data loop's hold intervals: the law's tau from
    :meth:`applied_torques` after an evaluation at the sample).

    The loop gathers its parts' compiled models when it is built (:attr:`model`, a
    :class:`~micromacro.simulation.kernels.LoopModel`: the plant's eq. (1), the nominal model on the
    plant's coordinates, the macro law, the path, the constraint law; frozen, with read-only
    arrays): build a new loop after changing the robots, the controller or the path. It owns its buffers
    (:attr:`data`, a :class:`~micromacro.simulation.kernels.LoopData`) and its engine's
    workspaces: use one loop per thread.

    Args:
        plant: the actual robot.
        controller: the controller (on the nominal robot).
        path: the controller's path.
        engine: the rigid-body engine (default :class:`~micromacro.simulation.engine.PinocchioEngine`).
        bind: False: the loop's kernels are neither bound nor warmed up (it cannot be evaluated);
            for a process that compiles other kernels for its argument types
            (:mod:`micromacro.simulation.compile_worker`).
    """

    def __init__(
        self,
        plant: FlexibleRobot,
        controller: ConstraintController,
        path: Path,
        engine: Engine | None = None,
        *,
        bind: bool = True,
    ) -> None:
        t_map = coordinate_map(plant, controller.nominal)  # (M1): q_nom = T q_plant (ParameterError naming the link)
        if path is not controller.path:
            raise StateError("the closed loop's path must be its controller's: build the controller on this path")
        self.plant = plant
        self.controller = controller
        self.path = path
        self.n = plant.nq
        self.T = read_only(t_map)  # the nominal coordinates per plant coordinate (M1), (nominal nq, n)
        self.same_structure = bool(t_map.shape == (plant.nq, plant.nq) and np.array_equal(t_map, np.eye(plant.nq)))
        self.ax = controller.ax
        self.B = plant.actuation_matrix
        self.nominal_kinematics = controller.config.measurement == "nominal-kinematics"
        self.evaluations = 0
        self.budget = math.inf
        self.engine = engine if engine is not None else PinocchioEngine(plant, controller)
        self.model = self._models(t_map)  # the parts' compiled models, as the kernels read them
        pp, pn = (np.asarray(p) for p in self.engine.projections)
        self.data = data = kernels.loop_data(self.model, pp.shape[0], pn.shape[0])  # the buffers of an evaluation
        self._evaluate = self.engine.evaluate  # bound once: one evaluation's engine call
        self._inputs = (data.q_plant, data.v_plant, data.q_nom, data.v_nom, data.theta, data.dtheta, data.acc)
        self._compiled_path = self.model.path.kind != PATH_PYTHON
        self._read_only_path = read_only(data.path_rows)
        self._read_only = {
            k: read_only(a)
            for k, a in (
                ("U", data.u), ("C", data.c), ("M_PRIME", data.m_prime), ("DELTA", data.delta),
                ("DDELTA", data.ddelta), ("MTILDE", data.law.mtilde), ("M_NOM", data.m_nom),
            )
        }  # fmt: skip
        self._paths: dict[float, Array] = {}
        self._passes: tuple[Array, ...] = ()  # the engine's arrays of the last evaluation
        # the controller's own states after [q; q'] (docs/method.md "Integral action", "Adaptive
        # gravity compensation"): z [m s] (p,) with integral action, theta_hat (k,) with adaptation
        cfg = controller.config
        self.n_integral = controller.p if cfg.integral_gain is not None else 0
        self.estimate = (
            None
            if cfg.adaptive_parameters is None
            else adaptive.GravityEstimate(
                controller.nominal, cfg.adaptive_parameters, cfg.adaptive_gain, cfg.filter_rate, cfg.adaptive_min_mass
            )
        )
        self.n_estimate = 0 if self.estimate is None else len(self.estimate.theta0)
        self.size = 2 * self.n + self.n_integral + self.n_estimate  # the integrated state's length
        # the engine's analytic derivatives (PinocchioEngine's); None: finite differences
        self._derivatives = self.engine if isinstance(self.engine, EngineWithDerivatives) else None
        self._plant_bound: tuple[Any, ...] | None = None  # plant_into's kernels, bound at its first call
        self._reference: tuple[Plant, PlantData] | None = None  # reference_rhs's plant, built at its first call
        self._projection_plant = np.ascontiguousarray(pp, dtype=np.float64)
        if self.size != 2 * self.n:  # the augmented loop (the plain one keeps its one-call path)
            self._c_limit = np.ascontiguousarray(controller.torque_limits[controller.c_idx], dtype=np.float64)
            self._rhs = self._rhs_augmented
        if not bind:  # simulation.compile_worker: the integration's kernels only, compiled by signature
            return  # (by the loop's types, kernels.loop_type: no Loop of its own)
        if _warmed:
            self.compiled_loop = kernels.Loop(self.model, data)  # both, as the kernels' one argument
            self._bind()
        else:  # the second process started before this one compiles (builds compiled_loop too)
            _warm_up(self, precompile.start(self) if precompile.wanted() else None)

    def _models(self, t_map: Array) -> kernels.LoopModel:
        """The closed loop's models, each from the module that owns it (the engine's joint order
        for the plant's and the nominal model's projections); :class:`ControlError` when the
        plant and the controller do not fit together."""
        plant, controller = self.plant, self.controller
        nom, macro_law = controller.nominal, controller.macro_law
        if macro_law.model is None:
            raise ControlError("the macro law's reference has no spline: build it with solve_reference")
        check_actuation(plant, nom, t_map)
        if len(macro_law.macro) != len(controller.u_idx):
            raise ControlError(
                f"{len(controller.u_idx)} U actuators but {len(macro_law.macro)} macro joints: the macro law drives "
                "one actuator per macro joint (the actuators must be the rigid joints)"
            )
        pp, pn = self.engine.projections
        plant_part = plant_model(plant, projection=pp)
        nominal = nominal_model(nom, t_map, pn)
        return kernels.LoopModel(
            plant=plant_part,
            nominal=nominal,
            macro=macro_law.model,
            path=compiled_path(self.path),
            law=controller.law_model,
            sensor=nominal.lift if self.nominal_kinematics else plant_part.projection,
        )

    def _bind(self) -> None:
        """The kernels of one evaluation as their compiled overloads for this loop's argument types
        (:func:`~micromacro.simulation.kernels.compiled`: no type dispatch per call), in one tuple
        (fewer attribute lookups): :func:`~micromacro.simulation.kernels.prepare` always (its
        arguments are the loop's), :func:`~micromacro.simulation.kernels.closed_loop` when the
        engine declares its passes' types fixed (``fixed_types``, as
        :class:`~micromacro.simulation.engine.PinocchioEngine` does); otherwise numba's dispatch
        types them at each call."""
        loop, x, out = self.compiled_loop, np.zeros(2 * self.n), np.empty(2 * self.n)
        closed_loop = kernels.closed_loop
        if getattr(self.engine, "fixed_types", False):
            closed_loop = kernels.compiled(closed_loop, loop, x, *self.engine.evaluate(*self._inputs), out)
        self._bound = (
            kernels.compiled(kernels.prepare, loop, x, 0.0), closed_loop, loop, self._evaluate, self._inputs,
            self._compiled_path, 2 * self.n,
        )  # fmt: skip

    @property
    def engine_inputs(self) -> tuple[Array, ...]:
        """The buffers the engine's passes read (q_plant, v_plant, q_nom, v_nom, theta, dtheta,
        acc), as :func:`~micromacro.simulation.kernels.prepare` writes them."""
        return self._inputs

    @property
    def jacobian_engine(self) -> EngineWithDerivatives | None:
        """The engine whose derivatives :meth:`structured_jacobian` uses; None when it uses finite
        differences (the augmented loop, an engine without derivatives)."""
        return self._derivatives if self.size == 2 * self.n else None

    @property
    def rest_extra(self) -> Array:
        """The controller states' start [z = 0; theta_hat = the nominal model's values], shape
        (size - 2 n,) (empty for the plain loop)."""
        parts = [np.zeros(self.n_integral)]
        if self.estimate is not None:
            parts.append(self.estimate.theta0)
        return np.concatenate(parts)

    def extra_names(self) -> list[str]:
        """Names of the controller states after [q; q']: ``z_<axis>`` [m s], then the estimates."""
        names = [f"z_{'xyz'[a]}" for a in self.ax] if self.n_integral else []
        return names + (list(self.estimate.names) if self.estimate is not None else [])

    # ------------------------------------------------------------------ the last evaluation's values
    @property
    def path_compiled(self) -> bool:
        """Whether the kernel evaluates the path itself (the library's arc and line) rather than
        receiving its rows from Python."""
        return self._compiled_path

    @property
    def U(self) -> Array:
        """The macro torques U [N m] (m - p,) of the last evaluation, as applied (after the torque
        limits; a read-only view)."""
        return self._read_only["U"]

    @property
    def C(self) -> Array:
        """The constraint torques C (13) [N m] (p,) of the last evaluation, as applied (after the
        torque limits; a read-only view)."""
        return self._read_only["C"]

    @property
    def M_prime(self) -> Array:
        """M' (12) (p, p) of the last evaluation (a read-only view)."""
        return self._read_only["M_PRIME"]

    @property
    def delta(self) -> Array:
        """The measured path error delta (2) [m] (p,) of the last evaluation (a read-only view)."""
        return self._read_only["DELTA"]

    @property
    def ddelta(self) -> Array:
        """Its rate [m/s] (p,) of the last evaluation (a read-only view)."""
        return self._read_only["DDELTA"]

    @property
    def desired(self) -> Array:
        """The desired end-effector position p_d [m] (3,) at the last evaluation's time (a
        read-only view)."""
        return self._read_only_path[0]

    @property
    def macro_tip(self) -> Array:
        """The nominal model's macro-tip position [m] (3,) at the last evaluation, as the engine
        computed it for the reach test (a copy)."""
        return np.array(self._passes[_TIP], dtype=np.float64)

    @property
    def nominal_mass_matrix(self) -> Array:
        """The nominal model's modal M (1) (n, n) of the last evaluation (a read-only view)."""
        return self._read_only["M_NOM"]

    @property
    def mtilde(self) -> Array:
        """Mtilde (10) (n, n) as the last evaluation built it (a read-only view)."""
        return self._read_only["MTILDE"]

    def nominal_configuration(self, q: Array) -> Array:
        """The controller's coordinates q_nom = T q [rad, m] (M1) of the plant's ``q``: ``q`` itself
        when the structures are equal."""
        return np.asarray(self.T @ np.asarray(q, dtype=float), dtype=float)

    def plant_configuration(self, q_nom: Array) -> Array:
        """A plant configuration with the rigid joints of the controller's ``q_nom`` and the
        plant's links straight (the controller's model's elastic coordinates dropped)."""
        q = np.zeros(self.n)
        nr = self.plant.n_rigid
        q[:nr] = np.asarray(q_nom, dtype=float)[:nr]
        if self.same_structure:
            q[nr:] = np.asarray(q_nom, dtype=float)[nr:]
        return q

    def measure(self, t: float, q: Array, v: Array) -> tuple[Array, Array]:
        """(delta, delta') [m, m/s] as the controller measures them (2)."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if self.nominal_kinematics:
            robot, q, v = self.controller.nominal, self.T @ q, self.T @ v
        else:
            robot = self.plant
        p = robot.end_effector_position(q)
        dp = robot.end_effector_jacobian(q) @ v
        rows = np.ascontiguousarray(kinematics(self.path, t), dtype=np.float64)
        ax = np.asarray(self.ax, dtype=np.int64)
        delta, ddelta = np.empty(len(self.ax)), np.empty(len(self.ax))
        law.path_error(np.ascontiguousarray(p), np.ascontiguousarray(dp), rows, ax, delta, ddelta)
        return delta, ddelta

    def accelerations(
        self, t: float, q: Array, v: Array, extra: Array | None = None
    ) -> tuple[Array, Array, Array, Array]:
        """(q'', tau, M', delta) at (t, q, v) and the controller states ``extra`` (default
        :attr:`rest_extra`; nothing for the plain loop)."""
        parts = [np.asarray(q, dtype=float), np.asarray(v, dtype=float)]
        if self.size != 2 * self.n:
            parts.append(self.rest_extra if extra is None else np.asarray(extra, dtype=float))
        x = np.concatenate(parts)
        qdd = self._rhs(float(t), x, diagnose=False)[self.n : 2 * self.n]  # no reach test: solvers probe far-off
        data = self.data
        tau = self.controller.actuator_torques(data.u, data.c)
        return qdd, tau, data.m_prime.copy(), data.delta.copy()

    def reference_rhs(self, t: float, x: Array) -> Array:
        """The same right-hand side from the public API: the controller's
        :meth:`~micromacro.control.controller.ConstraintController.torques` (the compiled law)
        applied to the plant's eq. (1) (:meth:`micromacro.simulation.plant.Plant.calc`, the same
        compiled eq. (1)), without the loop's kernels, engine and buffers (x = [q; q'], (2 n,))."""
        n = self.n
        x = np.ascontiguousarray(x, dtype=np.float64)
        q, v = x[:n], x[n:]
        delta, ddelta = self.measure(t, q, v)
        tau, *_ = self.controller.torques(t, self.T @ q, self.T @ v, delta, ddelta)  # (M1)
        if self._reference is None:
            reference = Plant(self.plant)
            self._reference = (reference, reference.create_data())
        plant, data = self._reference
        return plant.calc(data, x, np.asarray(tau, dtype=np.float64)).copy()  # (1)

    def evaluate(self, t: float, x: Array, diagnose: bool = True) -> Array:
        """x' [rad/s, m/s; rad/s^2, m/s^2] at (t, x) without counting it against the budget;
        leaves U, C, M', delta, delta' and Mtilde of this evaluation in :attr:`U` ... :attr:`mtilde`.
        ``diagnose=False``: no reach or singularity error (re-evaluating stored states)."""
        return self._rhs(float(t), state_vector(x), diagnose)

    def evaluate_plain(self, t: float, x: Array) -> Array:
        """:meth:`evaluate` with ``diagnose=False`` for callers whose ``t`` is a float and ``x`` a
        plain float64 vector of the loop's size (an integrator's own arrays): without the
        conversions (the sampled loop's law at each sample)."""
        return self._rhs(t, x, False)

    def fail(self, status: int, t: float, x: Array) -> None:
        """Raise the error the kernel status ``status`` stands for at (t [s], x) (one line,
        with the time and state: :class:`Diverged`, :class:`SimulationError`, ...)."""
        self._failed(status, t, x)

    def _path_at(self, t: float) -> Array:
        """Rows p_d, p_d', p_d'' at t, kept for the evaluations at the same t (Radau's stages,
        the Jacobian's columns)."""
        rows = self._paths.get(t)
        if rows is None:
            if len(self._paths) > 16:
                self._paths.clear()
            rows = np.array(kinematics(self.path, t), dtype=np.float64, order="C")  # a copy: the cache owns it
            if rows.shape != (3, 3):
                raise PathError(
                    f"the path's kinematics at t = {t} s has shape {rows.shape}: position, velocity and "
                    "acceleration must each be 3 values [m, m/s, m/s^2]"
                )
            self._paths[t] = rows
        return rows

    def _rhs_plain(self, t: float, x: Array, diagnose: bool = True) -> Array:
        """One evaluation (x float64, 1-d, contiguous): prepare, the engine's passes, closed_loop."""
        prepare, closed_loop, loop, evaluate, inputs, compiled_path, size = self._bound
        status = prepare(loop, x, t)
        if status != kernels.OK:
            self._failed(status, t, x)
        self._passes = passes = evaluate(*inputs)
        if not compiled_path:
            self.data.path_rows[:] = self._path_at(t)
        out = np.empty(size)
        status = closed_loop(loop, x, *passes, out)
        if status != kernels.OK and (diagnose or status < kernels.REACH):
            self._failed(status, t, x)
        return out

    # one evaluation _rhs(t, x, diagnose=True): the plain loop's, a method of the class (one call);
    # __init__ sets the augmented loop's on the instance
    _rhs: Callable[..., Array] = _rhs_plain

    def _rhs_augmented(self, t: float, x: Array, diagnose: bool = True) -> Array:
        """One evaluation of the augmented loop x = [q; q'; z; theta_hat]: the estimate's gravity
        mismatch (A1) and z into the buffer, the plain evaluation on [q; q'], then z' = delta
        (14i, frozen while a C actuator saturates) and theta_hat' (A3)."""
        n2, nz = 2 * self.n, self.n_integral
        if x.shape != (self.size,):
            raise StateError(
                f"the state x = [q; q'; controller states] must have shape ({self.size},), got {np.shape(x)}"
            )
        xs = x[:n2]
        theta = x[n2 + nz :]
        if nz:
            self.data.z[:] = x[n2 : n2 + nz]
        est = self.estimate
        y = None
        if not np.all(np.isfinite(x[n2:])):
            self._failed(kernels.DIVERGED, t, x)
        if est is not None:
            y = est.regressor(self.T @ xs[: self.n])  # on the nominal coordinates (M1)
            self.data.h_hat[:] = y @ (theta - est.theta0)  # (A1): the model's gravity corrected by the estimate
        out = np.empty(self.size)
        out[:n2] = ClosedLoop._rhs_plain(self, t, xs, diagnose)  # the plain evaluation on [q; q'] (its errors)
        if nz:
            law.integral_rate(self.data.delta, self.data.c, self._c_limit, out[n2 : n2 + nz])  # (14i), anti-windup
        if est is not None and y is not None:
            data = self.data
            y_c = adaptive.constraint_regressor(y, data.m_nom, data.law.mtilde, self.controller.partition)  # (A2)
            out[n2 + nz :] = adaptive.adaptation_rate(est, theta, y_c, data.m_prime, data.delta, data.ddelta)
        return out

    def _failed(self, status: int, t: float, x: Array) -> None:
        """Raise the error a kernel status stands for (reach: after the exact check)."""
        raise_for_status(self, status, t, x)

    def __call__(self, t: float, x: Array) -> Array:
        """x' [rad/s, m/s; rad/s^2, m/s^2], shape (2 n,), at time ``t`` [s] and state ``x``."""
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=x.copy())
        if type(x) is not np.ndarray or x.dtype != _F64 or not x.flags.c_contiguous or x.ndim != 1:
            x = state_vector(x)  # the kernels' one signature: float64, 1-d, contiguous
        return self._rhs(float(t), x)

    def jacobian(self, t: float, x: Array) -> Array:
        """df/dx by forward differences with a fixed relative step (1e-7 max(1, |x_i|)).

        scipy's own adaptive finite differences pick steps near 1e-13 for rates close to zero,
        where rounding dominates; with that Jacobian Radau, BDF and LSODA all stall once the
        arm is at rest (measured on fig4a / fig4b). This fixed step does not."""
        return forward_jacobian(self, t, x)

    def structured_jacobian(self, t: float, x: Array) -> Array:
        """df/dx (2 n, 2 n) at (t [s], x) in closed form from one evaluation and the engine's
        derivatives (:meth:`~micromacro.simulation.engine.PinocchioEngine.derivatives`: Pinocchio's
        RNEA and point derivatives, each model's RNEA at the acceleration it holds fixed) through
        the law and eq. (1) differentiated (:func:`~micromacro.simulation.kernels.structured_jacobian`,
        :func:`~micromacro.control.law.constraint_law_derivative`): exact up to rounding. When the
        loop's last evaluation was at (t, x) (a stiff integrator asks for the Jacobian where it has
        just evaluated) it is reused; otherwise it makes one evaluation (counted). Its cost in
        evaluations: ``python benchmarks/run.py``, ``jacobian_cost_rhs``. The loop's diagnostics
        (U, C, delta, ...) are left as the evaluation left them.

        The augmented loop (integral action, adaptation) and engines without derivatives use
        :meth:`jacobian`."""
        engine = self.jacobian_engine
        if engine is None:
            return self.jacobian(t, x)
        t = float(t)
        x = state_vector(x)
        loop = self.compiled_loop
        # the accelerations from the last evaluation when it was at (t, x), as a stiff integrator asks
        if not kernels.jacobian_inputs(loop, x, t):
            self.evaluations += 1  # the evaluation the Jacobian linearises (counted, within the budget)
            if self.evaluations > self.budget:
                raise BudgetExceeded("budget", time=t, state=x.copy())
            self._rhs(t, x, diagnose=False)  # no reach verdict: the integrator's steps give it
            kernels.jacobian_inputs(loop, x, t)
        derivs = engine.derivatives(*self._inputs, self.data.a_plant, self.data.a_nom)
        jac = np.empty((x.shape[0], x.shape[0]))
        status = kernels.structured_jacobian(loop, x, *derivs, jac)
        if status != kernels.OK:
            self._failed(status, t, x)
        return jac

    def plant_rhs(self, t: float, x: Array, tau: Array) -> Array:
        """x' [rad/s, m/s; rad/s^2, m/s^2] (2 n,) of the plant alone under the actuator torques
        ``tau`` [N m] (m,), held as given (sampled-data control): eq. (1) through
        :func:`~micromacro.simulation.kernels.plant_rhs` and the engine's plant passes only.
        Counts against the budget as :meth:`__call__`; leaves :attr:`U` ... untouched.

        Raises:
            SimulationError: a diverged state or a plant mass matrix not positive definite.
            BudgetExceeded: over the budget of evaluations."""
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=np.array(x, dtype=float))
        x = np.ascontiguousarray(x, dtype=np.float64)
        status = kernels.prepare_plant(self.compiled_loop, x)
        if status != kernels.OK:
            self._failed(status, float(t), x)
        m_pl, h_pl = self.engine.plant(self.data.q_plant, self.data.v_plant)
        out = np.empty(2 * self.n)
        tau = np.ascontiguousarray(tau, dtype=np.float64)
        status = kernels.plant_rhs(self.compiled_loop, x, m_pl, h_pl, tau, out)
        if status != kernels.OK:
            self._failed(status, float(t), x)
        return out

    def plant_into(self, t: float, x: Array, tau: Array, out: Array) -> None:
        """:meth:`plant_rhs` written into ``out`` (2 n,), for an integrator's own stage rows:
        ``x``, ``tau`` and ``out`` plain float64 vectors of the right sizes (unchecked), the
        kernels called through their compiled entry points (bound at the first call). Counts
        against the budget; M's Cholesky factor at ``x`` is left in ``data.m_plant``."""
        bound = self._plant_bound
        if bound is None:
            args = (self.compiled_loop, x)
            fixed = getattr(self.engine, "fixed_types", False)
            prep = kernels.compiled(kernels.prepare_plant, *args) if fixed else kernels.prepare_plant
            passes = self.engine.plant(self.data.q_plant, self.data.v_plant)
            rhs = kernels.compiled(kernels.plant_rhs, *args, *passes, tau, out) if fixed else kernels.plant_rhs
            self._plant_bound = bound = (prep, rhs, self.engine.plant, self.compiled_loop, self.data.q_plant,
                                         self.data.v_plant)  # fmt: skip
        prep, rhs, passes, loop, q_plant, v_plant = bound
        self.evaluations += 1
        if self.evaluations > self.budget:
            raise BudgetExceeded("budget", time=t, state=np.array(x, dtype=float))
        status = prep(loop, x)
        if status != kernels.OK:
            self._failed(status, float(t), x)
        m_pl, h_pl = passes(q_plant, v_plant)
        status = rhs(loop, x, m_pl, h_pl, tau, out)
        if status != kernels.OK:
            self._failed(status, float(t), x)

    def plant_jacobian(self, t: float, x: Array, tau: Array) -> Array:
        """d(plant_rhs)/dx at fixed ``tau`` by the forward differences of :meth:`jacobian`."""
        return forward_jacobian(lambda ti, xi: self.plant_rhs(ti, xi, tau), t, x)

    def plant_structured_jacobian(self, t: float, x: Array, tau: Array) -> Array:
        """d(plant_rhs)/dx (2 n, 2 n) at fixed ``tau`` from one evaluation and Pinocchio's RNEA
        derivatives at the plant's acceleration (eq. 1 differentiated: M dq'' = -d(M q'' + h)
        at fixed q'' and tau, :func:`~micromacro.simulation.kernels.plant_jacobian`, as the closed
        loop's :meth:`structured_jacobian` ends): exact up to rounding, two evaluations' cost
        instead of 2 n + 1. Engines without derivatives: :meth:`plant_jacobian`."""
        engine = self._derivatives
        if engine is None:
            return self.plant_jacobian(t, x, tau)
        x = np.ascontiguousarray(x, dtype=np.float64)
        f = self.plant_rhs(t, x, tau)  # counted; q'' for the derivatives' acceleration, M's factor
        q_plant, v_plant = self._inputs[0], self._inputs[1]
        dq, dv = engine.plant_derivatives(q_plant, v_plant, self._projection_plant @ f[self.n :])
        jac = np.empty((x.shape[0], x.shape[0]))
        held = np.zeros((self.B.shape[1], x.shape[0]))  # d tau / d x: held
        status = kernels.plant_jacobian(self.compiled_loop, dq, dv, held, jac)
        if status != kernels.OK:
            self._failed(status, float(t), x)
        return jac

    def applied_torques(self) -> Array:
        """tau = [U; C] [N m] (m,) in actuator order of the last evaluation, as applied (a copy)."""
        return np.array(self.controller.actuator_torques(self.data.u, self.data.c), dtype=np.float64)

    def central_jacobian(self, t: float, x: Array) -> Array:
        """df/dx by central differences with the step of :meth:`jacobian` (error O(step^2)
        instead of O(step)), shape (2 n, 2 n): for the closed loop's poles, not the integrator
        (it costs twice the evaluations)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        jac = np.empty((x.size, x.size))
        for i in range(x.size):
            step = _JAC_STEP * max(1.0, abs(x[i]))
            xp, xm = x.copy(), x.copy()
            xp[i] += step
            xm[i] -= step
            jac[:, i] = (self(t, xp) - self(t, xm)) / (2.0 * step)
        return jac


__all__ = [
    "DIVERGENCE_LIMIT",
    "ClosedLoop",
    "check_actuation",
    "forward_jacobian",
    "is_diverged",
    "state_message",
]
