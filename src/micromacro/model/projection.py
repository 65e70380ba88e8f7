"""The constant projection q_full = P q of the modal coordinates onto the expanded model's
segment joints, and the two products every evaluation of eq. (1) needs:

    M(q) = P^T M_full(P q) P,   h(q, q') = P^T h_full(P q, P q') + K q + D q'        (1)

P is sparse (a rigid joint's column has one entry, a mode's one per segment joint of its link),
so it is kept by columns (:func:`csc`) and the products are compiled loops over its non-zeros.
The robot's numpy API (:meth:`micromacro.model.robot.FlexibleRobot.mass_matrix`), the plant
(:mod:`micromacro.simulation.plant`) and the compiled closed loop (:mod:`micromacro.simulation.kernels`)
all call these: eq. (1)'s terms in modal coordinates (:func:`modal_terms`, its h with K q + D q'
:func:`modal_vector`), their derivatives (:func:`residual_derivative`) and J P
(:func:`project_rows`) are written here once, for the plant and for the controller's model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..jit import njit

Array = NDArray[np.float64]


class Csc(NamedTuple):
    """A constant matrix (nv, n) by columns, as :func:`csc` builds it (read-only arrays).

    Attributes:
        ptr: column pointers, shape (n + 1,): column b's entries are ``ptr[b]:ptr[b + 1]``.
        row: their rows (ascending within a column), shape (nnz,).
        val: their values, shape (nnz,).
    """

    ptr: NDArray[np.int64]
    row: NDArray[np.int64]
    val: Array


def csc(p: Array) -> Csc:
    """The projection q_full = P q (shape (nv, n)) by columns: (column pointers (n + 1,), rows, values).
    A rigid joint's column has one entry; a mode's column has one per segment joint of its link."""
    ptr, rows, vals = [0], [], []
    for column in p.T:
        nz = np.flatnonzero(column)
        rows += nz.tolist()
        vals += column[nz].tolist()
        ptr.append(len(rows))
    out = Csc(np.array(ptr, np.int64), np.array(rows, np.int64), np.array(vals, np.float64))
    for a in out:
        a.setflags(write=False)
    return out


@njit
def project(mf: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array, tmp: Array) -> None:
    """out = P^T mf P (n x n) for symmetric mf (nv x nv), P by columns (csc); tmp: (n, nv) workspace."""
    n, nv = tmp.shape
    tmp[:, :] = 0.0
    for b in range(n):  # tmp = P^T mf: row b = sum over column b of P[j, b] mf[j, :]
        for e in range(ptr[b], ptr[b + 1]):
            j, w = row[e], val[e]
            for i in range(nv):
                tmp[b, i] += w * mf[j, i]
    for a in range(n):  # out = tmp P, symmetric: the upper triangle, mirrored
        for b in range(a, n):
            s = 0.0
            for e in range(ptr[b], ptr[b + 1]):
                s += tmp[a, row[e]] * val[e]
            out[a, b] = s
            out[b, a] = s


@njit(inline=True)
def project_vector(hf: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array) -> None:
    """out = P^T hf."""
    for a in range(out.shape[0]):
        s = 0.0
        for e in range(ptr[a], ptr[a + 1]):
            s += val[e] * hf[row[e]]
        out[a] = s


@njit(inline=True)
def lift(x: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array) -> None:
    """out = P x (nv,): modal coordinates x (n,) [rad, m] (or their rates) on the segment joints."""
    out[:] = 0.0
    for b in range(ptr.shape[0] - 1):
        for e in range(ptr[b], ptr[b + 1]):
            out[row[e]] += val[e] * x[b]


@njit(inline=True)
def project_rows(
    jac: Array, rows: NDArray[np.int64], ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array
) -> None:
    """out = J[rows] P (len(rows), n): rows of a segment-joint matrix J (., nv) times P (nv, n) by
    columns, J P of eq. 8's A = dg/dq (the end-effector Jacobian's constrained rows in modal
    coordinates) and of every derivative carried along a direction matrix (:func:`times_columns`)."""
    out[:, :] = 0.0
    for b in range(ptr.shape[0] - 1):
        for e in range(ptr[b], ptr[b + 1]):
            j, w = row[e], val[e]
            for r in range(rows.shape[0]):
                out[r, b] += jac[rows[r], j] * w


@njit
def modal_vector(p: Csc, kd: Array, x: Array, hf: Array, h: Array) -> None:
    """h = P^T h_full + [K D] x of eq. (1) in modal coordinates into ``h`` (n,), from the
    engine's rnea(P q, P q', 0) ``hf`` (nv,) [N m, N] and the state ``x`` = [q; q'] (2 n,) the
    stiffness and damping act on (``kd`` = [K D] (n, 2 n); for a model reached through the map T
    of :mod:`micromacro.model.measurement`, [K T, D T] and x the plant's state, eq. M1)."""
    project_vector(hf, p.ptr, p.row, p.val, h)
    for a in range(h.shape[0]):
        s = 0.0
        for j in range(kd.shape[1]):
            s += kd[a, j] * x[j]  # K q + D q' = [K D] [q; q'] (1)
        h[a] += s


@njit(inline=True)
def modal_terms(p: Csc, kd: Array, x: Array, mf: Array, hf: Array, m: Array, h: Array, tmp: Array) -> None:
    """(M, h) of eq. (1) in modal coordinates into ``m`` (n, n) and ``h`` (n,): M = P^T M_full P
    from the engine's M_full (nv, nv), h of :func:`modal_vector`. ``p``: P (nv, n) by columns;
    ``tmp``: (n, nv) workspace."""
    project(mf, p.ptr, p.row, p.val, m, tmp)
    modal_vector(p, kd, x, hf, h)


@njit
def times_columns(a: Array, d: Csc) -> Array:
    """a @ D (rows of a, n) for a (rows, nv) and D (nv, n) by columns (:func:`project_rows` of
    every row)."""
    out = np.empty((a.shape[0], d.ptr.shape[0] - 1))
    project_rows(a, np.arange(a.shape[0]), d.ptr, d.row, d.val, out)
    return out


@njit
def project_columns(w: Array, p: Csc) -> Array:
    """P^T w (n, k) for w (nv, k), P (nv, n) by columns."""
    ptr, row, val = p
    out = np.zeros((ptr.shape[0] - 1, w.shape[1]))
    for a in range(ptr.shape[0] - 1):
        for e in range(ptr[a], ptr[a + 1]):
            for j in range(w.shape[1]):
                out[a, j] += val[e] * w[row[e], j]
    return out


@njit
def residual_derivative(dq: Array, dv: Array, dirs: Csc, p: Csc, kd: Array) -> Array:
    """d(M a + h)/dx (n, 2 m) of eq. (1) in modal coordinates at a fixed acceleration a, from the
    segment joints' RNEA derivatives there (``dq``, ``dv`` (nv, nv)): [P^T dq D, P^T dv D] +
    [K D], with D (nv, m) each state coordinate's direction in the segment joints by columns
    (P itself for the plant; P T for a model reached through T, eq. M1, whose ``kd`` is then
    [K T, D T]) and P (nv, n) by columns."""
    hq = project_columns(times_columns(dq, dirs), p)
    hv = project_columns(times_columns(dv, dirs), p)
    n = hq.shape[1]
    out = np.empty((hq.shape[0], 2 * n))
    for i in range(hq.shape[0]):
        for c in range(n):
            out[i, c] = hq[i, c] + kd[i, c]
            out[i, n + c] = hv[i, c] + kd[i, n + c]
    return out


def project_matrix(mf: Array, p: Csc) -> Array:
    """P^T mf P (n, n) for a symmetric mf (nv, nv) [eq. (1)'s mass matrix]; ``p`` from :func:`csc`."""
    ptr, row, val = p
    n = ptr.shape[0] - 1
    out = np.empty((n, n))
    project(mf, ptr, row, val, out, np.empty((n, mf.shape[0])))
    return out


def modal_vector_of(hf: Array, p: Csc, kd: Array, x: Array) -> Array:
    """h = P^T hf + [K D] x (n,) of eq. (1) (:func:`modal_vector`) for hf (nv,), ``p`` from
    :func:`csc`, ``kd`` = [K D] (n, 2 n) and x = [q; q'] (2 n,)."""
    out = np.empty(p.ptr.shape[0] - 1)
    modal_vector(p, kd, np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(hf, dtype=np.float64), out)
    return out


def project_vector_of(hf: Array, p: Csc) -> Array:
    """P^T hf (n,) for hf (nv,); ``p`` from :func:`csc`."""
    ptr, row, val = p
    out = np.empty(ptr.shape[0] - 1)
    project_vector(np.ascontiguousarray(hf, dtype=np.float64), ptr, row, val, out)
    return out
