"""The result of a closed-loop run: the torques and diagnostics at the output times, from one loop
evaluation per sample, and the recorded frames."""

from __future__ import annotations

import math
import weakref

import numpy as np
import pinocchio as pin

from ..control import law
from ..model.kinematics import chain_model, frame_motion
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult
from ..results.schema import describe_path, describe_robot
from ..version import __version__
from .loop import Array, ClosedLoop


def collect(loop: ClosedLoop, t: Array, x: Array, held: tuple[Array, Array] | None = None) -> SimulationResult:
    """The torques and diagnostics at the output times: one loop evaluation per sample (U, C,
    delta, delta', Mtilde as the integration saw them; ``held``: the sampled loop's (U, C) as
    applied at t) and the frames' world positions."""
    plant, ctrl, n = loop.plant, loop.controller, loop.n
    x = np.ascontiguousarray(x, dtype=float)
    N, p = len(t), ctrl.p
    out = {k: np.zeros((N, 3)) for k in ("ee", "desired", "macro_tip", "macro_tip_rigid", "reference_macro_tip")}
    U = np.zeros((N, len(ctrl.u_idx)))
    C = np.zeros((N, p))
    delta = np.zeros((N, p))
    ddelta = np.zeros((N, p))
    reach = np.zeros(N)
    tip = ctrl.macro_tip_frame
    fid_ee, fid_tip = plant.end_effector_frame_id, plant.frame_id(tip)
    plant_data = plant.model.createData()
    rigid_data = plant.model.createData()  # the plant with its links held straight
    rigid_nominal = ctrl.macro_law.rigid
    ref_data, fid_ref = rigid_nominal.model.createData(), rigid_nominal.frame_id(tip)
    straight = np.ones(n)
    straight[plant.n_rigid :] = 0.0
    nn = ctrl.nominal.nq
    mtilde = np.empty((N, nn, nn))
    ax = np.asarray(ctrl.ax, dtype=np.int64)
    q_ref = ctrl.reference.joint_angles(t)
    # the segment-joint configurations of every sample at once: P q, P (q with the links straight), P_r q_ref
    q_full = np.ascontiguousarray(x[:, :n] @ plant.projection.T)
    q_straight = np.ascontiguousarray((x[:, :n] * straight) @ plant.projection.T)
    q_reference = np.ascontiguousarray(np.asarray(q_ref, dtype=float) @ rigid_nominal.projection.T)
    mp, mr = plant.model, rigid_nominal.model
    fk, place = pin.forwardKinematics, pin.updateFramePlacement
    evaluate, tips = loop.evaluate, np.empty((N, 3))
    ee, macro_tip, desired = out["ee"], out["macro_tip"], out["desired"]
    tip_rigid, tip_ref = out["macro_tip_rigid"], out["reference_macro_tip"]
    frame = getattr(loop.engine, "plant_frame_position", None)  # the evaluation's own placements
    # the loop's diagnostics as read-only views of its buffer: each evaluation rewrites them in place
    u_v, c_v, d_v, dd_v, mt_v, des_v = loop.U, loop.C, loop.delta, loop.ddelta, loop.mtilde, loop.desired
    for i in range(N):
        evaluate(float(t[i]), x[i], diagnose=False)
        U[i], C[i], delta[i], ddelta[i], mtilde[i], desired[i] = u_v, c_v, d_v, dd_v, mt_v, des_v
        tips[i] = loop.macro_tip
        if frame is not None:
            ee[i] = frame(fid_ee)
            macro_tip[i] = frame(fid_tip)
        else:
            fk(mp, plant_data, q_full[i])
            ee[i] = place(mp, plant_data, fid_ee).translation
            macro_tip[i] = place(mp, plant_data, fid_tip).translation
    for i in range(N):  # the plant's macro tip with its links held straight
        fk(mp, rigid_data, q_straight[i])
        tip_rigid[i] = place(mp, rigid_data, fid_tip).translation
    for i in range(N):  # the reference's, on the rigid nominal model
        fk(mr, ref_data, q_reference[i])
        tip_ref[i] = place(mr, ref_data, fid_ref).translation
    law.reach_distances(desired, tips, ax, reach)  # as the loop's test
    reach /= ctrl.micro_reach
    if held is not None:
        U, C = held
    s = np.linalg.svd(mtilde, compute_uv=False)  # (N, n), descending
    smin, cond = np.asarray(s[:, -1], dtype=np.float64), s[:, 0] / np.maximum(s[:, -1], 1e-300)  # float64 already
    meta: dict[str, object] = {
        "micromacro_version": __version__,
        "coordinates": plant.coordinate_names,
        "plant": describe_robot(plant),
        "nominal": describe_robot(ctrl.nominal),
        "controller": ctrl.config.to_dict(),
        "path": describe_path(loop.path),
        "macro_tip_frame": tip,
        "end_effector_frame": plant.end_effector_frame,
    }
    if loop.size != 2 * n:  # the controller's states: z [m s], theta_hat (docs/method.md)
        meta["controller_states"] = controller_states(loop, t, x)
    return SimulationResult(
        t=t,
        q=x[:, :n],
        v=x[:, n : 2 * n],
        U=U,
        C=C,
        delta=delta,
        ddelta=ddelta,
        mtilde_sigma_min=smin,
        mtilde_cond=cond,
        reach_fraction=reach,
        metadata=meta,
        ee=out["ee"],
        desired=out["desired"],
        macro_tip=out["macro_tip"],
        macro_tip_rigid=out["macro_tip_rigid"],
        reference_macro_tip=out["reference_macro_tip"],
    )


def controller_states(loop: ClosedLoop, t: Array, x: Array) -> dict[str, object]:
    """The augmented loop's states at the output times, for the result's metadata: their names,
    values (N, k) and, with adaptation, the estimated payload mass [kg] over time and at the end."""
    n2 = 2 * loop.n
    values = x[:, n2:]
    out: dict[str, object] = {"names": loop.extra_names(), "values": values.tolist()}
    est = loop.estimate
    if est is not None:
        theta = values[:, loop.n_integral :]
        mass = est.payload_mass(theta)
        out["payload_mass_kg"] = mass.tolist()
        out["payload_mass_nominal_kg"] = float(est.pi_nominal[0])
        out["payload_mass_final_kg"] = float(mass[-1]) if mass.size else math.nan
        out["estimate_final"] = dict(zip(est.names, theta[-1].tolist(), strict=True)) if len(theta) else {}
    return out


_CHAINS: weakref.WeakKeyDictionary[FlexibleRobot, object] = weakref.WeakKeyDictionary()


def _chain(robot: FlexibleRobot) -> object:
    """The robot's :class:`~micromacro.model.kinematics.ChainModel`, kept while the robot lives
    (a robot is frozen: its Pinocchio model never changes)."""
    chain = _CHAINS.get(robot)
    if chain is None:
        chain = _CHAINS[robot] = chain_model(robot.model)
    return chain


def record_frames(
    robot: FlexibleRobot, q: Array, v: Array, names: list[str]
) -> tuple[dict[str, Array], dict[str, Array]]:
    """The world positions [m] and linear velocities [m/s] (world-aligned) of the frames ``names``
    of ``robot`` at the states (q (N, n), v (N, n)): ({name: (N, 3)}, {name: (N, 3)}), in one
    compiled call (:func:`micromacro.model.kinematics.frame_motion`)."""
    model = robot.model
    ids = [robot.frame_id(name) for name in names]
    joints = np.array([model.frames[f].parentJoint for f in ids], dtype=np.int64)
    offsets = np.array([model.frames[f].placement.translation for f in ids], dtype=np.float64).reshape(-1, 3)
    N, k = len(q), len(names)
    pos, vel = np.zeros((k, N, 3)), np.zeros((k, N, 3))
    q_full = np.ascontiguousarray(np.asarray(q, dtype=float) @ robot.projection.T)
    v_full = np.ascontiguousarray(np.asarray(v, dtype=float) @ robot.projection.T)
    frame_motion(_chain(robot), q_full, v_full, joints, offsets, pos, vel)
    return dict(zip(names, pos, strict=True)), dict(zip(names, vel, strict=True))
