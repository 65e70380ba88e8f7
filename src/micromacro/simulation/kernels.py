"""Compiled kernels of the closed loop's right-hand side (numba, cached on disk).

One evaluation of x' = f(t, x) is the engine's passes (Pinocchio's by default,
:mod:`micromacro.simulation.engine`, called from Python by :class:`micromacro.simulation.ClosedLoop`)
and the algebra around them. At the paper robot's size (6 coordinates, 22 segment joints) that
algebra is some fifty small array operations; in numpy each costs a fixed ~0.5 us of interpreter
overhead, together about twice Pinocchio's own time. Here it is two compiled calls: :func:`prepare`
before the passes and :func:`closed_loop` after.

The closed loop is the composition of compiled models, in the Model/Data style of Pinocchio and
Crocoddyl, each built by the module that owns its quantities (:class:`LoopModel`):

    plant    PlantModel    micromacro.simulation.plant      eq. (1): P by columns, [K D], B
    nominal  NominalModel  micromacro.model.measurement     the controller's model on the plant's
                                                            coordinates: P_nom T, P_nom, [K T, D T]
    macro    MacroModel    micromacro.control.macro         the reference's spline, Kp, Kd, the macro joints
    path     PathModel     micromacro.control.paths         the path's kind and parameters
    law      LawModel      micromacro.control.law           gains, G, axes, partition, torque limits, reach

and the buffers of one evaluation are the named arrays of one :class:`LoopData`. The equations are
those modules' compiled functions, the same the Python API calls: eq. (1) for the plant
(:func:`micromacro.simulation.plant.accelerations`, its derivative
:func:`~micromacro.simulation.plant.derivatives`) and for the nominal model
(:func:`micromacro.model.projection.modal_terms`), the macro law's acceleration, the path, the
constraint law (eqs. 2, 6-17) and the reach test. The closed loop is the plant under the paper's
controller, :func:`constraint_controller` (the torques from the time, the state and the
controller's own states) then eq. (1); its Jacobian is the chain rule, the controller's
d tau / d x (:func:`constraint_controller_derivative`) through eq. (1) differentiated
(:func:`structured_jacobian`). What is here: that composition, the loop's bookkeeping (the state
of the last evaluation) and the status codes.

A kernel takes the model and data as one :class:`Loop` (a numba structref: numba types a call's
NamedTuple arguments by walking their fields, ~0.3 us per array, and the models and data hold
some sixty; a structref is one pointer), and :func:`compiled` gives a kernel's compiled overload
for given argument types, called without numba's type dispatch. Shapes: n coordinates of the
plant, nn of the nominal model, nv segment joints of a model, m actuators, p constrained axes,
nr rigid joints.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numba
import numpy as np
from numba.core import cgutils, types
from numba.experimental import structref
from numba.extending import intrinsic
from numba.np.arrayobj import make_array
from numpy.typing import NDArray

from ..control import law
from ..control.law import LawModel, LawWork
from ..control.macro import MacroModel, macro_acceleration, macro_torque_derivative, macro_torques
from ..control.paths import PATH_PYTHON, PathModel, path_rows
from ..jit import njit
from ..model import projection
from ..model.measurement import NominalModel
from ..model.projection import Csc
from . import plant
from .plant import PlantModel

Array = NDArray[np.float64]

# status codes of prepare() and closed_loop(): errors, then (from REACH on) the reach tests of
# micromacro.control.law.reach_status, which leave a complete, finite right-hand side behind
OK = law.OK
DIVERGED = plant.DIVERGED  # non-finite state or a rate beyond the divergence limit
BAD_SHAPE = plant.BAD_SHAPE  # x is not of length 2 n
MTILDE_SINGULAR = 3  # eq. (10)'s Mtilde has a zero pivot
PLANT_NOT_PD = plant.NOT_PD  # the plant's mass matrix is not positive definite
NON_FINITE = plant.NON_FINITE  # a non-finite right-hand side from a finite state (a non-finite G, t or path)
REACH = law.OUT_OF_REACH
OUT_OF_REACH = law.OUT_OF_REACH  # the path point is beyond reach_ratio of the micro arm's reach
NEAR_SINGULAR = law.NEAR_SINGULAR  # 1 / sigma_max(M') below the singularity threshold (exact, p <= 2)
CHECK_MOBILITY = law.CHECK_MOBILITY  # p > 2 and the Frobenius bound is inconclusive: decide in Python


# ----------------------------------------------------------------------------- model and data
class LoopModel(NamedTuple):
    """The closed loop's models, each its module's (built by :class:`micromacro.simulation.ClosedLoop`).

    Attributes:
        plant: eq. (1) of the plant (:func:`micromacro.simulation.plant.plant_model`).
        nominal: the controller's model on the plant's coordinates (:func:`micromacro.model.measurement.nominal_model`).
        macro: the macro law (:attr:`micromacro.control.macro.MacroComputedTorque.model`).
        path: the path (:func:`micromacro.control.paths.compiled_path`).
        law: the constraint law (:attr:`micromacro.control.controller.ConstraintController.law_model`).
        sensor: each plant coordinate's direction in the measured model's segment joints, by
            columns (the plant's P, or the nominal model's P_nom T with nominal kinematics): what
            the measured point's derivatives are carried along.
    """

    plant: PlantModel
    nominal: NominalModel
    macro: MacroModel
    path: PathModel
    law: LawModel
    sensor: Csc


class LoopData(NamedTuple):
    """The buffers of one closed-loop evaluation (built by :func:`loop_data`; one per loop and
    thread). :func:`prepare` writes the first group (the engine's inputs), :func:`closed_loop` the
    diagnostics and its workspace.

    Attributes:
        q_plant, v_plant: P q [rad], P q' [rad/s], the plant's segment joints (nv_plant,).
        q_nom, v_nom: P_nom T q, P_nom T q' (nv_nom,), the nominal model's (M1).
        theta, dtheta: the rigid joints' angles [rad] and rates [rad/s] (nr,).
        acc: the macro law's acceleration q_r'' + Kp (q_r - theta) + Kd (q_r' - theta') (nr,) [rad/s^2].
        path_rows: p_d, p_d', p_d'' at t (3, 3) [m, m/s, m/s^2] (written by Python for a path of
            kind PATH_PYTHON).
        z: the integral state (p,) [m s] of (14i), written by Python before :func:`closed_loop`.
        h_hat: the estimated gravity mismatch Y(q) (theta_hat - theta_nom) (nn,) [N m, N] (adaptive),
            written by Python.
        x_eval: [q; q'; t] of the last :func:`prepare` (2 n + 1,) (t NaN after the plant's passes alone).
        u: the macro torques U as applied (m - p,) [N m].
        c: the constraint torques C (13) as applied (p,) [N m].
        m_prime: M' (12) (p, p).
        delta, ddelta: the measured path error (2) [m] and its rate [m/s] (p,).
        f_eval: x' = [q'; q''] of the last complete :func:`closed_loop` (2 n,).
        m_nom, h_nom: the nominal model's M and h (1) (nn, nn), (nn,); tmp_nom (nn, nv_nom) workspace.
        m_plant, h_plant: the plant's M (then its Cholesky factor) and h (n, n), (n,); tmp_plant (n, nv_plant).
        law: the constraint law's workspace (Mtilde (10) as assembled, its LU factors, the
            right-hand sides, w, M' w + h').
        a_rows, adq, edot: A = dg/dq (p, nn), Adot q' (p,), Edot = p_d'' (p,) [m/s^2] (8).
        tau: tau = [U; C] in actuator order, as applied (m,) [N m].
        a_plant, a_nom: the accelerations the Jacobian's RNEA derivatives are taken at (nv_plant,),
            (nv_nom,) [rad/s^2] (:func:`jacobian_inputs`).
    """

    q_plant: Array
    v_plant: Array
    q_nom: Array
    v_nom: Array
    theta: Array
    dtheta: Array
    acc: Array
    path_rows: Array
    z: Array
    h_hat: Array
    x_eval: Array
    u: Array
    c: Array
    m_prime: Array
    delta: Array
    ddelta: Array
    f_eval: Array
    m_nom: Array
    h_nom: Array
    tmp_nom: Array
    m_plant: Array
    h_plant: Array
    tmp_plant: Array
    law: LawWork
    a_rows: Array
    adq: Array
    edot: Array
    tau: Array
    a_plant: Array
    a_nom: Array


def loop_data(model: LoopModel, nv_plant: int, nv_nom: int) -> LoopData:
    """Fresh (zero) buffers of :class:`LoopData` for ``model``, whose plant and nominal model have
    ``nv_plant`` and ``nv_nom`` segment joints (the engine's models')."""
    n = model.plant.n
    m = model.plant.b.shape[1]
    nn = model.nominal.kd.shape[0]
    p = model.law.ax.shape[0]
    nr = model.macro.kp.shape[0]
    z = np.zeros
    return LoopData(
        q_plant=z(nv_plant),
        v_plant=z(nv_plant),
        q_nom=z(nv_nom),
        v_nom=z(nv_nom),
        theta=z(nr),
        dtheta=z(nr),
        acc=z(nr),
        path_rows=z((3, 3)),
        z=z(p),
        h_hat=z(nn),
        x_eval=z(2 * n + 1),
        u=z(m - p),
        c=z(p),
        m_prime=z((p, p)),
        delta=z(p),
        ddelta=z(p),
        f_eval=z(2 * n),
        m_nom=z((nn, nn)),
        h_nom=z(nn),
        tmp_nom=z((nn, nv_nom)),
        m_plant=z((n, n)),
        h_plant=z(n),
        tmp_plant=z((n, nv_plant)),
        law=law.law_work(nn, p),
        a_rows=z((p, nn)),
        adq=z(p),
        edot=z(p),
        tau=z(m),
        a_plant=z(nv_plant),
        a_nom=z(nv_nom),
    )


@structref.register
class LoopType(types.StructRef):
    """numba's type of :class:`Loop` (its fields: ``model``, ``data``)."""

    def preprocess_fields(self, fields: Any) -> Any:
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Loop(structref.StructRefProxy):
    """The closed loop's :class:`LoopModel` and :class:`LoopData` as one compiled object, the
    kernels' first argument (``loop.model``, ``loop.data`` in compiled code). It refers to the
    data's arrays (no copy): the kernels' writes are seen through them. Built by :func:`bind`."""

    __slots__ = ()

    def __new__(cls, model: LoopModel, data: LoopData) -> Loop:
        return bind(model, data)


structref.define_constructor(Loop, LoopType, ["model", "data"])
structref.define_boxing(LoopType, Loop)


@njit
def bind(model: LoopModel, data: LoopData) -> Loop:
    """The :class:`Loop` of ``model`` and ``data`` (compiled once, cached on disk)."""
    return Loop(model, data)


def _unowned(context: Any, builder: Any, ty: Any, value: Any) -> Any:
    """``value`` of type ``ty`` with every array's meminfo null (recursively through tuples)."""
    if isinstance(ty, types.Array):
        ary = make_array(ty)(context, builder, value=value)
        ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
        return getattr(ary, "_getvalue")()  # noqa: B009  numba's struct-proxy accessor (its extending API)
    if isinstance(ty, types.BaseTuple):
        for i, member in enumerate(ty):
            value = builder.insert_value(value, _unowned(context, builder, member, builder.extract_value(value, i)), i)
    return value


@intrinsic
def borrowed(typingctx: Any, loop: Any) -> Any:
    """``(loop.model, loop.data)`` in compiled code without reference counts: every array's
    meminfo null, so that numba counts no references to the models' and data's sixty arrays
    (their operations on a null meminfo are removed when compiled). Valid while ``loop`` is
    alive, as it is within a kernel's call (the arrays are the Python-side NamedTuples')."""
    if not isinstance(loop, LoopType):
        return None
    model_ty, data_ty = loop.field_dict["model"], loop.field_dict["data"]
    retty = types.Tuple((model_ty, data_ty))

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        meminfo = cgutils.create_struct_proxy(sig.args[0])(context, builder, value=args[0]).meminfo
        payload_ty = sig.args[0].get_data_type()
        ptr = builder.bitcast(
            context.nrt.meminfo_data(builder, meminfo), context.get_value_type(payload_ty).as_pointer()
        )
        payload = cgutils.create_struct_proxy(payload_ty)(context, builder, ref=ptr)
        model = _unowned(context, builder, model_ty, payload.model)
        data = _unowned(context, builder, data_ty, payload.data)
        return context.make_tuple(builder, retty, (model, data))

    return retty(loop), codegen


def loop_type(model: LoopModel, data: LoopData) -> LoopType:
    """numba's type of ``Loop(model, data)`` without building one (which compiles :func:`bind`):
    what a process that compiles kernels by signature only needs."""
    return LoopType([("model", numba.typeof(model)), ("data", numba.typeof(data))])


def compiled(kernel: Any, *args: object) -> Callable[..., Any]:
    """``kernel``'s compiled overload for the types of ``args`` (compiled, or loaded from numba's
    disk cache, now): called with arguments of exactly those types (dtype, dimensions, layout),
    it runs without numba's type dispatch, which a :class:`Loop` argument makes ~1 us. ``kernel``
    itself when it is not a numba dispatcher."""
    compile_overload = getattr(kernel, "compile", None)
    if compile_overload is None:
        return kernel
    return compile_overload(tuple(numba.typeof(a) for a in args))


# ----------------------------------------------------------------------------- the closed loop
@njit
def prepare(loop: Loop, x: Array, t: float) -> int:
    """Before the engine's passes: the segment-joint states of both models, the macro law's
    joint-space acceleration and the path, into the loop's data:

        q_plant, v_plant = P q, P q';  q_nom, v_nom = P_nom T q, P_nom T q' (T: eq. M1 of
                           micromacro.model.measurement, I when the structures are equal)
        theta, dtheta    = the rigid joints' angles [rad] and rates [rad/s]
        acc              = q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')  (macro_acceleration)
        path_rows        = p_d, p_d', p_d'' at t (path_rows; the arc of eq. 20 or the line; a
                           path of kind PATH_PYTHON: Python writes them)

    Args:
        x: state [q; q'] (2 n,) [rad, m; rad/s, m/s]; t: time [s].

    Returns OK, BAD_SHAPE or DIVERGED (x not finite, or a rate beyond the divergence limit;
    nothing written)."""
    model, data = borrowed(loop)
    status = plant.lift_state(model.plant, x, data.q_plant, data.v_plant)  # P q, P q' (1)
    if status != OK:
        return status
    n = model.plant.n
    lift = model.nominal.lift
    projection.lift(x[:n], lift.ptr, lift.row, lift.val, data.q_nom)  # P_nom T q (M1)
    projection.lift(x[n:], lift.ptr, lift.row, lift.val, data.v_nom)
    theta, dtheta = data.theta, data.dtheta
    for i in range(theta.shape[0]):
        theta[i] = x[i]
        dtheta[i] = x[n + i]
    macro_acceleration(model.macro, t, theta, dtheta, data.acc)
    if model.path.kind != PATH_PYTHON:
        path_rows(model.path, t, data.path_rows)
    x_eval = data.x_eval  # what the engine's passes are about to be evaluated at
    for i in range(2 * n):
        x_eval[i] = x[i]
    x_eval[2 * n] = t
    return OK


@njit(inline=True)
def constraint_controller(
    model: LoopModel,
    data: LoopData,
    x: Array,
    m_nom: Array,
    h_nom: Array,
    jac_nom: Array,
    bias_nom: Array,
    p_sensor: Array,
    v_sensor: Array,
    tau_rigid: Array,
) -> int:
    """The paper's controller: the actuator torques tau = [U; C] (m,) [N m] into ``data.tau``,
    clamped to the actuators' limits (:func:`micromacro.control.law.applied_torques`), from the
    time (the path's rows and the macro law's acceleration :func:`prepare` left in the data), the
    state x = [q; q'] and the controller's own states (z, h_hat in the data): eqs. (1) of the
    nominal model, (2), (5)-(17). Writes U, C as applied, M', delta, delta' and the law's
    workspace (Mtilde). Returns OK or MTILDE_SINGULAR.

    Args:
        m_nom, h_nom: the nominal model's CRBA (nv, nv) and RNEA at q'' = 0 (nv,), segment joints.
        jac_nom: its end-effector Jacobian (6 or 3, nv), world-aligned; bias_nom: Jdot q' (3,) [m/s^2].
        p_sensor, v_sensor: the measured end-effector position [m] and velocity [m/s] (3,).
        tau_rigid: RNEA of the rigid macro model at (theta, theta', acc) (nr,) [N m].
    """
    law_model, nominal = model.law, model.nominal
    ax, path, delta, ddelta = law_model.ax, data.path_rows, data.delta, data.ddelta
    mn, hn = data.m_nom, data.h_nom
    projection.modal_terms(nominal.projection, nominal.kd, x, m_nom, h_nom, mn, hn, data.tmp_nom)  # (1), nominal
    if law_model.estimate:  # adaptive: the nominal model with its estimated gravity mismatch
        h_hat = data.h_hat
        for i in range(hn.shape[0]):
            hn[i] += h_hat[i]
    a, adq, edot, p_nom = data.a_rows, data.adq, data.edot, nominal.projection
    projection.project_rows(jac_nom, ax, p_nom.ptr, p_nom.row, p_nom.val, a)  # A (8)
    for r in range(ax.shape[0]):
        adq[r] = bias_nom[ax[r]]  # Adot q' (8)
        edot[r] = path[2, ax[r]]  # Edot = p_d'' (8)
    law.path_error(p_sensor, v_sensor, path, ax, delta, ddelta)  # the measured delta (2)
    u, c = data.u, data.c
    macro_torques(model.macro, tau_rigid, u)  # the macro law: U = S_U RNEA_rigid(theta, theta', acc)
    if not law.constraint_law(law_model, mn, hn, a, adq, edot, u, delta, ddelta, data.z, data.law, data.m_prime, c):
        return MTILDE_SINGULAR  # C (13), (17) with M' (12), Mtilde (10), w (14), (14i)
    law.applied_torques(law_model, u, c, data.tau)  # tau = [U; C], clamped to the torque limits
    return OK


@njit
def closed_loop(
    loop: Loop,
    x: Array,
    m_nom: Array,
    h_nom: Array,
    jac_nom: Array,
    bias_nom: Array,
    tip_nom: Array,
    m_plant: Array,
    h_plant: Array,
    p_sensor: Array,
    v_sensor: Array,
    tau_rigid: Array,
    out: Array,
) -> int:
    """After the engine's passes: the controller's torques (:func:`constraint_controller`), the
    plant's accelerations under them (eq. 1, :func:`micromacro.simulation.plant.accelerations`)
    and the reach test; returns a status code.

    Args:
        x: state [q; q'] (2 n,).
        m_nom, h_nom, jac_nom, bias_nom: the nominal model's passes (:func:`constraint_controller`).
        tip_nom: its macro tip position (3,) [m].
        m_plant, h_plant: the plant's CRBA and RNEA, segment joints.
        p_sensor, v_sensor, tau_rigid: the measurement and the rigid macro model's RNEA
            (:func:`constraint_controller`).
        out: x' = [q'; q''] (2 n,), written.

    The loop's data: as :func:`prepare` left it (path_rows: p_d, p_d', p_d'' at t); its z (the
    integral state of (14i)) and h_hat (the estimated gravity mismatch, added to the nominal h when
    the law's ``estimate`` is set) as the caller wrote them; the diagnostics (U, C, M', delta,
    delta', Mtilde) written.
    """
    model, data = borrowed(loop)
    status = constraint_controller(model, data, x, m_nom, h_nom, jac_nom, bias_nom, p_sensor, v_sensor, tau_rigid)
    if status != OK:
        return status
    # (1): M_plant q'' = B tau - h_plant
    status = plant.accelerations(
        model.plant, x, data.tau, m_plant, h_plant, data.m_plant, data.h_plant, data.tmp_plant, out
    )
    if status != OK:
        return status
    f_eval = data.f_eval
    for i in range(out.shape[0]):
        f_eval[i] = out[i]
    # the micro arm's reach |p_d - macro tip| and mobility 1 / sigma_max(M') against their thresholds
    law_model = model.law
    return law.reach_status(
        data.path_rows[0], tip_nom, law_model.ax, law_model.reach_limit, data.m_prime, law_model.mobility_min
    )


# ----------------------------------------------------------------------------- the plant alone
@njit
def prepare_plant(loop: Loop, x: Array) -> int:
    """Before the plant's passes alone: q_plant, v_plant = P q, P q' in the loop's data.
    Returns OK, BAD_SHAPE or DIVERGED (nothing written), as :func:`prepare`."""
    model, data = borrowed(loop)
    status = plant.lift_state(model.plant, x, data.q_plant, data.v_plant)
    if status == OK:
        data.x_eval[2 * model.plant.n] = math.nan  # the plant's passes no longer those of the last prepare()
    return status


@njit
def plant_rhs(loop: Loop, x: Array, m_full: Array, h_full: Array, tau: Array, out: Array) -> int:
    """The plant alone under given actuator torques (sampled-data control: tau held between
    samples): eq. (1) (:func:`micromacro.simulation.plant.accelerations`), x' = [q'; q''] into
    ``out`` (2 n,), M's Cholesky factor left in the data's m_plant.

    Args:
        x: state [q; q'] (2 n,); m_full, h_full: the plant's CRBA and RNEA (segment joints).
        tau: the actuator torques (m,) [N m], applied as given (already within the limits).
    Returns OK, BAD_SHAPE (tau), PLANT_NOT_PD or NON_FINITE."""
    model, data = borrowed(loop)
    return plant.accelerations(model.plant, x, tau, m_full, h_full, data.m_plant, data.h_plant, data.tmp_plant, out)


@njit
def plant_jacobian(loop: Loop, dq_full: Array, dv_full: Array, dtau: Array, jac: Array) -> int:
    """df/dx (2 n, 2 n) of eq. (1) into ``jac`` (:func:`micromacro.simulation.plant.derivatives`),
    at the state whose solve left the plant's Cholesky factor in the data (:func:`closed_loop` or
    :func:`plant_rhs`): the plant's RNEA derivatives (``dq_full``, ``dv_full``, segment joints)
    taken at its own q'', and ``dtau`` (m, 2 n) the torques' derivatives (zeros: torques held).
    Returns OK or PLANT_NOT_PD."""
    model, data = borrowed(loop)
    if not plant.derivatives(model.plant, data.m_plant, dq_full, dv_full, dtau, jac):
        return PLANT_NOT_PD
    return OK


# ----------------------------------------------------------------------------- the structured Jacobian
JAC_STEP = 1e-7  # relative finite-difference step of the closed-loop Jacobians (ClosedLoop.jacobian)


@njit
def jacobian_inputs(loop: Loop, x: Array, t: float) -> bool:
    """Whether the loop's last evaluation (:func:`prepare` and :func:`closed_loop`) was at
    (t [s], x), and if so the accelerations :func:`structured_jacobian`'s derivatives are taken
    at, from it, written into the data: the plant's segment-joint accelerations ``a_plant`` =
    P q'' [rad/s^2] (nv_plant,) of that evaluation's x', and the nominal model's ``a_nom`` =
    P_nom q''_law (nv_nom,) of the law's planned accelerations (the last column of the law's
    right-hand sides, eq. 10). False (nothing written) when it was not."""
    model, data = borrowed(loop)
    n2 = x.shape[0]
    n = n2 // 2
    x_eval = data.x_eval
    if not x_eval[n2] == t:  # (NaN after the plant's passes alone)
        return False
    for i in range(n2):
        if not x_eval[i] == x[i]:
            return False
    p_plant, p_nom = model.plant.projection, model.nominal.projection
    projection.lift(data.f_eval[n:], p_plant.ptr, p_plant.row, p_plant.val, data.a_plant)
    rhs = data.law.rhs
    projection.lift(rhs[:, rhs.shape[1] - 1], p_nom.ptr, p_nom.row, p_nom.val, data.a_nom)
    return True


@njit(inline=True)
def constraint_controller_derivative(
    model: LoopModel,
    data: LoopData,
    x: Array,
    dhn_dq: Array,
    dhn_dv: Array,
    da_dq: Array,
    da_dv: Array,
    dps_dq: Array,
    dvs_dq: Array,
    dtr_dq: Array,
    dtr_dv: Array,
    m_r: Array,
    dtau: Array,
) -> bool:
    """d tau / d x (m, 2 n) of :func:`constraint_controller` into ``dtau``, at the state of its
    last evaluation (M, Mtilde, the law's q'' and the torques as applied, in the data), from the
    engine's derivatives (:data:`micromacro.simulation.engine.DERIVATIVES`, segment joints).

    Each state direction e_c moves, through its direction in the segment joints (the nominal
    model's lift P_nom T, the measured model's ``sensor``): the nominal residual M q'' + h
    (:func:`micromacro.model.projection.residual_derivative`, Pinocchio's RNEA derivatives at the
    law's q'' held) and the end-effector's classical acceleration there; the measured delta and
    delta' (2), hence w (14) (:func:`micromacro.control.law.path_derivatives`); the macro torques
    U (:func:`micromacro.control.macro.macro_torque_derivative`).
    :func:`~micromacro.control.law.constraint_law_derivative` gives dC; a torque clamped at its
    limit does not move (:func:`~micromacro.control.law.applied_torque_derivative`). False when
    Mtilde's factorisation cannot be reused."""
    law_model, nominal = model.law, model.nominal
    n2 = x.shape[0]
    p = law_model.ax.shape[0]
    # the nominal residual (1) and the end-effector's classical acceleration (8) at the law's q''
    dr = projection.residual_derivative(dhn_dq, dhn_dv, nominal.lift, nominal.projection, nominal.kd)
    aq, av = projection.times_columns(da_dq, nominal.lift), projection.times_columns(da_dv, nominal.lift)  # (3, n)
    sq = projection.times_columns(dps_dq, model.sensor)  # d v / d q' = d p / d q
    vq = projection.times_columns(dvs_dq, model.sensor)
    dae, dw = np.empty((p, n2)), np.empty((p, n2))
    law.path_derivatives(law_model, aq, av, sq, vq, dae, dw)
    du = np.empty((law_model.u_idx.shape[0], n2))
    macro_torque_derivative(model.macro, dtr_dq, dtr_dv, m_r, du)
    dc = np.empty((p, n2))
    if not law.constraint_law_derivative(law_model, data.m_nom, data.law.mtilde, dr, dae, dw, du, dc):
        return False
    law.applied_torque_derivative(law_model, data.tau, du, dc, dtau)  # tau = [U; C] as applied
    return True


@njit
def structured_jacobian(
    loop: Loop,
    x: Array,
    dhn_dq: Array,
    dhn_dv: Array,
    da_dq: Array,
    da_dv: Array,
    dhp_dq: Array,
    dhp_dv: Array,
    dps_dq: Array,
    dvs_dq: Array,
    dtr_dq: Array,
    dtr_dv: Array,
    m_r: Array,
    jac: Array,
) -> int:
    """df/dx (2 n, 2 n) of the closed loop at the state of its last evaluation, into ``jac``, in
    closed form: the chain rule of its parts' derivatives, df/dx = F_x + F_tau dtau/dx, written as
    one solve per direction, M_plant dq'' = B dtau - d(M_plant q'' + h_plant)
    (:func:`micromacro.simulation.plant.derivatives` with the controller's dtau of
    :func:`constraint_controller_derivative`; the plant's RNEA derivatives ``dhp_dq``, ``dhp_dv``
    taken at its own q''). Exact up to rounding: no differences, no engine pass per direction.

    Returns OK, or MTILDE_SINGULAR or PLANT_NOT_PD when the evaluation's factorisations cannot
    be reused (a state the integration cannot be at)."""
    model, data = borrowed(loop)
    dtau = np.empty((data.tau.shape[0], x.shape[0]))
    if not constraint_controller_derivative(
        model, data, x, dhn_dq, dhn_dv, da_dq, da_dv, dps_dq, dvs_dq, dtr_dq, dtr_dv, m_r, dtau
    ):
        return MTILDE_SINGULAR
    if not plant.derivatives(model.plant, data.m_plant, dhp_dq, dhp_dv, dtau, jac):
        return PLANT_NOT_PD
    return OK
