"""The closed loop's constants and buffers, declared once in :data:`TABLE`.

The compiled kernels take their constants in two flat arrays (one dispatch argument each instead of
dozens): ``cf`` (float64) and ``ci`` (int64), and share one float64 buffer ``buf`` in three parts
(``work``: :func:`~micromacro.simulation.kernels.prepare`'s output, the engine's input; ``aux``:
the diagnostics of :func:`~micromacro.simulation.kernels.closed_loop`; ``ws``: its workspace).
Each row of :data:`TABLE` declares one entry: its name, its kind, its shape (in the symbols of the
header entries) and what it is. From the table come

- :data:`SLOT`: each entry's index, plain ints that numba freezes into the kernels (so the kernels
  are keyed on this file's source: :mod:`micromacro.jit`);
- :func:`pack`: the packer, which checks each value against its declared shape and records
  where it put it; :func:`unpack`: the inverse, for inspection;
- :func:`views` and :func:`buffer_size`: the buffer and its named views;
- :func:`floats1`, :func:`floats2`, :func:`floats3`, :func:`ints1`: the kernels' unpacking (views
  without bounds checks or reference counts, :func:`borrowed_view`: a reshaped slice costs ~25 ns,
  and a kernel takes some forty).

Kinds: ``int`` a header integer (``ci[slot]``), ``float`` a scalar (``cf[slot]``), ``ints`` /
``floats`` an array in ``ci`` / ``cf``, ``work`` / ``aux`` / ``ws`` a view of that part of ``buf``. An array
or view entry's slot holds a record ``ci[slot : slot + 4]`` = (offset, d0, d1, d2) (unused dims 1).
Shapes: n coordinates of the plant, nn of the nominal model (n unless their structures differ:
:mod:`micromacro.model.measurement`), m actuators, p constrained axes, nr rigid joints, nv_plant / nv_nom segment
joints of the engine's models; nnz_*, n_knots, n_path are set by the arrays that use them first.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array
from numpy.typing import NDArray

from ..jit import njit

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Entry(NamedTuple):
    """One row of :data:`TABLE`: ``name``, ``kind``, ``shape`` (dimension expressions in the
    header symbols), ``doc`` and, for a header integer, the ``symbol`` shapes call it by."""

    name: str
    kind: str
    shape: tuple[str, ...]
    doc: str
    symbol: str = ""


INT, FLOAT, INTS, FLOATS = "int", "float", "ints", "floats"
BUFFERS = ("work", "aux", "ws")

TABLE: tuple[Entry, ...] = (
    # header integers (ci)
    Entry("N_COORD", INT, (), "the plant's coordinates (rigid joints, then modal amplitudes)", "n"),
    Entry("N_NOM", INT, (), "the nominal model's coordinates (n unless the structures differ)", "nn"),
    Entry("N_ACT", INT, (), "actuators", "m"),
    Entry("N_AX", INT, (), "constrained axes", "p"),
    Entry("N_RIGID", INT, (), "rigid joints", "nr"),
    Entry("NV_PLANT", INT, (), "segment joints of the plant's engine model", "nv_plant"),
    Entry("NV_NOM", INT, (), "segment joints of the nominal model's engine model", "nv_nom"),
    Entry("SIMPLE", INT, (), "1 when B12 = B21 = 0 (Mbar = M1, hbar = h1: a shortcut, not a different law)"),
    Entry("PATH_KIND", INT, (), "micromacro.control.paths.PATH_PYTHON, PATH_ARC or PATH_LINE"),
    Entry("ESTIMATE", INT, (), "1 when the nominal h gets the estimated gravity mismatch H_HAT added (adaptive)"),
    # scalars (cf)
    Entry("KP", FLOAT, (), "kp of the error dynamics (14) [1/s^2]"),
    Entry("KV", FLOAT, (), "kv of (14) [1/s]"),
    Entry("KI", FLOAT, (), "ki of the integral action (14i) [1/s^3]; 0: none"),
    Entry("REACH_LIMIT", FLOAT, (), "reach_ratio times the micro arm's reach [m]"),
    Entry("MOBILITY_MIN", FLOAT, (), "singularity_ratio times the mobility at the start [m/s^2 per N m]"),
    Entry("DIVERGENCE", FLOAT, (), "a coordinate rate beyond it is a diverged integration [rad/s, m/s]"),
    # arrays
    Entry("PTR_PLANT", INTS, ("n + 1",), "the plant's projection q_full = P q by columns: column pointers"),
    Entry("ROW_PLANT", INTS, ("nnz_plant",), "its rows (segment joints, the engine's order)"),
    Entry("VAL_PLANT", FLOATS, ("nnz_plant",), "its values"),
    Entry("PTR_NOM", INTS, ("n + 1",), "the nominal segment joints per plant coordinate, P_nom T (M1), by columns"),
    Entry("ROW_NOM", INTS, ("nnz_nom",), "its rows"),
    Entry("VAL_NOM", FLOATS, ("nnz_nom",), "its values"),
    Entry("PTR_NOMP", INTS, ("nn + 1",), "the nominal model's own projection P_nom by columns (M = P^T M_full P)"),
    Entry("ROW_NOMP", INTS, ("nnz_nomp",), "its rows"),
    Entry("VAL_NOMP", FLOATS, ("nnz_nomp",), "its values"),
    Entry("KD_PLANT", FLOATS, ("n", "2 * n"), "[K D] of the plant: K q + D q' = [K D] [q; q'] (1)"),
    Entry("KD_NOM", FLOATS, ("nn", "2 * n"), "[K T, D T] of the nominal model: K q_nom + D q_nom' (1, M1)"),
    Entry("B_MAT", FLOATS, ("n", "m"), "the plant's actuation matrix B (1)"),
    Entry("B12_B22INV", FLOATS, ("nn - p", "p"), "B12 B22^-1 (6)"),
    Entry("BBAR", FLOATS, ("nn - p", "m - p"), "Bbar = B11 - B12 B22^-1 B21 (6)"),
    Entry("B21", FLOATS, ("p", "m - p"), "B21 (4)"),
    Entry("B22INV", FLOATS, ("p", "p"), "B22^-1 (13)"),
    Entry("G_TERM", FLOATS, ("p",), "the gravity-compensation term G (17) [N m]"),
    Entry("KNOTS", FLOATS, ("n_knots",), "the rigid reference's grid [s]"),
    Entry("PIECES", FLOATS, ("n_knots - 1", "nr", "4"), "q_r'' + Kp q_r + Kd q_r' per grid interval: dt^3..1"),
    Entry("REST_FF", FLOATS, ("2", "nr"), "that feed-forward at rest before and after the grid [rad/s^2]"),
    Entry("MACRO_KP", FLOATS, ("nr",), "the macro law's Kp per rigid joint, zero on the micro joints [1/s^2]"),
    Entry("MACRO_KD", FLOATS, ("nr",), "its Kd [1/s]"),
    Entry("AX", INTS, ("p",), "the constrained world axes"),
    Entry("R1", INTS, ("nn - p",), "rows 1 of the partition (4)"),
    Entry("R2", INTS, ("p",), "rows 2 (the coordinates the C actuators drive)"),
    Entry("U_IDX", INTS, ("m - p",), "the U actuators"),
    Entry("C_IDX", INTS, ("p",), "the C actuators"),
    Entry("MACRO", INTS, ("m - p",), "the macro joints in the rigid model (one U actuator each)"),
    Entry("PATH", FLOATS, ("n_path",), "the path's parameters for micromacro.control.paths.path_rows"),
    Entry("TAU_LIMIT", FLOATS, ("m",), "the actuators' torque limits, tau clamped to +-them (+inf: none) [N m]"),
    # prepare()'s output (work)
    Entry("Q_PLANT", "work", ("nv_plant",), "P_plant q: the plant's segment-joint angles [rad]"),
    Entry("V_PLANT", "work", ("nv_plant",), "P_plant q' [rad/s]"),
    Entry("Q_NOM", "work", ("nv_nom",), "P_nom q"),
    Entry("V_NOM", "work", ("nv_nom",), "P_nom q'"),
    Entry("THETA", "work", ("nr",), "the rigid joints' angles theta [rad]"),
    Entry("DTHETA", "work", ("nr",), "their rates [rad/s]"),
    Entry("ACC", "work", ("nr",), "the macro law's acceleration q_r'' + Kp (q_r - theta) + Kd (q_r' - theta')"),
    Entry("PATH_ROWS", "work", ("3", "3"), "p_d, p_d', p_d'' at t [m, m/s, m/s^2] (compiled paths)"),
    Entry("Z", "work", ("p",), "the integral state z [m s] of (14i), written by Python before closed_loop()"),
    Entry("H_HAT", "work", ("nn",), "the estimated gravity mismatch Y(q) (theta_hat - theta_nom) [N m, N] (adaptive)"),
    Entry("X_EVAL", "work", ("2 * n + 1",), "[q; q'; t] of the last prepare() (t NaN after the plant's passes alone)"),
    # closed_loop()'s diagnostics (aux)
    Entry("U", "aux", ("m - p",), "the macro torques U as applied (after the torque limits) [N m]"),
    Entry("C", "aux", ("p",), "the constraint torques C (13) as applied (after the torque limits) [N m]"),
    Entry("M_PRIME", "aux", ("p", "p"), "M' (12)"),
    Entry("DELTA", "aux", ("p",), "the measured path error delta (2) [m]"),
    Entry("DDELTA", "aux", ("p",), "its rate [m/s]"),
    Entry("F_EVAL", "aux", ("2 * n",), "x' = [q'; q''] of the last complete closed_loop()"),
    # closed_loop()'s workspace (ws)
    Entry("M_NOM", "ws", ("nn", "nn"), "the nominal model's M (1)"),
    Entry("MTILDE", "ws", ("nn", "nn"), "Mtilde (10) as assembled (for diagnostics)"),
    Entry("M_PL", "ws", ("n", "n"), "the plant's M, then its Cholesky factor"),
    Entry("LU", "ws", ("nn", "nn"), "Mtilde's LU factors"),
    Entry("H_NOM", "ws", ("nn",), "the nominal model's h (1)"),
    Entry("H_PL", "ws", ("n",), "the plant's h"),
    Entry("RHS", "ws", ("nn", "p + 1"), "[D | Btilde U - htilde] (10), then Mtilde^-1 of it"),
    Entry("A_ROWS", "ws", ("p", "nn"), "A = dg/dq (8)"),
    Entry("ADQ", "ws", ("p",), "Adot q' (8) [m/s^2]"),
    Entry("EDOT", "ws", ("p",), "Edot = p_d'' (8) [m/s^2]"),
    Entry("W", "ws", ("p",), "w = -kv delta' - kp delta (14) [m/s^2]"),
    Entry("MW_H", "ws", ("p",), "M' w + h' (12), (13) [N m]"),
    Entry("TAU", "ws", ("m",), "tau = [U; C] in actuator order, saturated at TAU_LIMIT [N m]"),
    Entry("TMP", "ws", ("max(n, nn) * max(nv_plant, nv_nom)",), "P^T M_full (n, nv), the projection's workspace"),
)

HEADER = sum(e.kind == INT for e in TABLE)
SCALARS = sum(e.kind == FLOAT for e in TABLE)
RECORD = 4  # an array's record in ci: offset, d0, d1, d2


def _slots() -> dict[str, int]:
    """Entry name -> slot: header integers and scalars by their order, then one record per array."""
    out, i_int, i_float, i_rec = {}, 0, 0, HEADER
    for e in TABLE:
        if e.kind == INT:
            out[e.name], i_int = i_int, i_int + 1
        elif e.kind == FLOAT:
            out[e.name], i_float = i_float, i_float + 1
        else:
            out[e.name], i_rec = i_rec, i_rec + RECORD
    return out


_SLOTS = _slots()
HEADER_END = HEADER + RECORD * (len(TABLE) - HEADER - SCALARS)  # where ci's int arrays begin
Slots = collections.namedtuple("Slots", list(_SLOTS))  # type: ignore[misc]
SLOT: Any = Slots(**_SLOTS)  # SLOT.N_COORD, SLOT.KP, SLOT.B_MAT, ...: plain ints
ENTRIES = {e.name: e for e in TABLE}
CONSTANTS = tuple(e.name for e in TABLE if e.kind not in BUFFERS)  # what pack() takes


def _dims(expr: str, dims: dict[str, int], value_dim: int | None, entry: Entry) -> int:
    """The size of dimension ``expr`` of ``entry``; a free symbol is set by ``value_dim``."""
    if expr.isidentifier() and expr not in dims:
        if value_dim is None:
            raise ValueError(f"{entry.name}: dimension {expr!r} is set by no earlier entry")
        dims[expr] = value_dim
    return int(eval(expr, {"__builtins__": {}, "max": max}, dims))  # a table's own expression


def pack(values: Mapping[str, object]) -> tuple[Array, IntArray]:
    """(cf, ci) from one value per :data:`CONSTANTS` name, each checked against its declared kind
    and shape; ci also records the buffers' views (see :func:`views`)."""
    missing = [k for k in CONSTANTS if k not in values]
    extra = [k for k in values if k not in CONSTANTS]
    if missing or extra:
        raise ValueError(f"loop constants: missing {missing}, unknown {extra}")
    ci = np.zeros(HEADER_END, np.int64)
    cf: list[float] = [0.0] * SCALARS
    tail: list[int] = []
    dims: dict[str, int] = {}
    size = 0  # of buf, its parts one after the other
    for e in TABLE:
        slot = _SLOTS[e.name]
        if e.kind == INT:
            ci[slot] = int(values[e.name])  # type: ignore[call-overload]
            if e.symbol:
                dims[e.symbol] = int(ci[slot])
            continue
        if e.kind == FLOAT:
            cf[slot] = float(values[e.name])  # type: ignore[arg-type]
            continue
        if e.kind in BUFFERS:
            shape = tuple(_dims(d, dims, None, e) for d in e.shape)
            offset, size = size, size + int(np.prod(shape))
        else:
            a = np.asarray(values[e.name], dtype=np.float64 if e.kind == FLOATS else np.int64)
            if a.ndim != len(e.shape):
                raise ValueError(f"{e.name} ({e.doc}) must have {len(e.shape)} dimensions {e.shape}, got {a.shape}")
            shape = tuple(_dims(d, dims, n, e) for d, n in zip(e.shape, a.shape, strict=True))
            if a.shape != shape:
                raise ValueError(f"{e.name} ({e.doc}) must have shape {e.shape} = {shape}, got {a.shape}")
            if e.kind == FLOATS:
                offset = len(cf)
                cf += a.ravel().tolist()
            else:
                offset = HEADER_END + len(tail)
                tail += a.ravel().tolist()
        ci[slot : slot + RECORD] = (offset, *shape, *(1,) * (RECORD - 1 - len(shape)))
    return np.array(cf, np.float64), np.concatenate([ci, np.array(tail, np.int64)])


def _record(ci: IntArray, name: str) -> tuple[int, tuple[int, ...]]:
    e, slot = ENTRIES[name], _SLOTS[name]
    return int(ci[slot]), tuple(int(d) for d in ci[slot + 1 : slot + 1 + len(e.shape)])


def unpack(cf: Array, ci: IntArray) -> dict[str, object]:
    """The values :func:`pack` packed, by name (copies)."""
    out: dict[str, object] = {}
    for e in TABLE:
        if e.kind == INT:
            out[e.name] = int(ci[_SLOTS[e.name]])
        elif e.kind == FLOAT:
            out[e.name] = float(cf[_SLOTS[e.name]])
        elif e.kind in (INTS, FLOATS):
            offset, shape = _record(ci, e.name)
            src = cf if e.kind == FLOATS else ci
            out[e.name] = src[offset : offset + int(np.prod(shape))].reshape(shape).copy()
    return out


def buffer_size(ci: IntArray) -> int:
    """Length of the loop's buffer ``buf`` (all its parts) for the constants ``ci``."""
    records = [_record(ci, e.name) for e in TABLE if e.kind in BUFFERS]
    return max((o + int(np.prod(s)) for o, s in records), default=0)


def views(buf: Array, ci: IntArray, part: str | None = None) -> dict[str, Array]:
    """Named views of ``buf`` (length :func:`buffer_size`), shaped as declared; only those of
    ``part`` (``work``, ``aux`` or ``ws``) when given."""
    if buf.shape != (buffer_size(ci),):
        raise ValueError(f"the loop's buffer has shape {buf.shape}, its layout needs ({buffer_size(ci)},)")
    out = {}
    for e in TABLE:
        if e.kind in BUFFERS and part in (None, e.kind):
            offset, shape = _record(ci, e.name)
            out[e.name] = buf[offset : offset + int(np.prod(shape))].reshape(shape)
    return out


# ----------------------------------------------------------------------------- compiled unpacking
@intrinsic
def borrowed_view(typingctx: Any, buf: Any, offset: Any, shape: Any) -> Any:
    """buf[offset : offset + prod(shape)] as a C-contiguous array of ``shape`` (a tuple of ints),
    for compiled code: no bounds checks (the packer laid the entries out) and no reference count
    (valid while ``buf`` is: a kernel's views live within its call)."""
    if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C"):
        return None
    if not (isinstance(shape, types.BaseTuple) and all(isinstance(d, types.Integer) for d in shape)):
        return None
    ndim = len(shape)
    retty = buf.copy(ndim=ndim, layout="C")

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        src = make_array(sig.args[0])(context, builder, args[0])
        out = make_array(sig.return_type)(context, builder)
        dims = [
            context.cast(builder, d, t, types.intp)
            for d, t in zip(cgutils.unpack_tuple(builder, args[2]), shape, strict=True)
        ]
        strides, stride = [], src.itemsize
        for d in reversed(dims):  # C order
            strides.insert(0, stride)
            stride = builder.mul(stride, d)
        start = builder.gep(src.data, [context.cast(builder, args[1], sig.args[1], types.intp)])
        populate_array(out, data=start, shape=dims, strides=strides, itemsize=src.itemsize, meminfo=None)
        return getattr(out, "_getvalue")()  # noqa: B009  numba's struct-proxy accessor (its extending API)

    return retty(buf, offset, shape), codegen


@njit(inline=True)
def floats1(buf: Array, ci: IntArray, slot: int) -> Array:
    """The 1-d float entry at ``slot`` of ``buf`` (cf or the loop's buffer), a borrowed view."""
    return borrowed_view(buf, ci[slot], (ci[slot + 1],))


@njit(inline=True)
def floats2(buf: Array, ci: IntArray, slot: int) -> Array:
    """The 2-d float entry at ``slot`` of ``buf``, a borrowed view."""
    return borrowed_view(buf, ci[slot], (ci[slot + 1], ci[slot + 2]))


@njit(inline=True)
def floats3(buf: Array, ci: IntArray, slot: int) -> Array:
    """The 3-d float entry at ``slot`` of ``buf``, a borrowed view."""
    return borrowed_view(buf, ci[slot], (ci[slot + 1], ci[slot + 2], ci[slot + 3]))


@njit(inline=True)
def ints1(ci: IntArray, slot: int) -> IntArray:
    """The 1-d int entry at ``slot`` of ci, a borrowed view."""
    return borrowed_view(ci, ci[slot], (ci[slot + 1],))
