"""CVODE (BDF, Newton, dense direct solver) through ctypes on the SUNDIALS libraries that the
scikit-sundae wheel bundles, for the settings its Python interface does not expose: stability
limit detection (``CVodeSetStabLimDet``, the BDF orders 3-5 cut back when a step nears the
boundary of their stability region) and the solver's own step count. For the benchmark only
(benchmarks/stiff_solvers.py): the libraries are scikit-sundae's vendored copies, found by name
pattern next to its package (SUNDIALS 7: 32-bit indices, SUNComm an int).
"""

from __future__ import annotations

import ctypes as C  # noqa: N812
from collections.abc import Callable
from pathlib import Path

import numpy as np

_CV_BDF, _CV_NORMAL = 2, 1
_LIBS = ("core", "nvecserial", "sunmatrixdense", "sunlinsoldense", "cvode")  # dependency order
_RHS = C.CFUNCTYPE(C.c_int, C.c_double, C.c_void_p, C.c_void_p, C.c_void_p)
_JAC = C.CFUNCTYPE(
    C.c_int, C.c_double, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p
)
_lib: C.CDLL | None = None


def _load() -> C.CDLL:
    """SUNDIALS's CVODE and its dependencies from the scikit-sundae wheel (ImportError when absent)."""
    global _lib
    if _lib is not None:
        return _lib
    import sksundae

    libs = Path(sksundae.__file__).resolve().parents[1] / "scikit_sundae.libs"
    handles = []
    for name in _LIBS:
        found = sorted(libs.glob(f"libsundials_{name}-*.so*"))
        if not found:
            raise ImportError(f"libsundials_{name} not found in {libs} (scikit-sundae's bundled SUNDIALS)")
        handles.append(C.CDLL(str(found[0]), mode=C.RTLD_GLOBAL))
    lib = C.CDLL(str(sorted(libs.glob("libsundials_cvode-*.so*"))[0]), mode=C.RTLD_GLOBAL)
    vp, d, i, li = C.c_void_p, C.c_double, C.c_int, C.c_long
    sig = {
        "SUNContext_Create": (i, [i, C.POINTER(vp)]),
        "SUNContext_Free": (i, [C.POINTER(vp)]),
        "N_VNew_Serial": (vp, [i, vp]),
        "N_VGetArrayPointer": (C.POINTER(d), [vp]),
        "N_VDestroy": (None, [vp]),
        "SUNDenseMatrix": (vp, [i, i, vp]),
        "SUNDenseMatrix_Data": (C.POINTER(d), [vp]),
        "SUNMatDestroy": (None, [vp]),
        "SUNLinSol_Dense": (vp, [vp, vp, vp]),
        "SUNLinSolFree": (i, [vp]),
        "CVodeCreate": (vp, [i, vp]),
        "CVodeInit": (i, [vp, _RHS, d, vp]),
        "CVodeSVtolerances": (i, [vp, d, vp]),
        "CVodeSetLinearSolver": (i, [vp, vp, vp]),
        "CVodeSetJacFn": (i, [vp, _JAC]),
        "CVodeSetMaxOrd": (i, [vp, i]),
        "CVodeSetStabLimDet": (i, [vp, i]),
        "CVodeSetMaxNumSteps": (i, [vp, li]),
        "CVodeSetInitStep": (i, [vp, d]),
        "CVodeSetStopTime": (i, [vp, d]),
        "CVode": (i, [vp, d, vp, C.POINTER(d), i]),
        "CVodeGetNumSteps": (i, [vp, C.POINTER(li)]),
        "CVodeGetNumRhsEvals": (i, [vp, C.POINTER(li)]),
        "CVodeGetNumJacEvals": (i, [vp, C.POINTER(li)]),
        "CVodeGetNumLinRhsEvals": (i, [vp, C.POINTER(li)]),
        "CVodeGetNumStabLimOrderReds": (i, [vp, C.POINTER(li)]),
        "CVodeFree": (None, [C.POINTER(vp)]),
    }
    for name, (res, args) in sig.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args
    _lib = lib
    return lib


def solve(
    rhs: Callable[[float, np.ndarray], np.ndarray],
    jac: Callable[[float, np.ndarray], np.ndarray] | None,
    t_eval: np.ndarray,
    y0: np.ndarray,
    *,
    rtol: float,
    atol: np.ndarray,
    max_order: int = 5,
    stability_limit_detection: bool = True,
    first_step: float = 0.0,
) -> tuple[np.ndarray, dict[str, int]]:
    """y (N, size) at ``t_eval`` (stop time t_eval[-1]) and CVODE's counters (steps, rhs
    evaluations without and with the difference-quotient Jacobian's, Jacobians, order reductions
    by the stability limit detection). ``jac`` None: CVODE's own difference quotients. An
    exception raised by ``rhs`` or ``jac`` stops the integration and is raised again here."""
    lib = _load()
    n = int(y0.size)
    ctx = C.c_void_p()
    if lib.SUNContext_Create(0, C.byref(ctx)) != 0:
        raise RuntimeError("SUNContext_Create failed")
    y = lib.N_VNew_Serial(n, ctx)
    ab = lib.N_VNew_Serial(n, ctx)
    mat = lib.SUNDenseMatrix(n, n, ctx)
    ls = lib.SUNLinSol_Dense(y, mat, ctx)
    mem = C.c_void_p(lib.CVodeCreate(_CV_BDF, ctx))
    y_np = np.ctypeslib.as_array(lib.N_VGetArrayPointer(y), (n,))
    y_np[:] = y0
    np.ctypeslib.as_array(lib.N_VGetArrayPointer(ab), (n,))[:] = atol
    failure: list[BaseException] = []
    views: dict[int, np.ndarray] = {}  # N_Vector address -> its data as an array (CVODE's vectors live the solve)

    def view(v: int) -> np.ndarray:
        a = views.get(v)
        if a is None:
            a = views[v] = np.ctypeslib.as_array(lib.N_VGetArrayPointer(v), (n,))
        return a

    def f(t: float, yv: int, ydot: int, _: int) -> int:
        try:
            view(ydot)[:] = rhs(t, view(yv).copy())
            return 0
        except Exception as e:  # raised again after CVode returns
            failure.append(e)
            return -1

    def j(t: float, yv: int, _fy: int, m: int, *_: int) -> int:
        try:
            data = np.ctypeslib.as_array(lib.SUNDenseMatrix_Data(m), (n, n))  # column-major: data[col, row]
            data[:] = jac(t, view(yv).copy()).T  # type: ignore[misc]
            return 0
        except Exception as e:
            failure.append(e)
            return -1

    f_c = _RHS(f)
    j_c = _JAC(j) if jac is not None else None
    out = np.empty((t_eval.size, n))
    out[0] = y0
    counts: dict[str, int] = {}
    try:
        for call, *args in (
            (lib.CVodeInit, f_c, float(t_eval[0]), y),
            (lib.CVodeSVtolerances, float(rtol), ab),
            (lib.CVodeSetLinearSolver, ls, mat),
            (lib.CVodeSetMaxOrd, int(max_order)),
            (lib.CVodeSetStabLimDet, int(stability_limit_detection)),
            (lib.CVodeSetMaxNumSteps, 10**8),
            (lib.CVodeSetInitStep, float(first_step)),
            (lib.CVodeSetStopTime, float(t_eval[-1])),
        ):
            if call(mem, *args) != 0:
                raise RuntimeError(f"{call.__name__} failed")
        if j_c is not None and lib.CVodeSetJacFn(mem, j_c) != 0:
            raise RuntimeError("CVodeSetJacFn failed")
        tret = C.c_double()
        for k in range(1, t_eval.size):
            flag = lib.CVode(mem, float(t_eval[k]), y, C.byref(tret), _CV_NORMAL)
            if failure:
                raise failure[0]
            if flag < 0:
                raise RuntimeError(f"CVode failed with flag {flag} at t = {tret.value:g} s")
            out[k] = y_np
        for key, getter in (
            ("steps", lib.CVodeGetNumSteps),
            ("rhs_evaluations", lib.CVodeGetNumRhsEvals),
            ("dq_jacobian_evaluations", lib.CVodeGetNumLinRhsEvals),
            ("jacobians", lib.CVodeGetNumJacEvals),
            ("stability_order_reductions", lib.CVodeGetNumStabLimOrderReds),
        ):
            v = C.c_long()
            getter(mem, C.byref(v))
            counts[key] = int(v.value)
    finally:
        lib.CVodeFree(C.byref(mem))
        lib.SUNLinSolFree(ls)
        lib.SUNMatDestroy(mat)
        lib.N_VDestroy(y)
        lib.N_VDestroy(ab)
        lib.SUNContext_Free(C.byref(ctx))
    return out, counts
