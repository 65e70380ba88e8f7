"""The controller's elastic coordinates measured on the plant: the constant map q_nom = T q_plant.

When the plant (the simulated "actual robot") has another structure than the controller's model
(other modes, shapes or segments per link: :meth:`FlexibleRobot.with_structure`), the nominal
model's modal amplitudes are not the plant's: the controller gets them from a measurement, as a
real arm's sensors give it (docs/converged-plant.md, "Elastic measurement"). In the
small-deflection measurement, with the plant's link shapes phi_i and amplitudes a_i:

``"tip"``
    each link's tip deflection and slope relative to its root, per bending family:
    ``y = [sum_i phi_i(L) a_i; sum_i phi_i'(L) a_i]`` (2 values per family);
``"strain"``
    the curvature at given stations x_s [m] along each link (strain gauges):
    ``y_s = sum_i phi_i''(x_s) a_i``;
``"exact"``
    the plant's own amplitudes, copied (only when both have the same coordinates and shapes).

Both measurements are linear in the plant's amplitudes, ``y = S_plant a_plant``; the nominal
amplitudes are the least-squares fit ``a_nom = pinv(S_nom) y`` (S_nom the same measurement of the
nominal model's shapes), so that, with the rigid joints copied,

    q_nom = T q_plant,  q_nom' = T q_plant',  T = diag(I, pinv(S_nom) S_plant per link)     (M1)

a constant matrix. The closed loop folds T into the nominal model's projection: the
:class:`NominalModel` of :func:`nominal_model` lifts the plant's state to the nominal segment
joints with P_nom T and applies the nominal K and D as [K T, D T].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ParameterError
from .projection import Csc, csc

if TYPE_CHECKING:
    from .expand import ExpandedLink
    from .robot import FlexibleRobot

Array = NDArray[np.float64]
KINDS = ("tip", "strain", "exact")
_RANK_RTOL = 1e-9  # [-] smallest singular value of S_nom, relative to its largest, of a determined fit


def check_kind(kind: object) -> str | None:
    """``kind`` when it is ``None`` (the default: exact when the structures are equal, else tip)
    or one of :data:`KINDS`; :class:`ParameterError` otherwise."""
    if kind is None or (isinstance(kind, str) and kind in KINDS):
        return kind
    raise ParameterError(f"elastic_measurement must be one of {', '.join(KINDS)}, got {kind!r}")


def check_stations(
    stations: Mapping[str, Sequence[float]] | None, lengths: Mapping[str, float], where: str = "strain_stations"
) -> dict[str, tuple[float, ...]]:
    """``stations`` as flexible link -> stations x [m] from the link's root, each within [0, L]
    of that link (``lengths``: link -> L [m]); :class:`ParameterError` naming the link otherwise."""
    out: dict[str, tuple[float, ...]] = {}
    if not stations:
        return out
    if not isinstance(stations, Mapping):
        raise ParameterError(f"{where} must be a table link = [x1, x2, ...] [m], got {stations!r}")
    for link, xs in stations.items():
        if link not in lengths:
            raise ParameterError(f"{where}: {link!r} is not a flexible link; valid: {', '.join(lengths) or '(none)'}")
        items: Sequence[Any] = xs if isinstance(xs, (list, tuple)) else [xs]  # Any: float() is the check below
        try:
            values = tuple(float(x) for x in items)
        except (TypeError, ValueError):
            raise ParameterError(f"{where}: link {link!r}: stations must be numbers [m], got {xs!r}") from None
        length = lengths[link]
        bad = [x for x in values if not (math.isfinite(x) and 0.0 <= x <= length)]
        if bad or not values:
            raise ParameterError(
                f"{where}: link {link!r}: station {bad[0] if bad else '(none)'} [m] is outside the link; "
                f"stations must lie in [0, {length:.6g}] m from its root"
            )
        out[link] = values
    return out


def sensitivity(info: ExpandedLink, kind: str, stations: Sequence[float] = ()) -> Array:
    """S of one link: the measurement per unit modal amplitude, shape (n_measurements, n_link_modes),
    block-diagonal over the bending families (rows: per family, the tip deflection [m/m] and slope
    times L [m/m] for ``"tip"``, the curvature phi''(x_s) [1/m^2] at each station for ``"strain"``)."""
    blocks = []
    for ms in info.modes:
        if kind == "tip":
            # slope times L: both rows in metres of tip motion, equally weighted in the fit
            blocks.append(np.vstack([ms.evaluate(ms.length, 0), ms.length * ms.evaluate(ms.length, 1)]))
        else:
            blocks.append(ms.evaluate(np.asarray(stations, dtype=float), 2))
    rows, cols = sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)
    s = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        s[r : r + b.shape[0], c : c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return s


def same_structure(plant: FlexibleRobot, nominal: FlexibleRobot) -> bool:
    """Whether the plant's coordinates are the nominal model's: the same names and, per flexible
    link, the same mode shape (the amplitudes then mean the same thing and are copied)."""
    if plant.coordinate_names != nominal.coordinate_names:
        return False
    return all(plant.flexible[k].shape == nominal.flexible[k].shape for k in plant.flexible)


def coordinate_map(plant: FlexibleRobot, nominal: FlexibleRobot) -> Array:
    """T of (M1): the nominal coordinates per unit plant coordinate, shape (nominal.nq, plant.nq),
    by the plant's ``elastic_measurement`` (its option; default: exact when
    :func:`same_structure`, else ``"tip"``) and its ``strain_stations``.

    Raises:
        ParameterError: one line naming the link: a link flexible in one model and rigid in the
            other, another number of bending families, fewer measurements than nominal modes or
            a measurement that cannot tell them apart, ``"exact"`` between differing structures,
            ``"strain"`` without stations for a link; or other rigid joints.
    """
    if plant.rigid_joints != nominal.rigid_joints:
        raise ParameterError(
            f"the plant's rigid joints {plant.rigid_joints} differ from the controller's model's "
            f"{nominal.rigid_joints}: both must have the same joints"
        )
    for name in plant.flexible:
        if name not in nominal.flexible:
            raise ParameterError(
                f"link {name!r} is flexible in the plant but rigid in the controller's model: give both the same "
                "flexible links"
            )
    for name in nominal.flexible:
        if name not in plant.flexible:
            raise ParameterError(
                f"link {name!r} is flexible in the controller's model but rigid in the plant: give both the same "
                "flexible links"
            )
    kind = check_kind(plant.options.get("elastic_measurement"))  # checked at construction: returned as is
    equal = same_structure(plant, nominal)
    if kind is None:
        kind = "exact" if equal else "tip"
    if kind == "exact":
        if not equal:
            differ = next(
                (k for k in plant.flexible if plant.flexible[k].modes != nominal.flexible[k].modes), None
            ) or next(iter(plant.flexible))
            raise ParameterError(
                f"link {differ!r}: elastic_measurement = 'exact' copies the plant's modal amplitudes, but the plant "
                "and the controller's model have different modes or shapes there; use 'tip' or 'strain'"
            )
        return np.eye(nominal.nq)
    # FlexibleRobot keeps check_stations' output (link -> list of stations [m]) or None
    stations = plant.options.get("strain_stations") or {}
    t = np.zeros((nominal.nq, plant.nq))
    nr = nominal.n_rigid
    t[:nr, :nr] = np.eye(nr)
    links_p = {info.name: info for info in plant.links}
    for info_n in nominal.links:
        name = info_n.name
        info_p = links_p[name]
        if len(info_p.modes) != len(info_n.modes):
            raise ParameterError(
                f"link {name!r} bends in {len(info_p.modes)} plane(s) in the plant but {len(info_n.modes)} in the "
                "controller's model: give both the same bending families"
            )
        xs: Sequence[float] = ()
        if kind == "strain":
            xs = stations.get(name, ())
            if not xs:
                raise ParameterError(
                    f"link {name!r}: elastic_measurement = 'strain' needs its strain_stations (x [m] from the root)"
                )
            lengths = (info_p.geometry.length, info_n.geometry.length)
            if max(xs) > min(lengths):
                raise ParameterError(
                    f"link {name!r}: strain station {max(xs):.6g} m is outside the link; stations must lie in "
                    f"[0, {min(lengths):.6g}] m from its root in both the plant and the controller's model"
                )
        s_nom, s_plant = sensitivity(info_n, kind, xs), sensitivity(info_p, kind, xs)
        k_nom = s_nom.shape[1]
        if s_nom.shape[0] < k_nom:
            raise ParameterError(
                f"link {name!r}: the '{kind}' measurement gives {s_nom.shape[0]} value(s) for the controller's "
                f"{k_nom} modal coordinate(s): fewer measurements than nominal modes cannot determine them; "
                + ("add strain stations" if kind == "strain" else "use 'strain' with enough stations")
            )
        sv = np.linalg.svd(s_nom, compute_uv=False)
        if sv[-1] <= _RANK_RTOL * sv[0]:
            raise ParameterError(
                f"link {name!r}: the '{kind}' measurement cannot tell the controller's {k_nom} modes apart "
                f"(its sensitivity has rank < {k_nom}); move or add stations"
            )
        rows, cols = nominal.elastic_slices[name], plant.elastic_slices[name]
        t[rows, cols] = np.linalg.pinv(s_nom) @ s_plant  # (M1)
    return t


class NominalModel(NamedTuple):
    """The controller's model's constants of eq. (1) on the plant's coordinates (M1), as the
    compiled closed loop reads them (built by :func:`nominal_model`, read-only). Shapes: n the
    plant's coordinates, nn the nominal model's, nv its segment joints.

    Attributes:
        lift: P_nom T (nv, n) by columns: the nominal segment joints per plant coordinate (the
            nominal model's passes run at P_nom T q, P_nom T q').
        projection: P_nom (nv, nn) by columns: M = P_nom^T M_full P_nom (1).
        kd: [K T, D T] (nn, 2 n): K q_nom + D q_nom' from the plant's [q; q'] (1, M1).
    """

    lift: Csc
    projection: Csc
    kd: Array


def nominal_model(nominal: FlexibleRobot, t_map: Array, projection: Array | None = None) -> NominalModel:
    """The :class:`NominalModel` of the controller's model ``nominal`` under the map T (M1)
    ``t_map`` (nn, n) of :func:`coordinate_map`, with its P (default: the robot's own, in
    Pinocchio's joint order; an engine with another joint order gives its own, shape (nv, nn))."""
    pn = nominal.projection if projection is None else projection
    t_map = np.asarray(t_map, dtype=np.float64)
    identity = t_map.shape == (nominal.nq, nominal.nq) and np.array_equal(t_map, np.eye(nominal.nq))
    lift = pn if identity else pn @ t_map  # (M1): the nominal segment joints per plant coordinate
    k, d = nominal.stiffness_matrix, nominal.damping_matrix
    kd = np.hstack([k, d]) if identity else np.hstack([k @ t_map, d @ t_map])
    kd = np.ascontiguousarray(kd, dtype=np.float64)
    kd.setflags(write=False)
    return NominalModel(csc(lift), csc(pn), kd)
