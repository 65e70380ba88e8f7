"""A numpy transcription of the closed loop, independent of the library's compiled law: the oracle
the compiled loop (:class:`micromacro.simulation.ClosedLoop`) is tested against.

It reads only the public API's inputs (the robots' ``mass_matrix``, ``nonlinear_effects``,
``end_effector_*`` methods, each its own Pinocchio pass; the path's methods; the reference's
spline; the controller's partition indices, B, gains and G) and writes the paper's equations out
in numpy (the readable form ``ConstraintController.torques`` was, before the law got its one
compiled implementation in ``micromacro.control.law``):

    U = S_U rnea_rigid(theta, theta', q_r'' + Kp (q_r - theta) + Kd (q_r' - theta'))   (macro law)
    Mbar = M1 - B12 B22^-1 M2,  hbar = h1 - B12 B22^-1 h2,  Bbar = B11 - B12 B22^-1 B21   (6)
    Mtilde = [Mbar; A],  htilde = [hbar; Adot q' - Edot],  Btilde = [Bbar; 0],  D = [0; I]  (10)
    M' = M2 Mtilde^-1 D,  h' = M2 Mtilde^-1 (Btilde U - htilde) + h2 - B21 U               (12)
    C = B22^-1 [ M' (-kv delta' - kp delta) - G + h' ]                                    (13, 14, 17)
    M_a q'' = B [U; C] - h_a                                                              (1)

When the plant has another structure than the controller's model, the controller's coordinates
are the least-squares fit of its modes to the plant's measured link tips (deflection and slope
times L) or curvatures at the strain stations, q_nom = T q (model/measurement.py's M1): written
out here again from the links' mode shapes (np.linalg.lstsq, one fit per unit plant amplitude).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from micromacro.control import ConstraintController
from micromacro.simulation import ClosedLoop

Array = NDArray[np.float64]


def macro_torques(controller: ConstraintController, t: float, theta: Array, dtheta: Array) -> Array:
    """U [N m]: the rigid nominal robot's computed torque along the reference, from the reference's
    own spline evaluation (not the law's combined pieces) and a fresh Pinocchio Data."""
    law = controller.macro_law
    qr, dqr, ddqr = controller.reference(t)
    kp, kd = np.zeros(controller.nominal.n_rigid), np.zeros(controller.nominal.n_rigid)
    kp[law.macro], kd[law.macro] = law.gains.kp, law.gains.kd
    acc = ddqr + kp * (qr - theta) + kd * (dqr - dtheta)
    model = law.rigid.model
    tau = pin.rnea(model, model.createData(), np.asarray(theta, float), np.asarray(dtheta, float), acc)
    return tau[law.macro]


def torques(
    controller: ConstraintController, t: float, q: Array, v: Array, delta: Array, ddelta: Array
) -> tuple[Array, Array, Array, Array]:
    """(tau [N m] in actuator order, U, C, M') at (t, q, v) with the measured (delta, delta'),
    eqs. (6)-(17) in numpy, tau clipped to the config's torque limits (U, C: the clipped values)."""
    ctrl, nom = controller, controller.nominal
    ax, r1, r2, u_idx, c_idx, p = ctrl.ax, ctrl.r1, ctrl.r2, ctrl.u_idx, ctrl.c_idx, ctrl.p
    b = nom.actuation_matrix
    b11, b12 = b[np.ix_(r1, u_idx)], b[np.ix_(r1, c_idx)]
    b21, b22 = b[np.ix_(r2, u_idx)], b[np.ix_(r2, c_idx)]
    b12_b22inv = b12 @ np.linalg.inv(b22)
    bbar = b11 - b12_b22inv @ b21  # (6)
    m, h = nom.mass_matrix(q), nom.nonlinear_effects(q, v)
    a = nom.end_effector_jacobian(q)[ax]  # A
    adq = nom.end_effector_bias_acceleration(q, v)[ax]  # Adot q'
    nr = nom.n_rigid
    u = macro_torques(ctrl, t, np.asarray(q[:nr], float), np.asarray(v[:nr], float))
    mbar = m[r1] - b12_b22inv @ m[r2]  # (6)
    hbar = h[r1] - b12_b22inv @ h[r2]  # (6)
    mtilde = np.vstack([mbar, a])  # (10)
    htilde = np.concatenate([hbar, adq - ctrl.path.acceleration(t)[ax]])  # (10), Edot = p_d''
    bt_u = np.concatenate([bbar @ u, np.zeros(p)])  # Btilde U (10)
    d = np.zeros((m.shape[0], p))
    d[-p:] = np.eye(p)  # D = [0; I] (10)
    sol = np.linalg.solve(mtilde, np.column_stack([d, bt_u - htilde]))
    m_prime = m[r2] @ sol[:, :p]  # M' = M2 Mtilde^-1 D (12)
    h_prime = m[r2] @ sol[:, p] + h[r2] - b21 @ u  # h' (12)
    w = -ctrl.gains.kv * np.asarray(ddelta, float) - ctrl.gains.kp * np.asarray(delta, float)  # (14)
    g = np.zeros(p) if ctrl.config.G is None else np.array(ctrl.config.G, float)
    c = np.linalg.solve(b22, m_prime @ w + h_prime - g)  # (13), (17)
    tau = np.empty(len(u_idx) + p)
    tau[u_idx] = u
    tau[c_idx] = c
    lim = np.inf if ctrl.config.torque_limits is None else np.array(ctrl.config.torque_limits, float)
    tau = np.clip(tau, -lim, lim)  # the actuators' torque limits, after the law
    return tau, tau[u_idx], tau[c_idx], m_prime


def _measured(info, kind: str, stations) -> Array:
    """The measurement of one link per unit amplitude of each of its modes (columns)."""
    cols = []
    for f, ms in enumerate(info.modes):
        for k in range(ms.count):
            unit = np.zeros(ms.count)
            unit[k] = 1.0
            if kind == "tip":
                y = [ms.evaluate(ms.length, 0)[0] @ unit, ms.length * (ms.evaluate(ms.length, 1)[0] @ unit)]
            else:
                y = list(ms.evaluate(np.asarray(stations, float), 2) @ unit)
            col = np.zeros(2 * len(info.modes) if kind == "tip" else len(y) * len(info.modes))
            col[f * len(y) : (f + 1) * len(y)] = y
            cols.append(col)
    return np.array(cols).T


def coordinate_map(plant, nominal) -> Array:
    """q_nom = T q_plant: rigid joints copied; per link the least-squares nominal amplitudes of
    the plant's measurement per unit plant amplitude (the identity when the coordinates agree
    and no measurement is asked for)."""
    kind = plant.options.get("elastic_measurement")
    same = plant.coordinate_names == nominal.coordinate_names and all(
        plant.flexible[k].shape == nominal.flexible[k].shape for k in plant.flexible
    )
    if kind == "exact" or (kind is None and same):
        return np.eye(plant.nq)
    kind = kind or "tip"
    stations = plant.options.get("strain_stations") or {}
    t = np.zeros((nominal.nq, plant.nq))
    t[: plant.n_rigid, : plant.n_rigid] = np.eye(plant.n_rigid)
    links = {info.name: info for info in plant.links}
    for info in nominal.links:
        xs = stations.get(info.name, ())
        y_plant = _measured(links[info.name], kind, xs)
        s_nom = _measured(info, kind, xs)
        fit = np.linalg.lstsq(s_nom, y_plant, rcond=None)[0]
        t[nominal.elastic_slices[info.name], plant.elastic_slices[info.name]] = fit
    return t


def measure(loop: ClosedLoop, t: float, q: Array, v: Array) -> tuple[Array, Array]:
    """(delta, delta') [m, m/s] (2): the plant's end-effector (or the nominal one's with nominal
    kinematics, at q_nom = T q) against the path's own methods."""
    robot = loop.controller.nominal if loop.nominal_kinematics else loop.plant
    if loop.nominal_kinematics:
        tm = coordinate_map(loop.plant, loop.controller.nominal)
        q, v = tm @ q, tm @ v
    ax, path = loop.controller.ax, loop.path
    p = robot.end_effector_position(q)[ax]
    dp = (robot.end_effector_jacobian(q) @ v)[ax]
    return p - path.position(t)[ax], dp - path.velocity(t)[ax]


def rhs(loop: ClosedLoop, t: float, x: Array) -> Array:
    """x' = [q'; q''] of the closed loop (1) at (t, x), in numpy."""
    n = loop.n
    q, v = x[:n], x[n:]
    delta, ddelta = measure(loop, t, q, v)
    tm = coordinate_map(loop.plant, loop.controller.nominal)
    tau, *_ = torques(loop.controller, t, tm @ q, tm @ v, delta, ddelta)
    plant = loop.plant
    f = plant.actuation_matrix @ tau - plant.nonlinear_effects(q, v)
    return np.concatenate([v, np.linalg.solve(plant.mass_matrix(q), f)])
