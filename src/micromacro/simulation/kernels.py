"""Compiled kernels of the closed loop's right-hand side (numba, cached on disk).

One evaluation of x' = f(t, x) is Pinocchio's passes (called from Python by
:class:`micromacro.simulation.ClosedLoop`) and the algebra around them. At the paper robot's size
(6 coordinates, 22 segment joints) that algebra is some fifty small array operations; in numpy
each costs a fixed ~0.5 us of interpreter overhead, together about twice Pinocchio's own time.
Here it is two compiled calls: :func:`prepare` before the passes and :func:`closed_loop` after.

The equations are the same as in :mod:`micromacro.control.controller` (eqs. 5-17, written there
in numpy as the readable reference) and :mod:`micromacro.model.robot` (eq. 1); the tests check the two
against each other. Shapes: n coordinates, nv segment joints of a model, m actuators, p
constrained axes, k = n - p, nr rigid joints.

Constants travel in two flat arrays (one dispatch argument each instead of a dozen): ``cf``
(float64) and ``ci`` (int64), laid out by :class:`Layout`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..control.macro import macro_acceleration
from ..control.paths import PATH_PYTHON, path_rows
from ..jit import njit
from ..model.projection import project, project_vector

Array = NDArray[np.float64]


# status codes of prepare() and closed_loop(): errors, then (from REACH on) the reach tests,
# which leave a complete, finite right-hand side behind
OK = 0
DIVERGED = 1  # non-finite state or a rate beyond the divergence limit
BAD_SHAPE = 2  # x is not of length 2 n
MTILDE_SINGULAR = 3  # eq. (10)'s Mtilde has a zero pivot
PLANT_NOT_PD = 4  # the plant's mass matrix is not positive definite
NON_FINITE = 5  # a non-finite right-hand side from a finite state (a non-finite G, t or path)
REACH = 10
OUT_OF_REACH = 10  # the path point is beyond reach_ratio of the micro arm's reach
NEAR_SINGULAR = 11  # 1 / sigma_max(M') below the singularity threshold (exact, p <= 2)
CHECK_MOBILITY = 12  # p > 2 and the Frobenius bound is inconclusive: decide in Python

# Layout of the constants. ci (int64) starts with these header entries, then holds one slot per
# array below: the array's offset in cf (float arrays) or in ci (index arrays).
(
    N_COORD,  # n: coordinates (rigid joints, then modal amplitudes)
    N_ACT,  # m: actuators
    N_AX,  # p: constrained axes
    N_RIGID,  # nr: rigid joints
    NV_PLANT,  # segment joints of the plant's and the nominal model's Pinocchio models
    NV_NOM,
    NNZ_PLANT,  # non-zeros of their projections P
    NNZ_NOM,
    SIMPLE,  # 1 when B12 = B21 = 0 (then Mbar = M1, hbar = h1: a shortcut, not a different law)
    N_KNOTS,  # knots of the rigid reference's spline
    PATH_KIND,  # micromacro.control.paths.PATH_PYTHON, PATH_ARC or PATH_LINE
) = range(11)
_SLOTS = (
    "PTR_PLANT",  # ci: the plant's P by columns (n + 1,); these three slots stay consecutive
    "ROW_PLANT",  # ci: its rows (nnz,)
    "VAL_PLANT",  # cf: its values (nnz,)
    "PTR_NOM",  # the same for the nominal model
    "ROW_NOM",
    "VAL_NOM",
    "KD_PLANT",  # cf: [K D] (n, 2 n) of the plant
    "KD_NOM",
    "B_MAT",  # cf: B (n, m)
    "B12_B22INV",  # cf: B12 B22^-1 (k, p)      (6)
    "BBAR",  # cf: Bbar (k, m - p)              (6)
    "B21",  # cf: B21 (p, m - p)
    "B22INV",  # cf: B22^-1 (p, p)
    "G_TERM",  # cf: the gravity term G (p,)     (17)
    "KNOTS",  # cf: the reference's knots (n_knots,)
    "PIECES",  # cf: q_r'' + Kp q_r + Kd q_r' per knot interval, coefficients of dt^3..1 (n_knots - 1, nr, 4)
    "REST_FF",  # cf: that feedforward at rest before and after the grid (2, nr)
    "MACRO_KP",  # cf: the macro law's Kp (nr,), zero on the micro joints
    "MACRO_KD",  # cf: its Kd (nr,)
    "AX",  # ci: constrained axes (p,)
    "R1",  # ci: rows 1 (k,)
    "R2",  # ci: rows 2 (p,)
    "U_IDX",  # ci: the U actuators (m - p,)
    "C_IDX",  # ci: the C actuators (p,)
    "MACRO",  # ci: the macro joints in the rigid model (m - p,)
    "PATH",  # cf: the path's parameters: arc (w, r, theta_f, phi0, centre (3,)), line (w, start (3,), end (3,))
)
(
    PTR_PLANT,
    ROW_PLANT,
    VAL_PLANT,
    PTR_NOM,
    ROW_NOM,
    VAL_NOM,
    KD_PLANT,
    KD_NOM,
    B_MAT,
    B12_B22INV,
    BBAR,
    B21,
    B22INV,
    G_TERM,
    KNOTS,
    PIECES,
    REST_FF,
    MACRO_KP,
    MACRO_KD,
    AX,
    R1,
    R2,
    U_IDX,
    C_IDX,
    MACRO,
    PATH,
) = range(PATH_KIND + 1, PATH_KIND + 1 + len(_SLOTS))
HEADER = PATH + 1
# cf starts with these scalars
KP, KV, REACH2, MOBILITY_MIN, DIVERGENCE = range(5)
SCALARS = 5


def work_views(work: Array, nv_plant: int, nv_nom: int, nr: int) -> dict[str, Array]:
    """Named views of :func:`prepare`'s output buffer (length :func:`work_size`)."""
    sizes = {"q_plant": nv_plant, "v_plant": nv_plant, "q_nom": nv_nom, "v_nom": nv_nom}
    sizes |= {"theta": nr, "dtheta": nr, "acc": nr, "path": 9}
    return _views(work, sizes, {"path": (3, 3)})


def work_size(nv_plant: int, nv_nom: int, nr: int) -> int:
    return 2 * nv_plant + 2 * nv_nom + 3 * nr + 9


def aux_views(aux: Array, nu: int, p: int) -> dict[str, Array]:
    """Named views of :func:`closed_loop`'s diagnostic output (length :func:`aux_size`)."""
    return _views(aux, {"U": nu, "C": p, "M_prime": p * p, "delta": p, "ddelta": p}, {"M_prime": (p, p)})


def aux_size(nu: int, p: int) -> int:
    return nu + 3 * p + p * p


def _views(buf: Array, sizes: dict[str, int], shapes: dict[str, tuple[int, int]]) -> dict[str, Array]:
    out, o = {}, 0
    for name, size in sizes.items():
        view = buf[o : o + size]
        out[name] = view.reshape(shapes[name]) if name in shapes else view
        o += size
    if o != buf.size:
        raise ValueError(f"buffer of {buf.size} for a layout of {o}")
    return out


class Layout:
    """Builds (cf, ci): appends each constant array to the flat float64 or int64 buffer and
    records its offset in its ci slot."""

    def __init__(self) -> None:
        self.ci = [0] * HEADER
        self.cf: list[float] = [0.0] * SCALARS
        self.ci_tail: list[int] = []

    def float_array(self, slot: int, a: object) -> None:
        self.ci[slot] = len(self.cf)
        self.cf += np.asarray(a, dtype=np.float64).ravel().tolist()

    def int_array(self, slot: int, a: object) -> None:
        self.ci[slot] = HEADER + len(self.ci_tail)
        self.ci_tail += [int(v) for v in np.asarray(a).ravel()]

    def pack(self) -> tuple[Array, NDArray[np.int64]]:
        return np.array(self.cf, np.float64), np.array(self.ci + self.ci_tail, np.int64)


# ----------------------------------------------------------------------------- linear algebra
@njit
def lu_solve(a: Array, b: Array) -> bool:
    """Solve a X = b in place (a: (n, n) overwritten by its LU factors, b: (n, r) by X) by
    Gaussian elimination with partial pivoting. False when a pivot is zero (a singular)."""
    n = a.shape[0]
    r = b.shape[1]
    for kk in range(n):
        piv = kk
        big = abs(a[kk, kk])
        for i in range(kk + 1, n):
            if abs(a[i, kk]) > big:
                big, piv = abs(a[i, kk]), i
        if big == 0.0 or not math.isfinite(big):
            return False
        if piv != kk:
            for j in range(n):
                a[kk, j], a[piv, j] = a[piv, j], a[kk, j]
            for j in range(r):
                b[kk, j], b[piv, j] = b[piv, j], b[kk, j]
        inv = 1.0 / a[kk, kk]
        for i in range(kk + 1, n):
            f = a[i, kk] * inv
            if f != 0.0:
                for j in range(kk + 1, n):
                    a[i, j] -= f * a[kk, j]
                for j in range(r):
                    b[i, j] -= f * b[kk, j]
    for kk in range(n - 1, -1, -1):
        for j in range(r):
            s = b[kk, j]
            for i in range(kk + 1, n):
                s -= a[kk, i] * b[i, j]
            b[kk, j] = s / a[kk, kk]
    return True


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
    for i in range(n):  # L y = b
        s = b[i]
        for kk in range(i):
            s -= a[i, kk] * b[kk]
        b[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = b[i]
        for kk in range(i + 1, n):
            s -= a[kk, i] * b[kk]
        b[i] = s / a[i, i]
    return True


# ----------------------------------------------------------------------------- the closed loop
@njit
def prepare(x: Array, t: float, cf: Array, ci: NDArray[np.int64], work: Array) -> int:
    """Before Pinocchio's passes: the segment-joint states of both models and the macro law's
    joint-space acceleration (see :class:`micromacro.control.macro.MacroComputedTorque`), in
    ``work`` (:func:`work_views`):

        q_plant, v_plant = P_plant q, P_plant q';  q_nom, v_nom = P_nom q, P_nom q'
        theta, dtheta    = the rigid joints' angles and rates
        acc              = q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')   (the macro law's macro_acceleration)
        path             = rows p_d, p_d', p_d'' of :class:`~micromacro.control.paths.ArcPath` (eq. 20) or
                           :class:`~micromacro.control.paths.LinePath`: their own path_rows

    Returns OK, BAD_SHAPE or DIVERGED (x not finite, or a rate beyond the divergence limit;
    nothing written)."""
    n, nr = ci[N_COORD], ci[N_RIGID]
    if x.shape[0] != 2 * n:
        return BAD_SHAPE
    lim = cf[DIVERGENCE]
    for i in range(2 * n):
        xi = x[i]
        if not math.isfinite(xi) or (i >= n and abs(xi) > lim):
            return DIVERGED
    w = 0
    for s_ptr, nv in ((PTR_PLANT, ci[NV_PLANT]), (PTR_NOM, ci[NV_NOM])):
        o_ptr, o_row, o_val = ci[s_ptr], ci[s_ptr + 1], ci[s_ptr + 2]
        for i in range(2 * nv):
            work[w + i] = 0.0
        for b in range(n):  # q_full = P q, q_full' = P q' (P by columns)
            for e in range(ci[o_ptr + b], ci[o_ptr + b + 1]):
                row, val = ci[o_row + e], cf[o_val + e]
                work[w + row] += val * x[b]
                work[w + nv + row] += val * x[n + b]
        w += 2 * nv
    th, acc = w, w + 2 * nr
    for i in range(nr):
        work[th + i] = x[i]
        work[th + nr + i] = x[n + i]
    n_knots, o_knots, o_pieces, o_rest = ci[N_KNOTS], ci[KNOTS], ci[PIECES], ci[REST_FF]
    macro_acceleration(  # q_r'' + Kp (q_r - theta) + Kd (q_r' - theta'), the macro law's
        t,
        work[th : th + nr],
        work[th + nr : th + 2 * nr],
        cf[o_knots : o_knots + n_knots],
        cf[o_pieces : o_pieces + (n_knots - 1) * nr * 4].reshape(n_knots - 1, nr, 4),
        cf[o_rest : o_rest + 2 * nr].reshape(2, nr),
        cf[ci[MACRO_KP] : ci[MACRO_KP] + nr],
        cf[ci[MACRO_KD] : ci[MACRO_KD] + nr],
        work[acc : acc + nr],
    )
    kind = ci[PATH_KIND]
    if kind != PATH_PYTHON:
        path_rows(t, kind, cf[ci[PATH] :], work[acc + nr : acc + nr + 9].reshape(3, 3))
    return OK


@njit
def _modal(
    x: Array,
    mf: Array,
    hf: Array,
    cf: Array,
    ci: NDArray[np.int64],
    nv: int,
    nnz: int,
    s_ptr: int,
    s_kd: int,
    m: Array,
    h: Array,
    tmp: Array,
) -> None:
    """(M, h) of eq. (1) in modal coordinates into m, h: M = P^T M_full P, h = P^T h_full + K q + D q'."""
    n = ci[N_COORD]
    o_ptr = ci[s_ptr]
    ptr = ci[o_ptr : o_ptr + n + 1]
    row = ci[ci[s_ptr + 1] : ci[s_ptr + 1] + nnz]
    val = cf[ci[s_ptr + 2] : ci[s_ptr + 2] + nnz]
    project(mf, ptr, row, val, m, tmp[: n * nv].reshape(n, nv))
    project_vector(hf, ptr, row, val, h)
    o_kd = ci[s_kd]
    for a in range(n):
        s = 0.0
        for j in range(2 * n):
            s += cf[o_kd + a * 2 * n + j] * x[j]
        h[a] += s


def workspace_size(n: int, m: int, p: int, nv_max: int) -> int:
    """Length of closed_loop()'s float64 workspace. It starts with the nominal model's modal M
    (n, n), then Mtilde (n, n) as built (before its factorisation), for diagnostics."""
    return 4 * n * n + 2 * n + n * (p + 1) + p + m + nv_max * n


def mtilde_view(ws: Array, n: int) -> Array:
    """Mtilde (10) as the last :func:`closed_loop` call built it, a view of its workspace."""
    return ws[n * n : 2 * n * n].reshape(n, n)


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
    path: Array,
    cf: Array,
    ci: NDArray[np.int64],
    out: Array,
    aux: Array,
    ws: Array,
) -> int:
    """After Pinocchio's passes: eqs. (1), (5)-(17) and the reach test; returns a status code.

    Args:
        x: state [q; q'] (2 n,).
        m_nom, h_nom: the nominal model's CRBA (nv, nv) and RNEA at q'' = 0 (nv,), segment joints.
        jac_nom: its end-effector Jacobian (6, nv), world-aligned; bias_nom: Jdot q' (3,) [m/s^2].
        tip_nom: its macro tip position (3,) [m].
        m_plant, h_plant: the plant's CRBA and RNEA, segment joints.
        p_sensor, v_sensor: the measured end-effector position [m] and velocity [m/s] (3,).
        tau_rigid: RNEA of the rigid macro model at (theta, theta', acc) (nr,) [N m].
        path: rows p_d, p_d', p_d'' (3, 3) at t [m, m/s, m/s^2].
        out: x' = [q'; q''] (2 n,), written.
        aux: [U (m - p) | C (p) | M' (p, p) | delta (p) | delta' (p)], written.
        ws: workspace, :func:`workspace_size` long.
    """
    n, m, p = ci[N_COORD], ci[N_ACT], ci[N_AX]
    k, nu = n - p, m - p
    simple = ci[SIMPLE] == 1
    ax, r1, r2 = ci[ci[AX] : ci[AX] + p], ci[ci[R1] : ci[R1] + k], ci[ci[R2] : ci[R2] + p]
    u_idx, c_idx, macro = ci[ci[U_IDX] : ci[U_IDX] + nu], ci[ci[C_IDX] : ci[C_IDX] + p], ci[ci[MACRO] : ci[MACRO] + nu]
    o_u, o_c, o_mp, o_d, o_dd = 0, nu, nu + p, nu + p + p * p, nu + 2 * p + p * p

    nn = n * n
    mn, mtilde = ws[:nn].reshape(n, n), ws[nn : 2 * nn].reshape(n, n)
    mp, mt = ws[2 * nn : 3 * nn].reshape(n, n), ws[3 * nn : 4 * nn].reshape(n, n)
    o = 4 * nn
    hn, hp, rhs = ws[o : o + n], ws[o + n : o + 2 * n], ws[o + 2 * n : o + 2 * n + n * (p + 1)].reshape(n, p + 1)
    o += 2 * n + n * (p + 1)
    rest, tau, tmp = ws[o : o + p], ws[o + p : o + p + m], ws[o + p + m :]
    _modal(x, m_nom, h_nom, cf, ci, ci[NV_NOM], ci[NNZ_NOM], PTR_NOM, KD_NOM, mn, hn, tmp)  # (1), nominal
    _modal(x, m_plant, h_plant, cf, ci, ci[NV_PLANT], ci[NNZ_PLANT], PTR_PLANT, KD_PLANT, mp, hp, tmp)  # plant
    for r in range(p):  # the measured error delta = p_ee - p_d and its rate, constrained axes
        aux[o_d + r] = p_sensor[ax[r]] - path[0, ax[r]]
        aux[o_dd + r] = v_sensor[ax[r]] - path[1, ax[r]]
    for i in range(nu):  # the macro law: U = S_U RNEA_rigid(theta, theta', acc)
        aux[o_u + i] = tau_rigid[macro[i]]
    u = aux[o_u : o_u + nu]

    # Mtilde = [Mbar; A] (10), Mbar = M1 - B12 B22^-1 M2 (6); right-hand sides [D, Btilde U - htilde]
    rhs[:, :] = 0.0
    o_b12, o_bbar = ci[B12_B22INV], ci[BBAR]
    for i in range(k):
        for j in range(n):
            mt[i, j] = mn[r1[i], j]
        rhs[i, p] = -hn[r1[i]]  # -hbar, hbar = h1 - B12 B22^-1 h2 (6)
        if not simple:
            for r in range(p):
                b = cf[o_b12 + i * p + r]
                for j in range(n):
                    mt[i, j] -= b * mn[r2[r], j]
                rhs[i, p] += b * hn[r2[r]]
        for jj in range(nu):  # + Bbar U
            rhs[i, p] += cf[o_bbar + i * nu + jj] * u[jj]
    for r in range(p):
        for j in range(n):
            mt[k + r, j] = 0.0
        rhs[k + r, r] = 1.0  # D = [0; I]
        w = -cf[KV] * aux[o_dd + r] - cf[KP] * aux[o_d + r]  # the designed error dynamics (14)
        # the lower rows: A q'' = Edot - Adot q' + w, the constraint's second derivative (8) with (14)
        rhs[k + r, p] = path[2, ax[r]] - bias_nom[ax[r]] + w  # D w - htilde's lower block Adot q' - Edot
    o_ptr, o_row, o_val = ci[PTR_NOM], ci[ROW_NOM], ci[VAL_NOM]
    for b in range(n):  # A = the constrained rows of J P
        for e in range(ci[o_ptr + b], ci[o_ptr + b + 1]):
            j, wv = ci[o_row + e], cf[o_val + e]
            for r in range(p):
                mt[k + r, b] += jac_nom[ax[r], j] * wv

    # (12), (13) at once: Mtilde^-1 [D, D w + Btilde U - htilde] = [Mtilde^-1 D, ...], then M2 times it
    mtilde[:, :] = mt
    if not lu_solve(mt, rhs):
        return MTILDE_SINGULAR
    o_b21, o_b22i, o_g = ci[B21], ci[B22INV], ci[G_TERM]
    for r in range(p):
        for c in range(p + 1):
            s = 0.0
            for j in range(n):
                s += mn[r2[r], j] * rhs[j, c]
            if c < p:
                aux[o_mp + r * p + c] = s  # M' = M2 Mtilde^-1 D (12)
            else:  # M' w + h' - G = M2 Mtilde^-1 (D w + Btilde U - htilde) + h2 - B21 U - G (12), (17)
                rest[r] = s + hn[r2[r]] - cf[o_g + r]
                if not simple:
                    for jj in range(nu):
                        rest[r] -= cf[o_b21 + r * nu + jj] * u[jj]
    for r in range(p):  # C = B22^-1 (M' w + h' - G) (13)
        s = 0.0
        for c in range(p):
            s += cf[o_b22i + r * p + c] * rest[c]
        aux[o_c + r] = s

    # (1): M_plant q'' = B tau - h_plant, tau = [U; C] in actuator order
    for i in range(nu):
        tau[u_idx[i]] = u[i]
    for r in range(p):
        tau[c_idx[r]] = aux[o_c + r]
    o_b = ci[B_MAT]
    for i in range(n):
        s = -hp[i]
        for j in range(m):
            s += cf[o_b + i * m + j] * tau[j]
        out[n + i] = s
        out[i] = x[n + i]
    if not cholesky_solve(mp, out[n:]):
        return PLANT_NOT_PD
    for i in range(2 * n):
        if not math.isfinite(out[i]):
            return NON_FINITE

    # reach: |p_d - macro tip| on the constrained axes, and the micro arm's mobility 1 / sigma_max(M')
    d2 = 0.0
    for r in range(p):
        d = path[0, ax[r]] - tip_nom[ax[r]]
        d2 += d * d
    if d2 > cf[REACH2]:
        return OUT_OF_REACH
    fro2 = 0.0
    for i in range(p * p):
        fro2 += aux[o_mp + i] ** 2
    mob2 = cf[MOBILITY_MIN] ** 2
    if p == 2:  # sigma_max^2 of a 2 x 2 matrix in closed form
        det = aux[o_mp] * aux[o_mp + 3] - aux[o_mp + 1] * aux[o_mp + 2]
        smax2 = 0.5 * (fro2 + math.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0)))
    elif p == 1:
        smax2 = fro2
    else:  # sigma_max <= |M'|_F: conclusive only when the bound passes
        return CHECK_MOBILITY if fro2 * mob2 > 1.0 else OK
    return NEAR_SINGULAR if smax2 * mob2 > 1.0 else OK
