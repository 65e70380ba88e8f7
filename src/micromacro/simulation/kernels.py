"""Compiled kernels of the closed loop's right-hand side (numba, cached on disk).

One evaluation of x' = f(t, x) is the engine's passes (Pinocchio's by default,
:mod:`micromacro.simulation.engine`, called from Python by :class:`micromacro.simulation.ClosedLoop`)
and the algebra around them. At the paper robot's size (6 coordinates, 22 segment joints) that
algebra is some fifty small array operations; in numpy each costs a fixed ~0.5 us of interpreter
overhead, together about twice Pinocchio's own time. Here it is two compiled calls: :func:`prepare`
before the passes and :func:`closed_loop` after.

The equations are not written here: the projections of eq. (1) are
:mod:`micromacro.model.projection`'s, the macro law's acceleration :mod:`micromacro.control.macro`'s,
the path :mod:`micromacro.control.paths`'s, the constraint law (eqs. 2, 6-17) and the reach test
:mod:`micromacro.control.law`'s, the same functions the Python API calls. What is here: unpacking the
constants (laid out by :mod:`micromacro.simulation.constants`), the plant's eq. (1) and the status
codes. Shapes: n coordinates, nv segment joints of a model, m actuators, p constrained axes,
k = n - p, nr rigid joints.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..control import law
from ..control.macro import macro_acceleration
from ..control.paths import PATH_PYTHON, path_rows
from ..jit import njit
from ..model.projection import lift, project, project_rows, project_vector
from .constants import SLOT as S
from .constants import borrowed_view, floats1, floats2, floats3, ints1

Array = NDArray[np.float64]

# status codes of prepare() and closed_loop(): errors, then (from REACH on) the reach tests of
# micromacro.control.law.reach_status, which leave a complete, finite right-hand side behind
OK = law.OK
DIVERGED = 1  # non-finite state or a rate beyond the divergence limit
BAD_SHAPE = 2  # x is not of length 2 n
MTILDE_SINGULAR = 3  # eq. (10)'s Mtilde has a zero pivot
PLANT_NOT_PD = 4  # the plant's mass matrix is not positive definite
NON_FINITE = 5  # a non-finite right-hand side from a finite state (a non-finite G, t or path)
REACH = law.OUT_OF_REACH
OUT_OF_REACH = law.OUT_OF_REACH  # the path point is beyond reach_ratio of the micro arm's reach
NEAR_SINGULAR = law.NEAR_SINGULAR  # 1 / sigma_max(M') below the singularity threshold (exact, p <= 2)
CHECK_MOBILITY = law.CHECK_MOBILITY  # p > 2 and the Frobenius bound is inconclusive: decide in Python


# ----------------------------------------------------------------------------- linear algebra
@njit
def cholesky_solve(a: Array, b: Array) -> bool:
    """Solve a x = b in place for symmetric positive definite a (n, n; overwritten by its
    Cholesky factor L in the lower triangle) and b (n,). False when a is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for kk in range(j):
            s -= a[j, kk] * a[j, kk]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for kk in range(j):
                s -= a[i, kk] * a[j, kk]
            a[i, j] = s / d
    return cholesky_factored_solve(a, b)


@njit
def cholesky_factored_solve(l: Array, b: Array) -> bool:
    """Solve a x = b in place (b (n,)) from the Cholesky factor L of a in the lower triangle of
    ``l`` (as :func:`cholesky_solve` leaves it). False when a pivot is not positive."""
    n = l.shape[0]
    for i in range(n):  # L y = b
        if not l[i, i] > 0.0:
            return False
        s = b[i]
        for kk in range(i):
            s -= l[i, kk] * b[kk]
        b[i] = s / l[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = b[i]
        for kk in range(i + 1, n):
            s -= l[kk, i] * b[kk]
        b[i] = s / l[i, i]
    return True


# ----------------------------------------------------------------------------- the plant's eq. (1)
@njit
def plant_accelerations(x: Array, mp: Array, hp: Array, tau: Array, b: Array, out: Array) -> int:
    """Eq. (1) solved for q'': M q'' = B tau - h, into out = [q'; q''] (2 n,); returns OK,
    PLANT_NOT_PD or NON_FINITE. The one solve of the closed loop (:func:`closed_loop`) and of the
    plant alone under held torques (:func:`plant_rhs`).

    Args:
        x: state [q; q'] (2 n,) [rad, m; rad/s, m/s].
        mp: the plant's modal M (n, n), overwritten by its Cholesky factor; hp: its h (n,) [N m, N].
        tau: the actuator torques (m,) [N m]; b: the actuation matrix B (n, m).
    """
    n, m = mp.shape[0], tau.shape[0]
    for i in range(n):
        s = -hp[i]
        for j in range(m):
            s += b[i, j] * tau[j]
        out[n + i] = s
        out[i] = x[n + i]
    if not cholesky_solve(mp, out[n:]):
        return PLANT_NOT_PD
    for i in range(2 * n):
        if not math.isfinite(out[i]):
            return NON_FINITE
    return OK


@njit
def _state_status(x: Array, cf: Array, ci: NDArray[np.int64]) -> int:
    """OK, BAD_SHAPE, or DIVERGED (x not finite, or a rate beyond the divergence limit)."""
    n = ci[S.N_COORD]
    if x.shape[0] != 2 * n:
        return BAD_SHAPE
    lim = cf[S.DIVERGENCE]
    for i in range(2 * n):
        xi = x[i]
        if not math.isfinite(xi) or (i >= n and abs(xi) > lim):
            return DIVERGED
    return OK


@njit
def prepare_plant(x: Array, cf: Array, ci: NDArray[np.int64], buf: Array) -> int:
    """Before the plant's passes alone: Q_PLANT, V_PLANT = P_plant q, P_plant q' in ``buf``.
    Returns OK, BAD_SHAPE or DIVERGED (nothing written), as :func:`prepare`."""
    status = _state_status(x, cf, ci)
    if status != OK:
        return status
    n = ci[S.N_COORD]
    floats1(buf, ci, S.X_EVAL)[2 * n] = math.nan  # the plant's passes no longer those of the last prepare()
    ptr, row, val = ints1(ci, S.PTR_PLANT), ints1(ci, S.ROW_PLANT), floats1(cf, ci, S.VAL_PLANT)
    lift(x[:n], ptr, row, val, floats1(buf, ci, S.Q_PLANT))
    lift(x[n:], ptr, row, val, floats1(buf, ci, S.V_PLANT))
    return OK


@njit
def plant_rhs(
    x: Array, m_plant: Array, h_plant: Array, tau: Array, cf: Array, ci: NDArray[np.int64], out: Array, buf: Array
) -> int:
    """The plant alone under given actuator torques (sampled-data control: tau held between
    samples): eq. (1) with the plant's modal M and h, x' = [q'; q''] into ``out`` (2 n,).

    Args:
        x: state [q; q'] (2 n,); m_plant, h_plant: the plant's CRBA and RNEA (segment joints).
        tau: the actuator torques (m,) [N m], applied as given (already within the limits).
    Returns OK, PLANT_NOT_PD or NON_FINITE."""
    mp, hp, tmp = floats2(buf, ci, S.M_PL), floats1(buf, ci, S.H_PL), floats1(buf, ci, S.TMP)
    _modal(x, m_plant, h_plant, cf, ci, S.PTR_PLANT, S.ROW_PLANT, S.VAL_PLANT, S.KD_PLANT, mp, hp, tmp)
    return plant_accelerations(x, mp, hp, tau, floats2(cf, ci, S.B_MAT), out)


# ----------------------------------------------------------------------------- the closed loop
@njit
def prepare(x: Array, t: float, cf: Array, ci: NDArray[np.int64], buf: Array) -> int:
    """Before the engine's passes: the segment-joint states of both models, the macro law's
    joint-space acceleration and the path, in the ``work`` part of the loop's buffer ``buf``
    (:data:`~micromacro.simulation.constants.TABLE`):

        Q_PLANT, V_PLANT = P_plant q, P_plant q';  Q_NOM, V_NOM = P_nom T q, P_nom T q' (T: eq. M1 of
                           micromacro.model.measurement, I when the structures are equal)
        THETA, DTHETA    = the rigid joints' angles [rad] and rates [rad/s]
        ACC              = q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')  (macro_acceleration)
        PATH_ROWS        = p_d, p_d', p_d'' at t (path_rows; the arc of eq. 20 or the line; a
                           path of kind PATH_PYTHON: Python writes them)

    Args:
        x: state [q; q'] (2 n,) [rad, m; rad/s, m/s]; t: time [s].

    Returns OK, BAD_SHAPE or DIVERGED (x not finite, or a rate beyond the divergence limit;
    nothing written)."""
    n, nr = ci[S.N_COORD], ci[S.N_RIGID]
    status = _state_status(x, cf, ci)
    if status != OK:
        return status
    q, v = x[:n], x[n:]
    for s_ptr, s_row, s_val, s_q, s_v in (
        (S.PTR_PLANT, S.ROW_PLANT, S.VAL_PLANT, S.Q_PLANT, S.V_PLANT),
        (S.PTR_NOM, S.ROW_NOM, S.VAL_NOM, S.Q_NOM, S.V_NOM),
    ):
        ptr, row, val = ints1(ci, s_ptr), ints1(ci, s_row), floats1(cf, ci, s_val)
        lift(q, ptr, row, val, floats1(buf, ci, s_q))  # q_full = P q
        lift(v, ptr, row, val, floats1(buf, ci, s_v))  # q_full' = P q'
    theta, dtheta = floats1(buf, ci, S.THETA), floats1(buf, ci, S.DTHETA)
    for i in range(nr):
        theta[i] = x[i]
        dtheta[i] = x[n + i]
    macro_acceleration(
        t,
        theta,
        dtheta,
        floats1(cf, ci, S.KNOTS),
        floats3(cf, ci, S.PIECES),
        floats2(cf, ci, S.REST_FF),
        floats1(cf, ci, S.MACRO_KP),
        floats1(cf, ci, S.MACRO_KD),
        floats1(buf, ci, S.ACC),
    )
    kind = ci[S.PATH_KIND]
    if kind != PATH_PYTHON:
        path_rows(t, kind, floats1(cf, ci, S.PATH), floats2(buf, ci, S.PATH_ROWS))
    x_eval = floats1(buf, ci, S.X_EVAL)  # what the engine's passes are about to be evaluated at
    for i in range(2 * n):
        x_eval[i] = x[i]
    x_eval[2 * n] = t
    return OK


@njit
def _modal(
    x: Array,
    mf: Array,
    hf: Array,
    cf: Array,
    ci: NDArray[np.int64],
    s_ptr: int,
    s_row: int,
    s_val: int,
    s_kd: int,
    m: Array,
    h: Array,
    tmp: Array,
) -> None:
    """(M, h) of eq. (1) in modal coordinates into m, h: M = P^T M_full P, h = P^T h_full + K q + D q'
    (the nominal model's from the plant's state x: [K T, D T] x, eq. M1 of micromacro.model.measurement)."""
    n, nv = m.shape[0], mf.shape[0]
    ptr, row, val = ints1(ci, s_ptr), ints1(ci, s_row), floats1(cf, ci, s_val)
    project(mf, ptr, row, val, m, borrowed_view(tmp, 0, (n, nv)))
    project_vector(hf, ptr, row, val, h)
    kd = floats2(cf, ci, s_kd)
    for a in range(n):
        s = 0.0
        for j in range(kd.shape[1]):
            s += kd[a, j] * x[j]  # K q + D q' = [K D] [q; q'] (1)
        h[a] += s


@njit
def _partition(cf: Array, ci: NDArray[np.int64]) -> law.Partition:
    """The partition (4), (6) of the loop's constants, as the law reads it."""
    return law.Partition(
        ints1(ci, S.R1),
        ints1(ci, S.R2),
        floats2(cf, ci, S.B12_B22INV),
        floats2(cf, ci, S.BBAR),
        floats2(cf, ci, S.B21),
        floats2(cf, ci, S.B22INV),
        ci[S.SIMPLE] == 1,
    )


@njit
def closed_loop(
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
    cf: Array,
    ci: NDArray[np.int64],
    out: Array,
    buf: Array,
) -> int:
    """After the engine's passes: eqs. (1), (2), (5)-(17) and the reach test; returns a status code.
    tau = [U; C] is clamped to the actuators' limits TAU_LIMIT (:func:`micromacro.control.law.saturate`)
    before eq. (1): U and C in ``aux`` are the torques applied.

    Args:
        x: state [q; q'] (2 n,).
        m_nom, h_nom: the nominal model's CRBA (nv, nv) and RNEA at q'' = 0 (nv,), segment joints.
        jac_nom: its end-effector Jacobian (6 or 3, nv), world-aligned; bias_nom: Jdot q' (3,) [m/s^2].
        tip_nom: its macro tip position (3,) [m].
        m_plant, h_plant: the plant's CRBA and RNEA, segment joints.
        p_sensor, v_sensor: the measured end-effector position [m] and velocity [m/s] (3,).
        tau_rigid: RNEA of the rigid macro model at (theta, theta', acc) (nr,) [N m].
        out: x' = [q'; q''] (2 n,), written.
        buf: the loop's buffer: its ``work`` part as :func:`prepare` left it (PATH_ROWS: p_d,
            p_d', p_d'' at t [m, m/s, m/s^2]); its ``aux`` part (U, C, M', delta, delta') and
            ``ws`` part (MTILDE: Mtilde (10) as built) are written. Its Z (the integral state of
            (14i)) and H_HAT (the estimated gravity mismatch, added to the nominal h when ESTIMATE
            is 1) are read as the caller wrote them.
    """
    m, p = ci[S.N_ACT], ci[S.N_AX]
    nu = m - p
    ax, path = ints1(ci, S.AX), floats2(buf, ci, S.PATH_ROWS)
    u, c, m_prime = floats1(buf, ci, S.U), floats1(buf, ci, S.C), floats2(buf, ci, S.M_PRIME)
    delta, ddelta = floats1(buf, ci, S.DELTA), floats1(buf, ci, S.DDELTA)
    mn, hn, mp, hp = (
        floats2(buf, ci, S.M_NOM),
        floats1(buf, ci, S.H_NOM),
        floats2(buf, ci, S.M_PL),
        floats1(buf, ci, S.H_PL),
    )
    a, adq, edot = floats2(buf, ci, S.A_ROWS), floats1(buf, ci, S.ADQ), floats1(buf, ci, S.EDOT)
    tmp = floats1(buf, ci, S.TMP)
    _modal(x, m_nom, h_nom, cf, ci, S.PTR_NOMP, S.ROW_NOMP, S.VAL_NOMP, S.KD_NOM, mn, hn, tmp)  # (1), nominal
    if ci[S.ESTIMATE] == 1:  # adaptive: the nominal model with its estimated gravity mismatch
        h_hat = floats1(buf, ci, S.H_HAT)
        for i in range(hn.shape[0]):
            hn[i] += h_hat[i]
    _modal(x, m_plant, h_plant, cf, ci, S.PTR_PLANT, S.ROW_PLANT, S.VAL_PLANT, S.KD_PLANT, mp, hp, tmp)  # plant
    project_rows(jac_nom, ax, ints1(ci, S.PTR_NOMP), ints1(ci, S.ROW_NOMP), floats1(cf, ci, S.VAL_NOMP), a)  # A (8)
    for r in range(p):
        adq[r] = bias_nom[ax[r]]  # Adot q' (8)
        edot[r] = path[2, ax[r]]  # Edot = p_d'' (8)
    law.path_error(p_sensor, v_sensor, path, ax, delta, ddelta)  # the measured delta (2)
    macro = ints1(ci, S.MACRO)
    for i in range(nu):  # the macro law: U = S_U RNEA_rigid(theta, theta', acc)
        u[i] = tau_rigid[macro[i]]
    part = _partition(cf, ci)
    work = law.LawWork(
        floats2(buf, ci, S.MTILDE),
        floats2(buf, ci, S.LU),
        floats2(buf, ci, S.RHS),
        floats1(buf, ci, S.W),
        floats1(buf, ci, S.MW_H),
    )
    if not law.constraint_law(
        mn,
        hn,
        a,
        adq,
        edot,
        u,
        delta,
        ddelta,
        cf[S.KP],
        cf[S.KV],
        cf[S.KI],
        floats1(buf, ci, S.Z),
        floats1(cf, ci, S.G_TERM),
        part,
        work,
        m_prime,
        c,
    ):  # C (13), (17) with M' (12), Mtilde (10), w (14), (14i)
        return MTILDE_SINGULAR

    # (1): M_plant q'' = B tau - h_plant, tau = [U; C] in actuator order, clamped to the torque limits
    tau, u_idx, c_idx = floats1(buf, ci, S.TAU), ints1(ci, S.U_IDX), ints1(ci, S.C_IDX)
    for i in range(nu):
        tau[u_idx[i]] = u[i]
    for r in range(p):
        tau[c_idx[r]] = c[r]
    law.saturate(tau, floats1(cf, ci, S.TAU_LIMIT))  # the actuators' effort limits: the torques applied
    for i in range(nu):  # U and C as applied (the loop's diagnostics, the result's records)
        u[i] = tau[u_idx[i]]
    for r in range(p):
        c[r] = tau[c_idx[r]]
    status = plant_accelerations(x, mp, hp, tau, floats2(cf, ci, S.B_MAT), out)
    if status != OK:
        return status
    f_eval = floats1(buf, ci, S.F_EVAL)
    for i in range(out.shape[0]):
        f_eval[i] = out[i]
    # the micro arm's reach |p_d - macro tip| and mobility 1 / sigma_max(M') against their thresholds
    return law.reach_status(path[0], tip_nom, ax, cf[S.REACH_LIMIT], m_prime, cf[S.MOBILITY_MIN])


# ----------------------------------------------------------------------------- the structured Jacobian
JAC_STEP = 1e-7  # relative finite-difference step of the closed-loop Jacobians (ClosedLoop.jacobian)


@njit
def jacobian_inputs(
    x: Array, t: float, cf: Array, ci: NDArray[np.int64], buf: Array, a_plant: Array, a_nom: Array
) -> bool:
    """Whether the loop's last evaluation (:func:`prepare` and :func:`closed_loop`) was at
    (t [s], x), and if so the accelerations :func:`structured_jacobian`'s derivatives are taken
    at, from it, written: the plant's segment-joint accelerations ``a_plant`` = P_plant q''
    [rad/s^2] (nv_plant,) of that evaluation's x', and the nominal model's ``a_nom`` = P_nom q''_law
    (nv_nom,) of the law's planned accelerations (the last column of the law's RHS, eq. 10).
    False (nothing written) when it was not."""
    n2 = x.shape[0]
    n = n2 // 2
    x_eval = floats1(buf, ci, S.X_EVAL)
    if not x_eval[n2] == t:  # (NaN after the plant's passes alone)
        return False
    for i in range(n2):
        if not x_eval[i] == x[i]:
            return False
    f_eval = floats1(buf, ci, S.F_EVAL)
    lift(f_eval[n:], ints1(ci, S.PTR_PLANT), ints1(ci, S.ROW_PLANT), floats1(cf, ci, S.VAL_PLANT), a_plant)
    rhs = floats2(buf, ci, S.RHS)
    lift(rhs[:, rhs.shape[1] - 1], ints1(ci, S.PTR_NOMP), ints1(ci, S.ROW_NOMP), floats1(cf, ci, S.VAL_NOMP), a_nom)
    return True


@njit
def _times(a: Array, d: tuple[NDArray[np.int64], NDArray[np.int64], Array]) -> Array:
    """a @ D (rows of a, n) for a (rows, nv) and D (nv, n) given by columns (csc: ptr, row, val)."""
    ptr, row, val = d
    out = np.zeros((a.shape[0], ptr.shape[0] - 1))
    for c in range(ptr.shape[0] - 1):
        for e in range(ptr[c], ptr[c + 1]):
            j, w = row[e], val[e]
            for i in range(a.shape[0]):
                out[i, c] += a[i, j] * w
    return out


@njit
def _project_columns(w: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array) -> Array:
    """P^T w (nn, n) for w (nv, n), P (nv, nn) by columns (csc)."""
    out = np.zeros((ptr.shape[0] - 1, w.shape[1]))
    for a in range(ptr.shape[0] - 1):
        for e in range(ptr[a], ptr[a + 1]):
            for j in range(w.shape[1]):
                out[a, j] += val[e] * w[row[e], j]
    return out


@njit
def _residual_derivative(
    dq: Array,
    dv: Array,
    dirs: tuple[NDArray[np.int64], NDArray[np.int64], Array],
    ptr: NDArray[np.int64],
    row: NDArray[np.int64],
    val: Array,
    kd: Array,
) -> Array:
    """d(M a + h)/dx (nn, 2 n) in modal coordinates at fixed a from the segment joints' RNEA
    derivatives (dq, dv, (nv, nv)): [P^T dq D, P^T dv D] + [K T, D T] (eq. 1, M1), with D each
    state coordinate's direction in the segment joints (csc, (nv, n)) and P (csc ptr, row, val)."""
    hq = _project_columns(_times(dq, dirs), ptr, row, val)
    hv = _project_columns(_times(dv, dirs), ptr, row, val)
    n = hq.shape[1]
    out = np.empty((hq.shape[0], 2 * n))
    for i in range(hq.shape[0]):
        for c in range(n):
            out[i, c] = hq[i, c] + kd[i, c]
            out[i, n + c] = hv[i, c] + kd[i, n + c]
    return out


@njit
def structured_jacobian(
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
    dirs_nom: tuple[NDArray[np.int64], NDArray[np.int64], Array],
    dirs_plant: tuple[NDArray[np.int64], NDArray[np.int64], Array],
    dirs_sensor: tuple[NDArray[np.int64], NDArray[np.int64], Array],
    cf: Array,
    ci: NDArray[np.int64],
    buf: Array,
    jac: Array,
) -> int:
    """df/dx (2 n, 2 n) of the closed loop at the state of its last evaluation, into ``jac``, in
    closed form from the engine's derivatives (:data:`micromacro.simulation.engine.DERIVATIVES`,
    in segment joints) and what that evaluation left in the buffer (M, Mtilde, the law's q'', the
    torques as applied, the plant's Cholesky factor): eq. (1), (2), (8)-(14), (17) differentiated.

    Each state direction e_c moves, through its direction in the segment joints (``dirs_nom`` =
    P_nom T, ``dirs_plant`` = P_plant, ``dirs_sensor`` = the measured model's; csc (nv, n)):
    the nominal residual M q'' + h and the end-effector's classical acceleration at the law's q''
    held (Pinocchio's RNEA derivatives there; K q + D q' move with x); the measured delta and
    delta' (2), hence w (14); the rigid macro model's torque U through the macro law's
    acceleration (d acc / d theta = -Kp, d acc / d theta' = -Kd). :func:`~micromacro.control.law.
    constraint_law_derivative` gives dC; a torque clamped at its limit does not move; then
    M_plant dq'' = B dtau - d(M_plant q'' + h_plant), the plant's RNEA derivatives taken at its
    own q''. Exact up to rounding: no differences, no engine pass per direction.

    Returns OK, or MTILDE_SINGULAR or PLANT_NOT_PD when the evaluation's factorisations cannot
    be reused (a state the integration cannot be at)."""
    n2 = x.shape[0]
    n, nr, p = n2 // 2, ci[S.N_RIGID], ci[S.N_AX]
    m_act = ci[S.N_ACT]
    nu = m_act - p
    kp_macro, kd_macro = floats1(cf, ci, S.MACRO_KP), floats1(cf, ci, S.MACRO_KD)
    ax, macro = ints1(ci, S.AX), ints1(ci, S.MACRO)
    # the nominal residual (1) and the end-effector's classical acceleration (8) at the law's q''
    dr = _residual_derivative(
        dhn_dq, dhn_dv, dirs_nom, ints1(ci, S.PTR_NOMP), ints1(ci, S.ROW_NOMP), floats1(cf, ci, S.VAL_NOMP),
        floats2(cf, ci, S.KD_NOM),
    )  # fmt: skip
    aq, av = _times(da_dq, dirs_nom), _times(da_dv, dirs_nom)  # (3, n)
    sq, vq = _times(dps_dq, dirs_sensor), _times(dvs_dq, dirs_sensor)  # d v / d q' = d p / d q
    kp, kv = cf[S.KP], cf[S.KV]
    dae = np.empty((p, n2))
    dw = np.empty((p, n2))
    for r in range(p):
        a = ax[r]
        for c in range(n):
            dae[r, c] = aq[a, c]
            dae[r, n + c] = av[a, c]
            dw[r, c] = -kv * vq[a, c] - kp * sq[a, c]  # w = -kv delta' - kp delta (14), delta (2)
            dw[r, n + c] = -kv * sq[a, c]
    du = np.zeros((nu, n2))  # U = S_U rnea_rigid(theta, theta', acc(theta, theta'))
    for k in range(min(nr, n)):
        for i in range(nu):
            j = macro[i]
            mjk = m_r[j, k] if j <= k else m_r[k, j]  # M's upper triangle
            du[i, k] = dtr_dq[j, k] - kp_macro[k] * mjk
            du[i, n + k] = dtr_dv[j, k] - kd_macro[k] * mjk
    part = _partition(cf, ci)
    dc = np.empty((p, n2))
    if not law.constraint_law_derivative(
        floats2(buf, ci, S.M_NOM), floats2(buf, ci, S.MTILDE), dr, dae, dw, du, part, dc
    ):
        return MTILDE_SINGULAR
    # tau = [U; C] as applied: a torque at its limit stays there (saturate)
    tau, limit = floats1(buf, ci, S.TAU), floats1(cf, ci, S.TAU_LIMIT)
    u_idx, c_idx = ints1(ci, S.U_IDX), ints1(ci, S.C_IDX)
    dtau = np.zeros((m_act, n2))
    for i in range(nu):
        if abs(tau[u_idx[i]]) < limit[u_idx[i]]:
            dtau[u_idx[i]] = du[i]
    for r in range(p):
        if abs(tau[c_idx[r]]) < limit[c_idx[r]]:
            dtau[c_idx[r]] = dc[r]
    return plant_jacobian(x, dhp_dq, dhp_dv, dirs_plant, dtau, cf, ci, buf, jac)


@njit
def plant_jacobian(
    x: Array,
    dhp_dq: Array,
    dhp_dv: Array,
    dirs_plant: tuple[NDArray[np.int64], NDArray[np.int64], Array],
    dtau: Array,
    cf: Array,
    ci: NDArray[np.int64],
    buf: Array,
    jac: Array,
) -> int:
    """df/dx (2 n, 2 n) of eq. (1) into ``jac``, at the state whose solve left the plant's
    Cholesky factor in M_PL (:func:`closed_loop` or :func:`plant_rhs`): M_plant dq'' = B dtau -
    d(M_plant q'' + h_plant), the plant's RNEA derivatives (``dhp_dq``, ``dhp_dv``, segment joints)
    taken at its own q'' and carried along ``dirs_plant`` (P_plant, csc), K q + D q' moving with
    x, and ``dtau`` (m, 2 n) the torques' derivatives (zeros: torques held). Returns OK or
    PLANT_NOT_PD."""
    n2 = x.shape[0]
    n = n2 // 2
    dp = _residual_derivative(
        dhp_dq, dhp_dv, dirs_plant, ints1(ci, S.PTR_PLANT), ints1(ci, S.ROW_PLANT), floats1(cf, ci, S.VAL_PLANT),
        floats2(cf, ci, S.KD_PLANT),
    )  # fmt: skip
    b = floats2(cf, ci, S.B_MAT)
    chol = floats2(buf, ci, S.M_PL)
    col = np.empty(n)
    for c in range(n2):
        for i in range(n):
            s = -dp[i, c]
            for j in range(dtau.shape[0]):
                s += b[i, j] * dtau[j, c]
            col[i] = s
        if not cholesky_factored_solve(chol, col):
            return PLANT_NOT_PD
        for i in range(n):
            jac[i, c] = 1.0 if c == n + i else 0.0  # d q' / d x
            jac[n + i, c] = col[i]
    return OK
