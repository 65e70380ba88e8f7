"""The constraint law, eqs. (2), (6)-(17), written once as small compiled functions.

With the actuators split as tau = [U; C] (the last p actuators, any choice of them, are C) and the
coordinates split so that B22 (p x p) is the block of B coupling C to the coordinates it drives
(rows 2), eq. (4):

    M = [M1; M2],  h = [h1; h2],  B = [[B11, B12], [B21, B22]]
    Mbar = M1 - B12 B22^-1 M2,  hbar = h1 - B12 B22^-1 h2,  Bbar = B11 - B12 B22^-1 B21   (6)
    Mtilde = [Mbar; A],  htilde = [hbar; Adot q' - Edot],  Btilde = [Bbar; 0],  D = [0; I]  (10)
    M' = M2 Mtilde^-1 D,  h' = M2 Mtilde^-1 (Btilde U - htilde) + h2 - B21 U               (12)
    w = -kv delta' - kp delta - ki z,  z' = delta                                          (14), (14i)
    C = B22^-1 [ M' w - G + h' ]                                                          (13, 17)

M' w + h' = M2 Mtilde^-1 (D w + Btilde U - htilde) + h2 - B21 U is eq. (7) with the accelerations
for which delta'' = w: one factorisation of Mtilde gives M' and M' w + h' together.

A = dg/dq is the end-effector Jacobian's constrained rows, Adot q' its bias acceleration and
Edot = p_d''. With an exact model delta'' + kv delta' + kp delta = 0 (14). With integral action
(ki > 0, z [m s] the integral of delta, part of the closed loop's state) the designed dynamics are
delta'' + kv delta' + kp delta + ki z = 0, z' = delta (14i, docs/method.md "Integral action"); with
ki = 0 the term is not evaluated and (14) is computed exactly as before.

The law's constants are one frozen :class:`LawModel` (the gains, G, the constrained axes, the
partition, the torque limits and the reach thresholds), built by the controller that owns them
(:class:`micromacro.control.controller.ConstraintController`); :class:`LawWork` is its workspace.
:meth:`micromacro.control.controller.ConstraintController.torques` (numpy arrays from Python) and
the closed loop's kernel (:func:`micromacro.simulation.kernels.closed_loop`) both call
:func:`constraint_law` with it, and the kernel's Jacobian :func:`constraint_law_derivative`; the
reach test of the micro arm is :func:`reach_status` for both. A new term of the law is a field
of :class:`LawModel` and the lines of the law and its derivative that use it. Shapes: n
coordinates, m actuators, p constrained axes, k = n - p. The numpy transcription of the same
equations lives in the tests only (``tests/oracle.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..jit import njit
from ..linalg import solve

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# status codes of reach_status(): the path point is in reach and the micro arm mobile, or not
OK = 0
OUT_OF_REACH = 10  # the path point is beyond reach_ratio of the micro arm's reach
NEAR_SINGULAR = 11  # 1 / sigma_max(M') below the singularity threshold (exact for p <= 2)
CHECK_MOBILITY = 12  # p > 2 and the Frobenius bound is inconclusive: decide with mobility()


class Partition(NamedTuple):
    """The constant blocks of the partition (4), (6) that the law reads.

    Attributes:
        r1: rows 1 (the coordinates the C actuators do not drive), shape (k,).
        r2: rows 2, shape (p,).
        b12_b22inv: B12 B22^-1, shape (k, p).
        bbar: Bbar = B11 - B12 B22^-1 B21 (6), shape (k, m - p).
        b21: B21, shape (p, m - p).
        b22inv: B22^-1, shape (p, p).
        simple: B12 = B21 = 0 (then Mbar = M1, hbar = h1: a shortcut, not a different law).
    """

    r1: IntArray
    r2: IntArray
    b12_b22inv: Array
    bbar: Array
    b21: Array
    b22inv: Array
    simple: bool


class LawWork(NamedTuple):
    """Workspace of :func:`constraint_law` (all written by it).

    Attributes:
        mtilde: Mtilde (10) as assembled, shape (n, n).
        lu: its LU factors, shape (n, n).
        piv: their row interchanges (:func:`micromacro.linalg.lu_factor`), shape (n,).
        rhs: [D | Btilde U - htilde + D w] (10), then Mtilde^-1 of it, shape (n, p + 1).
        w: the designed error acceleration (14) [m/s^2], shape (p,).
        mw_h: M' w + h' (12), shape (p,) [N m].
    """

    mtilde: Array
    lu: Array
    piv: Array
    rhs: Array
    w: Array
    mw_h: Array


class LawModel(NamedTuple):
    """The constraint law's constants (built by
    :class:`~micromacro.control.controller.ConstraintController`, read-only arrays).

    Attributes:
        kp: kp of the error dynamics (14) [1/s^2].
        kv: kv of (14) [1/s].
        ki: ki of the integral action (14i) [1/s^3]; 0: none.
        g: the gravity-compensation term G (17) [N m], shape (p,).
        ax: the constrained world axes, shape (p,).
        partition: the constant blocks of (4), (6).
        tau_limit: the actuators' torque limits [N m] (m,): tau clamped to +-them (+inf: none).
        u_idx: the U actuators (columns of B), shape (m - p,).
        c_idx: the C actuators, shape (p,).
        reach_limit: reach_ratio times the micro arm's reach [m] (:func:`reach_status`).
        mobility_min: singularity_ratio times the mobility at the start [m/s^2 per N m].
        estimate: the nominal h gets an estimated gravity mismatch added (adaptive compensation).
    """

    kp: float
    kv: float
    ki: float
    g: Array
    ax: IntArray
    partition: Partition
    tau_limit: Array
    u_idx: IntArray
    c_idx: IntArray
    reach_limit: float
    mobility_min: float
    estimate: bool


def law_work(n: int, p: int) -> LawWork:
    """A fresh :class:`LawWork` for n coordinates and p constrained axes."""
    return LawWork(np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros((n, p + 1)), np.zeros(p), np.zeros(p))


# ----------------------------------------------------------------------------- the law
@njit(inline=True)
def path_error(p_ee: Array, v_ee: Array, rows: Array, ax: IntArray, delta: Array, ddelta: Array) -> None:
    """The constraint g = p_ee - p_d = delta (2) and its rate on the constrained axes ``ax`` (p,).

    Args:
        p_ee, v_ee: the measured end-effector position [m] and velocity [m/s], shape (3,).
        rows: p_d, p_d', p_d'' [m, m/s, m/s^2], shape (3, 3).
        delta, ddelta: written, [m] and [m/s], shape (p,).
    """
    for r in range(ax.shape[0]):
        delta[r] = p_ee[ax[r]] - rows[0, ax[r]]
        ddelta[r] = v_ee[ax[r]] - rows[1, ax[r]]


@njit(inline=True)
def error_dynamics(delta: Array, ddelta: Array, kp: float, kv: float, ki: float, z: Array, w: Array) -> None:
    """w = -kv delta' - kp delta - ki z [m/s^2] (14), (14i), shape (p,): the error acceleration the
    law imposes (delta [m], delta' [m/s], z [m s] the integral of delta, kp [1/s^2], kv [1/s],
    ki [1/s^3]; ki = 0: no integral action, z is not read)."""
    for r in range(w.shape[0]):
        w[r] = -kv * ddelta[r] - kp * delta[r]  # (14)
        if ki != 0.0:
            w[r] -= ki * z[r]  # (14i): integral action on the path error


def triple_pole_gains(time_constant: float) -> tuple[float, float, float]:
    """(kp [1/s^2], kv [1/s], ki [1/s^3]) that place the three poles of (14i),
    s^3 + kv s^2 + kp s + ki = (s + 1/tau)^3, at -1/tau: kv = 3/tau, kp = 3/tau^2, ki = 1/tau^3
    (tau = ``time_constant`` [s], > 0)."""
    a = 1.0 / time_constant
    return 3.0 * a * a, 3.0 * a, a * a * a


def integral_rate(delta: Array, c: Array, c_limit: Array, out: Array) -> None:
    """z' = delta [m] (14i) into ``out`` (p,), frozen (z' = 0) while a constraint actuator is at
    its limit: conditional integration (anti-windup). ``c``: C as applied [N m] (p,), after
    :func:`saturate` (which writes the limit exactly); ``c_limit``: those actuators' limits [N m]
    (p,), +inf unlimited."""
    if bool(np.any(np.abs(c) >= c_limit)):
        out[:] = 0.0
    else:
        out[:] = delta


@njit(inline=True)
def reduce_rows(part: Partition, x: Array, out: Array) -> None:
    """xbar = x1 - B12 B22^-1 x2 (6) into ``out`` (k, r): rows 1 of ``x`` (n, r) with the C
    actuators' share of rows 2 removed (x = M gives Mbar, x = h as a column hbar, x = Y the
    adaptive regressor's Ybar of (A2)). ``out`` may be a view of another array's rows."""
    r1, r2, b12 = part.r1, part.r2, part.b12_b22inv
    p = r2.shape[0]
    for i in range(out.shape[0]):
        for c in range(out.shape[1]):
            s = x[r1[i], c]  # x1
            if not part.simple:
                for r in range(p):
                    s -= b12[i, r] * x[r2[r], c]  # - B12 B22^-1 x2 (6)
            out[i, c] = s


@njit(inline=True)
def partition_system(
    m: Array,
    h: Array,
    a: Array,
    adq: Array,
    edot: Array,
    u: Array,
    w: Array,
    part: Partition,
    mtilde: Array,
    rhs: Array,
) -> None:
    """Mtilde and the right-hand sides [D | Btilde U - htilde + D w] of eqs. (6), (10).

    The last column is the right-hand side of Mtilde q'' for the accelerations that give the
    path error the designed dynamics delta'' = w (14): A q'' = Edot - Adot q' + w (8).

    Args:
        m: M(q) (n, n) [kg m^2, kg m, kg]; h: h(q, q') (n,) [N m, N] (eq. 1, nominal model).
        a: A = dg/dq (p, n) [m/rad, -]; adq: Adot q' (p,) [m/s^2]; edot: Edot = p_d'' (p,) [m/s^2].
        u: the macro torques U (m - p,) [N m]; w: (14) [m/s^2] (p,).
        mtilde: written, (n, n): [Mbar; A], Mbar = M1 - B12 B22^-1 M2.
        rhs: written, (n, p + 1): D = [0; I] in the first p columns, Btilde U - htilde + D w in the
            last, htilde = [hbar; Adot q' - Edot], hbar = h1 - B12 B22^-1 h2, Btilde U = [Bbar U; 0].
    """
    n, p, nu = m.shape[0], a.shape[0], u.shape[0]
    k = n - p
    rhs[:, :] = 0.0
    reduce_rows(part, m, mtilde[:k])  # Mbar = M1 - B12 B22^-1 M2 (6)
    reduce_rows(part, h[:, np.newaxis], rhs[:k, p : p + 1])  # hbar = h1 - B12 B22^-1 h2 (6)
    for i in range(k):
        rhs[i, p] = -rhs[i, p]  # -hbar
        for jj in range(nu):
            rhs[i, p] += part.bbar[i, jj] * u[jj]  # Btilde U = [Bbar U; 0] (10)
    for r in range(p):
        for j in range(n):
            mtilde[k + r, j] = a[r, j]  # Mtilde = [Mbar; A] (10)
        rhs[k + r, r] = 1.0  # D = [0; I] (10)
        rhs[k + r, p] = edot[r] - adq[r] + w[r]  # -(Adot q' - Edot) (10) + D w, (8) with (14)


@njit(inline=True)
def effective_terms(
    lu: Array, piv: Array, rhs: Array, m: Array, h: Array, u: Array, part: Partition, m_prime: Array, mw_h: Array
) -> bool:
    """M' = M2 Mtilde^-1 D and M' w + h' = M2 Mtilde^-1 (D w + Btilde U - htilde) + h2 - B21 U (12),
    from one factorisation of Mtilde.

    Args:
        lu: Mtilde (n, n), overwritten by its LU factors; piv: their row interchanges (n,), written.
        rhs: [D | Btilde U - htilde + D w] (n, p + 1) from :func:`partition_system`, overwritten by
            Mtilde^-1 of it.
        m, h, u: as in :func:`partition_system`.
        m_prime: written, (p, p) [kg, the end-effector inertia the C actuators see].
        mw_h: written, M' w + h' (p,) [N m].

    Returns:
        False (nothing written) when Mtilde is singular: the micro arm cannot move the
        end-effector in some direction.
    """
    if not solve(lu, piv, rhs):
        return False
    n, p, nu = m.shape[0], m_prime.shape[0], u.shape[0]
    r2 = part.r2
    for r in range(p):
        for c in range(p + 1):
            s = 0.0
            for j in range(n):
                s += m[r2[r], j] * rhs[j, c]  # M2 Mtilde^-1 [D | D w + Btilde U - htilde]
            if c < p:
                m_prime[r, c] = s  # M' = M2 Mtilde^-1 D (12)
            else:
                s += h[r2[r]]
                if not part.simple:
                    for jj in range(nu):
                        s -= part.b21[r, jj] * u[jj]
                mw_h[r] = s  # M' w + h', h' = M2 Mtilde^-1 (Btilde U - htilde) + h2 - B21 U (12)
    return True


@njit(inline=True)
def constraint_torques(mw_h: Array, g: Array, b22inv: Array, c: Array) -> None:
    """C = B22^-1 [M' w - G + h'] [N m] (13) with the gravity compensation G (17), shape (p,):
    ``mw_h`` = M' w + h' (p,) [N m] of :func:`effective_terms`, G (p,) [N m], B22^-1 (p, p); C
    written."""
    p = c.shape[0]
    for r in range(p):
        s = 0.0
        for q in range(p):
            s += b22inv[r, q] * (mw_h[q] - g[q])
        c[r] = s  # C = B22^-1 [M' w - G + h'] (13), (17)


@njit(inline=True)
def saturate(tau: Array, limit: Array) -> None:
    """Clamp the actuator torques tau = [U; C] (m,) [N m] in place to [-limit, limit] (m,) [N m],
    the actuators' effort limits (+inf: none). Applied after the law, before eq. (1): the
    torques the plant receives. A value within its limit is left bit for bit; NaN stays NaN."""
    for j in range(tau.shape[0]):
        lim = limit[j]
        if tau[j] > lim:
            tau[j] = lim
        elif tau[j] < -lim:
            tau[j] = -lim


@njit
def constraint_law(
    model: LawModel,
    m: Array,
    h: Array,
    a: Array,
    adq: Array,
    edot: Array,
    u: Array,
    delta: Array,
    ddelta: Array,
    z: Array,
    work: LawWork,
    m_prime: Array,
    c: Array,
) -> bool:
    """The constraint torques C (13), (17) and M' (12) from the nominal model's terms at (q, q').

    (14), (14i) :func:`error_dynamics`, (6), (10) :func:`partition_system`, (12)
    :func:`effective_terms`, (13), (17) :func:`constraint_torques`, with the gains, G and the
    partition of ``model``. Arguments as there: delta [m], ddelta [m/s] (p,) the measured path
    error (2), z [m s] (p,) the integral state (read only when ``model.ki`` is not 0); ``work``
    is written (Mtilde as assembled in ``work.mtilde``), ``m_prime`` (p, p) and ``c`` (p,) [N m].

    Returns:
        False (C and M' not written) when Mtilde is singular.
    """
    part = model.partition
    error_dynamics(delta, ddelta, model.kp, model.kv, model.ki, z, work.w)  # (14), (14i)
    partition_system(m, h, a, adq, edot, u, work.w, part, work.mtilde, work.rhs)  # (6), (10)
    lu, mtilde = work.lu, work.mtilde
    for i in range(lu.shape[0]):  # an element loop: a slice assignment compiles numba's shape-error message (~4 s)
        for j in range(lu.shape[1]):
            lu[i, j] = mtilde[i, j]
    if not effective_terms(work.lu, work.piv, work.rhs, m, h, u, part, m_prime, work.mw_h):  # (12)
        return False
    constraint_torques(work.mw_h, model.g, part.b22inv, c)  # (13), (17)
    return True


@njit(inline=True)
def applied_torques(model: LawModel, u: Array, c: Array, tau: Array) -> None:
    """tau = [U; C] (m,) [N m] in actuator order, clamped to the torque limits (:func:`saturate`):
    the torques the plant receives; ``u`` (m - p,) and ``c`` (p,) are overwritten by their values
    as applied."""
    u_idx, c_idx = model.u_idx, model.c_idx
    for i in range(u_idx.shape[0]):
        tau[u_idx[i]] = u[i]
    for r in range(c_idx.shape[0]):
        tau[c_idx[r]] = c[r]
    saturate(tau, model.tau_limit)  # the actuators' effort limits: the torques applied
    for i in range(u_idx.shape[0]):
        u[i] = tau[u_idx[i]]
    for r in range(c_idx.shape[0]):
        c[r] = tau[c_idx[r]]


@njit(inline=True)
def applied_torque_derivative(model: LawModel, tau: Array, du: Array, dc: Array, dtau: Array) -> None:
    """d tau / d x (m, r) into ``dtau`` of :func:`applied_torques` from dU (m - p, r) and dC (p, r):
    a torque at its limit (``tau`` as applied) does not move."""
    u_idx, c_idx, limit = model.u_idx, model.c_idx, model.tau_limit
    dtau[:, :] = 0.0
    for i in range(u_idx.shape[0]):
        if abs(tau[u_idx[i]]) < limit[u_idx[i]]:
            for c in range(dtau.shape[1]):  # element by element: a row assignment compiles numba's shape-error message
                dtau[u_idx[i], c] = du[i, c]
    for r in range(c_idx.shape[0]):
        if abs(tau[c_idx[r]]) < limit[c_idx[r]]:
            for c in range(dtau.shape[1]):
                dtau[c_idx[r], c] = dc[r, c]


@njit(inline=True)
def path_derivatives(
    model: LawModel, acc_dq: Array, acc_dv: Array, pos_dq: Array, vel_dq: Array, dae: Array, dw: Array
) -> None:
    """The derivatives along x = [q; q'] (2 n) of the law's path inputs, on the constrained axes:
    d(A q'' + Adot q') (8) into ``dae`` (p, 2 n) from the end-effector's classical acceleration's
    (``acc_dq``, ``acc_dv`` (3, n)), and dw of (14) into ``dw`` (p, 2 n) from the measured point's
    position (``pos_dq`` (3, n): d delta / d q = d delta' / d q') and velocity (``vel_dq``, d delta' / d q)."""
    ax = model.ax
    kp, kv = model.kp, model.kv
    n = acc_dq.shape[1]
    for r in range(ax.shape[0]):
        a = ax[r]
        for c in range(n):
            dae[r, c] = acc_dq[a, c]
            dae[r, n + c] = acc_dv[a, c]
            dw[r, c] = -kv * vel_dq[a, c] - kp * pos_dq[a, c]  # w = -kv delta' - kp delta (14), delta (2)
            dw[r, n + c] = -kv * pos_dq[a, c]


@njit
def constraint_law_derivative(
    model: LawModel,
    m: Array,
    mtilde: Array,
    dr: Array,
    dae: Array,
    dw: Array,
    du: Array,
    dc: Array,
) -> bool:
    """The derivative of C (13), (17) along r directions of the state, from its inputs' derivatives:
    :func:`constraint_law` differentiated, for the closed loop's Jacobian.

    The law's q'' (the last column of ``work.rhs`` after :func:`constraint_law`) solves the
    nominal dynamics' first rows Mbar q'' + hbar = Bbar U (6) and the path's A q'' + Adot q' =
    Edot + w (8), (14), and C = B22^-1 [M2 q'' + h2 - B21 U - G] (12), (13), (17). Held at that
    q'', the residual r = M q'' + h and the end-effector's classical acceleration A q'' + Adot q'
    move with the state; their derivatives (Pinocchio's RNEA and point derivatives evaluated at
    that q'') give, with one factorisation of Mtilde (10) for all r directions,
    Mtilde dq'' = [Bbar dU - (dr1 - B12 B22^-1 dr2); dw - dae] and
    dC = B22^-1 [dr2 + M2 dq'' - B21 dU]. G and Edot do not move with the state.

    Args:
        m: M (n, n) of the nominal model at the state, as the law read it.
        mtilde: Mtilde (10) there, as the law assembled it (n, n; not written).
        dr: d(M q'' + h) (n, r) at the law's q'' held [N m per unit of each direction].
        dae: d(A q'' + Adot q') (p, r) at the law's q'' held [m/s^2 per unit].
        dw: dw (p, r) of (14) [m/s^2 per unit]; du: dU (m - p, r) [N m per unit].
        model: the law's constants (its partition (4), (6)).
        dc: written, dC (p, r) [N m per unit].

    Returns:
        False (dc not written) when Mtilde is singular.
    """
    part = model.partition
    n, p, r, nu = m.shape[0], dae.shape[0], dr.shape[1], du.shape[0]
    k = n - p
    r2 = part.r2
    dq = np.empty((n, r))
    reduce_rows(part, dr, dq[:k])  # dr1 - B12 B22^-1 dr2 (6)
    for i in range(k):
        for c in range(r):
            s = -dq[i, c]  # -(dr1 - B12 B22^-1 dr2)
            for jj in range(nu):
                s += part.bbar[i, jj] * du[jj, c]  # Bbar dU (6), (10)
            dq[i, c] = s
    for q in range(p):
        for c in range(r):
            dq[k + q, c] = dw[q, c] - dae[q, c]  # (8), (14)
    if not solve(mtilde.copy(), np.empty(n), dq):  # dq'' (10)
        return False
    d2 = np.empty(p)
    for c in range(r):
        for q in range(p):
            s = dr[r2[q], c]
            for j in range(n):
                s += m[r2[q], j] * dq[j, c]  # dr2 + M2 dq'' (12)
            if not part.simple:
                for jj in range(nu):
                    s -= part.b21[q, jj] * du[jj, c]  # - B21 dU (12)
            d2[q] = s
        for q in range(p):
            s = 0.0
            for j in range(p):
                s += part.b22inv[q, j] * d2[j]
            dc[q, c] = s  # dC = B22^-1 [...] (13), (17)
    return True


# ----------------------------------------------------------------------------- reach and mobility
@njit
def sigma_max_squared(m_prime: Array) -> tuple[float, bool]:
    """(sigma_max(M')^2, exact) [kg^2]: exact in closed form for p <= 2; for p > 2 the Frobenius
    norm |M'|_F^2, an upper bound (exact False)."""
    p = m_prime.shape[0]
    fro2 = 0.0
    for i in range(p):
        for j in range(p):
            fro2 += m_prime[i, j] * m_prime[i, j]
    if p == 2:  # the larger root of s^2 - |M'|_F^2 s + det^2 = 0
        det = m_prime[0, 0] * m_prime[1, 1] - m_prime[0, 1] * m_prime[1, 0]
        return 0.5 * (fro2 + math.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0))), True
    return fro2, p <= 1


def mobility(m_prime: Array) -> float:
    """sigma_min(M'^-1) = 1 / sigma_max(M') [m/s^2 per N m]: how strongly the C actuators move the
    end-effector (M' of eq. 12 is the end-effector inertia they see; zero at singularity).
    Closed form for p <= 2 (:func:`sigma_max_squared`, the reach test's), numpy's SVD otherwise.
    Python only: the kernels leave an inconclusive bound to Python (:data:`CHECK_MOBILITY`)."""
    smax2, exact = sigma_max_squared(np.ascontiguousarray(m_prime, dtype=np.float64))
    if not exact:
        smax2 = float(np.linalg.svd(m_prime, compute_uv=False)[0]) ** 2
    return 1.0 / max(math.sqrt(smax2), 1e-300)


@njit(inline=True)
def reach_distance(p_d: Array, tip: Array, ax: IntArray) -> float:
    """|p_d - macro tip| [m] on the constrained axes ``ax`` (p,): how far the micro arm must reach
    (p_d, tip: world positions [m], shape (3,))."""
    d2 = 0.0
    for r in range(ax.shape[0]):
        d = p_d[ax[r]] - tip[ax[r]]
        d2 += d * d
    return math.sqrt(d2)


@njit
def reach_distances(p_d: Array, tip: Array, ax: IntArray, out: Array) -> None:
    """:func:`reach_distance` of each row (N, 3) of ``p_d`` and ``tip`` [m] into ``out`` (N,) [m]."""
    for i in range(out.shape[0]):
        out[i] = reach_distance(p_d[i], tip[i], ax)


@njit(inline=True)
def reach_status(p_d: Array, tip: Array, ax: IntArray, reach_limit: float, m_prime: Array, mobility_min: float) -> int:
    """The micro arm's reach and mobility against their thresholds: a status code.

    :data:`OUT_OF_REACH` when |p_d - macro tip| on ``ax`` exceeds ``reach_limit`` [m]
    (reach_ratio times the micro arm's reach); else :data:`NEAR_SINGULAR` when
    1 / sigma_max(M') < ``mobility_min`` [m/s^2 per N m] (singularity_ratio times its value at the
    start), exactly for p <= 2; for p > 2 :data:`CHECK_MOBILITY` when the Frobenius bound cannot
    rule it out (decide with :func:`mobility`); else :data:`OK`.
    """
    if reach_distance(p_d, tip, ax) > reach_limit:
        return OUT_OF_REACH
    smax2, exact = sigma_max_squared(m_prime)
    if smax2 * mobility_min * mobility_min > 1.0:  # 1 / sigma_max < mobility_min (or may be, p > 2)
        return NEAR_SINGULAR if exact else CHECK_MOBILITY
    return OK
