"""The constant projection q_full = P q of the modal coordinates onto the expanded model's
segment joints, and the two products every evaluation of eq. (1) needs:

    M(q) = P^T M_full(P q) P,   h(q, q') = P^T h_full(P q, P q') + K q + D q'        (1)

P is sparse (a rigid joint's column has one entry, a mode's one per segment joint of its link),
so it is kept by columns (:func:`csc`) and the products are compiled loops over its non-zeros.
The robot's numpy API (:meth:`micromacro.model.robot.FlexibleRobot.mass_matrix`) and the
compiled closed loop (:mod:`micromacro.simulation.kernels`) both call these.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..jit import njit

Array = NDArray[np.float64]
Csc = tuple[NDArray[np.int64], NDArray[np.int64], Array]


def csc(p: Array) -> tuple[NDArray[np.int64], NDArray[np.int64], Array]:
    """The projection q_full = P q (shape (nv, n)) by columns: (column pointers (n + 1,), rows, values).
    A rigid joint's column has one entry; a mode's column has one per segment joint of its link."""
    ptr, rows, vals = [0], [], []
    for column in p.T:
        nz = np.flatnonzero(column)
        rows += nz.tolist()
        vals += column[nz].tolist()
        ptr.append(len(rows))
    return np.array(ptr, np.int64), np.array(rows, np.int64), np.array(vals, np.float64)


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


@njit
def project_vector(hf: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array) -> None:
    """out = P^T hf."""
    for a in range(out.shape[0]):
        s = 0.0
        for e in range(ptr[a], ptr[a + 1]):
            s += val[e] * hf[row[e]]
        out[a] = s


@njit
def lift(x: Array, ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array) -> None:
    """out = P x (nv,): modal coordinates x (n,) [rad, m] (or their rates) on the segment joints."""
    out[:] = 0.0
    for b in range(ptr.shape[0] - 1):
        for e in range(ptr[b], ptr[b + 1]):
            out[row[e]] += val[e] * x[b]


@njit
def project_rows(
    jac: Array, rows: NDArray[np.int64], ptr: NDArray[np.int64], row: NDArray[np.int64], val: Array, out: Array
) -> None:
    """out = J[rows] P (len(rows), n): rows of a segment-joint Jacobian J (., nv) in modal
    coordinates (eq. 8's A = dg/dq from the end-effector Jacobian's constrained rows)."""
    out[:, :] = 0.0
    for b in range(ptr.shape[0] - 1):
        for e in range(ptr[b], ptr[b + 1]):
            j, w = row[e], val[e]
            for r in range(rows.shape[0]):
                out[r, b] += jac[rows[r], j] * w


def project_matrix(mf: Array, p: Csc) -> Array:
    """P^T mf P (n, n) for a symmetric mf (nv, nv) [eq. (1)'s mass matrix]; ``p`` from :func:`csc`."""
    ptr, row, val = p
    n = ptr.shape[0] - 1
    out = np.empty((n, n))
    project(mf, ptr, row, val, out, np.empty((n, mf.shape[0])))
    return out


def project_vector_of(hf: Array, p: Csc) -> Array:
    """P^T hf (n,) for hf (nv,); ``p`` from :func:`csc`."""
    ptr, row, val = p
    out = np.empty(ptr.shape[0] - 1)
    project_vector(np.ascontiguousarray(hf, dtype=np.float64), ptr, row, val, out)
    return out
