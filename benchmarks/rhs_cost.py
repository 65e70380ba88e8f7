"""Cost of one closed-loop right-hand side against its Pinocchio floor, and its scaling."""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import copy

import numpy as np
import pinocchio as pin
from fixtures import Fig6a, interleaved_medians

from micromacro.control.controller import ConstraintController
from micromacro.control.reference import RigidReference
from micromacro.exceptions import MicromacroError
from micromacro.simulation.loop import ClosedLoop
from micromacro.studies.scenarios import Scenario

_W = pin.Convention.WORLD
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# what one right-hand side evaluation needs from Pinocchio, exactly as PinocchioEngine.evaluate calls it
FLOOR_CALLS = [
    "controller model (micromacro.model.passes.dynamics_and_frame): forwardKinematics(q, v, 0) (bias "
    "accelerations), crba(q, WORLD) (M, placements, joint Jacobians), nonLinearEffects(q, v) (RNEA at zero "
    "acceleration), getFrameJacobian(end-effector), getFrameClassicalAcceleration(end-effector) (Jdot v), "
    "updateFramePlacement(macro tip)",
    "plant: crba(q, WORLD), nonLinearEffects(q, v); the measured model (the plant, or the nominal one with "
    "nominal kinematics): updateFramePlacement(end-effector), getFrameVelocity(end-effector) (J v)",
    "rigid macro model: rnea(theta, theta', theta'') (the computed torque U)",
]


def floor_call(loop: ClosedLoop, states: list[tuple[float, np.ndarray]]):
    """f(i): only the Pinocchio calls of one evaluation at state i, back to back (inputs precomputed)."""
    plant, ctrl = loop.plant, loop.controller
    nom, macro = ctrl.nominal, ctrl.macro_law
    mp, dp, mn, dn = plant.model, plant.model.createData(), nom.model, nom.model.createData()
    mr = macro.rigid.model
    dr = mr.createData()
    fid_n, tip = nom.end_effector_frame_id, ctrl.macro_tip_frame_id
    # the measured end-effector: the plant's, or the nominal model's with nominal kinematics
    ms, ds, fid_s = (mn, dn, fid_n) if loop.nominal_kinematics else (mp, dp, plant.end_effector_frame_id)
    zero = np.zeros(mn.nv)
    nr, n = nom.n_rigid, plant.nq
    inputs = []
    for t, x in states:
        # [P q; P q'] (the nominal model's segment joints through P_nom T when the plant's structure differs)
        xp, xn = x.reshape(2, -1) @ plant.projection.T, x.reshape(2, -1) @ (nom.projection @ loop.T).T
        th, dth = x[:nr].copy(), x[n : n + nr].copy()
        acc = macro.acceleration(t, th, dth)
        inputs.append((xn[0].copy(), xn[1].copy(), xp[0].copy(), xp[1].copy(), th, dth, acc))

    def call(i: int) -> None:
        qn, vn, qp, vp, th, dth, acc = inputs[i]
        pin.forwardKinematics(mn, dn, qn, vn, zero)
        pin.crba(mn, dn, qn, _W)
        pin.nonLinearEffects(mn, dn, qn, vn)
        pin.getFrameJacobian(mn, dn, fid_n, _LWA)
        pin.getFrameClassicalAcceleration(mn, dn, fid_n, _LWA)
        pin.updateFramePlacement(mn, dn, tip)
        pin.crba(mp, dp, qp, _W)
        pin.nonLinearEffects(mp, dp, qp, vp)
        pin.updateFramePlacement(ms, ds, fid_s)
        pin.getFrameVelocity(ms, ds, fid_s, _LWA)
        pin.rnea(mr, dr, th, dth, acc)

    return call


def rhs_call(loop: ClosedLoop, states: list[tuple[float, np.ndarray]]):
    def call(i: int) -> None:
        t, x = states[i]
        loop(t, x)

    return call


def rhs_and_floor(fx: Fig6a, rounds: int) -> dict[str, object]:
    """rhs_us, floor_us (interleaved, same states) and their ratio."""
    med = interleaved_medians(
        {"rhs": rhs_call(fx.loop, fx.states), "floor": floor_call(fx.loop, fx.states)}, len(fx.states), rounds
    )
    return {
        "rhs_us": med["rhs"],
        "floor_us": med["floor"],
        "overhead_ratio": med["rhs"] / med["floor"],
        "floor_calls": FLOOR_CALLS,
        "timed_evaluations": rounds * len(fx.states),
        "coordinates": fx.plant.nq,
        "segment_joints": fx.plant.model.nq,
    }


def _scaled_loop(fx: Fig6a, segments: int, modes: int) -> tuple[ClosedLoop, list[tuple[float, np.ndarray]]]:
    """The fig6a loop with every flexible link cut into ``segments`` segments and ``modes`` modes.

    The controller reuses fig6a's rigid reference (its joint angles were solved on the default
    model: the cost does not depend on them); the states are the reference's joint angles and rates
    with the elastic coordinates at their static sag (the nominal model's, joints locked)."""
    base = Scenario.load("fig6a")
    data = copy.deepcopy(base.data)
    data.setdefault("nominal", {}).update({"segments": segments, "modes": modes})  # type: ignore[union-attr]
    sc = Scenario(name=base.name, data=data, source=base.source)  # a scenario is parsed once: a new one
    nominal = sc.nominal_robot()
    plant = sc.plant_robot(nominal)
    ref0 = fx.controller.reference
    ref = RigidReference(
        ref0.times,
        ref0.joints,
        np.zeros((len(ref0.times), nominal.n_elastic)),
        ref0.macro,
        ref0.micro,
        ref0.micro_angles,
        ref0.sag_corrected,
    )
    ctrl = ConstraintController(nominal, fx.controller.path, fx.controller.config, reference=ref)
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    states = []
    for t in np.linspace(0.2, 4.8, 16):
        qr, dqr, _ = ref(float(t))
        q = nominal.static_equilibrium(np.concatenate([qr, np.zeros(nominal.n_elastic)]))
        x = np.concatenate([q, dqr, np.zeros(nominal.n_elastic)])
        loop(float(t), x)  # a valid state: raises if not
        states.append((float(t), x))
    return loop, states


def scaling(fx: Fig6a, segments: list[int], modes: list[int], rounds: int) -> list[dict[str, object]]:
    rows = []
    for s in segments:
        for k in modes:
            row: dict[str, object] = {"segments": s, "modes": k}
            try:
                loop, states = _scaled_loop(fx, s, k)
            except MicromacroError as e:
                row.update(rhs_us=None, error=str(e))
                rows.append(row)
                continue
            med = interleaved_medians(
                {"rhs": rhs_call(loop, states), "floor": floor_call(loop, states)}, len(states), rounds
            )
            row.update(
                coordinates=loop.n,
                segment_joints=loop.plant.model.nq,
                rhs_us=med["rhs"],
                floor_us=med["floor"],
                overhead_ratio=med["rhs"] / med["floor"],
            )
            rows.append(row)
    return rows
