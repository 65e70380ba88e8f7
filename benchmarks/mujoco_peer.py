"""The same closed loop on MuJoCo: what a user would write with MuJoCo's dynamics from Python.

Each model (plant, controller model, rigid macro model) is MuJoCo's, loaded from the expanded
rigid-segment URDF (``robot.expanded_urdf(mimic=False)``) with

    <mujoco><compiler fusestatic="false" discardvisual="true" boundmass="1e-12" boundinertia="1e-12"/></mujoco>

(fusestatic off keeps every link of a fixed joint as its own body, so its inertia and its frame
stay; the bounds give the massless joint-chain links 1e-12 kg, which MuJoCo requires of moving
bodies). Gravity is the robot's. Per evaluation and model: mj_kinematics, mj_comPos, mj_crb
(inertia), mj_fullM (dense M), mj_comVel, mj_rne (bias forces at zero acceleration = qfrc_bias),
mj_jacBody and mj_jacDot for the end-effector; M, h and J are projected on the modal coordinates
with the same q_full = P q (rows in MuJoCo's dof order). The loop is the library's own
:class:`~micromacro.simulation.ClosedLoop` (the same compiled kernels, control law and plant solve)
with :class:`MujocoEngine` in place of its :class:`~micromacro.simulation.PinocchioEngine`: the
comparison is of the two engines as used from Python.
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, before numpy is imported)

# isort: split

import mujoco
import numpy as np
from fixtures import Fig6a, interleaved_medians
from rhs_cost import rhs_call

from micromacro.control.controller import ConstraintController
from micromacro.control.macro import MacroComputedTorque
from micromacro.model.robot import FlexibleRobot
from micromacro.simulation import ClosedLoop
from micromacro.simulation.engine import Passes

COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true" boundmass="1e-12" boundinertia="1e-12"/></mujoco>'


class MujocoRobot:
    """A FlexibleRobot's expanded model on MuJoCo: its dynamics terms on the segment joints (MuJoCo's
    dof order) and the kinematics of the bodies that carry the robot's frames."""

    def __init__(self, robot: FlexibleRobot, pipeline: str = "forward") -> None:
        xml = robot.expanded_urdf(mimic=False)
        head = xml.index(">", xml.index("<robot")) + 1
        self.m = mujoco.MjModel.from_xml_string(xml[:head] + COMPILER + xml[head:])
        self.m.opt.gravity[:] = robot.model.gravity.linear
        # dynamics terms only: no contacts or constraint solve in mj_forward
        self.m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        self.pipeline = pipeline
        self.d = mujoco.MjData(self.m)
        nv = self.m.nv
        names = list(robot.model.names)[1:]
        if nv != len(names):
            raise RuntimeError(f"MuJoCo has {nv} dofs, Pinocchio {len(names)}")
        dof = [int(self.m.joint(name).dofadr[0]) for name in names]
        self.projection = np.zeros((nv, robot.nq))  # q_full = P q in MuJoCo's dof order
        self.projection[dof] = robot.projection[[robot.model.idx_qs[robot.model.getJointId(n)] for n in names]]
        self._pt = np.ascontiguousarray(self.projection.T)
        self._kd = np.hstack([robot.stiffness_matrix, robot.damping_matrix])  # [K D]
        self.M = np.zeros((nv, nv))
        self.bias = np.zeros(nv)
        self.jac = np.zeros((3, nv))
        self.jacdot = np.zeros((3, nv))
        # Pinocchio frame id -> the MuJoCo body whose origin that frame is (a link, or a joint's child link)
        self.bodies = {i: self._body(f.name) for i, f in enumerate(robot.model.frames) if i > 0}

    def _body(self, frame: str) -> int:
        try:
            return int(self.m.body(frame).id)
        except KeyError:
            try:
                return int(self.m.jnt_bodyid[self.m.joint(frame).id])
            except KeyError:
                return -1

    def terms(self, qf: np.ndarray, vf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) on the segment joints [MuJoCo dof order] at (qf, vf)."""
        m, d = self.m, self.d
        d.qpos[:] = qf
        d.qvel[:] = vf
        if self.pipeline == "forward":  # the documented way: mj_forward, then qM and qfrc_bias
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, self.M)
            return self.M, d.qfrc_bias
        mujoco.mj_kinematics(m, d)  # only the stages the terms need
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_fullM(m, d, self.M)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, self.bias)  # = qfrc_bias
        return self.M, self.bias

    def modal_terms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) of eq. (1) in the robot's modal coordinates at x = [q; q'] (for the cross-check)."""
        xf = x.reshape(2, -1).dot(self._pt)
        mf, hf = self.terms(xf[0], xf[1])
        return self._pt.dot(mf).dot(self.projection), self._pt.dot(hf) + self._kd.dot(x)

    def position(self, body: int) -> np.ndarray:
        return self.d.xpos[body]

    def jacobian(self, body: int) -> np.ndarray:
        """The body origin's position Jacobian (3, nv) [MuJoCo dof order]."""
        mujoco.mj_jacBody(self.m, self.d, self.jac, None, body)
        return self.jac

    def bias_acceleration(self, body: int) -> np.ndarray:
        """Jdot q' [m/s^2] at the body origin."""
        mujoco.mj_jacDot(self.m, self.d, self.jacdot, None, self.d.xpos[body], body)
        return self.jacdot.dot(self.d.qvel)


class MujocoMacro:
    """RNEA of the macro law's rigid model on MuJoCo."""

    def __init__(self, law: MacroComputedTorque, pipeline: str = "forward") -> None:
        self.mj = MujocoRobot(law.rigid, pipeline)
        self.pipeline = pipeline
        self.out = np.zeros(self.mj.m.nv)
        dof = [int(self.mj.m.joint(n).dofadr[0]) for n in law.rigid.rigid_joints]
        if dof != list(range(len(dof))):
            raise RuntimeError("the rigid model's dofs are not in joint order")

    def rnea(self, theta: np.ndarray, dtheta: np.ndarray, acc: np.ndarray) -> np.ndarray:
        m, d = self.mj.m, self.mj.d
        d.qpos[:] = theta
        d.qvel[:] = dtheta
        d.qacc[:] = acc
        if self.pipeline == "forward":  # inverse dynamics the documented way
            mujoco.mj_inverse(m, d)
            return d.qfrc_inverse
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 1, self.out)
        return self.out


class MujocoEngine:
    """MuJoCo as the engine of the plant, the controller model and the macro law (the
    :class:`micromacro.simulation.engine.Engine` interface): its projections are in MuJoCo's dof
    order, everything else is the library's loop (the same kernels, models and control law).

    ``pipeline``: ``forward`` (mj_forward, then mj_fullM and qfrc_bias; mj_inverse for the macro
    law: MuJoCo's documented way to its mass matrix and bias forces) or ``stages`` (only the
    pipeline stages those terms need, called one by one)."""

    fixed_types = True  # its passes are its own buffers and MjData's arrays: the same types at every call

    def __init__(self, plant: FlexibleRobot, controller: ConstraintController, pipeline: str = "forward") -> None:
        self.plant = MujocoRobot(plant, pipeline)
        self.nominal = MujocoRobot(controller.nominal, pipeline)
        self.macro = MujocoMacro(controller.macro_law, pipeline)
        self.projections = (self.plant.projection, self.nominal.projection)
        nominal_kinematics = controller.config.measurement == "nominal-kinematics"
        self.body_n = self.nominal.bodies[controller.nominal.end_effector_frame_id]
        self.tip_body = self.nominal.bodies[controller.macro_tip_frame_id]
        self.sensor = self.nominal if nominal_kinematics else self.plant
        self.body_s = self.sensor.bodies[(controller.nominal if nominal_kinematics else plant).end_effector_frame_id]

    def evaluate(
        self,
        q_plant: np.ndarray,
        v_plant: np.ndarray,
        q_nom: np.ndarray,
        v_nom: np.ndarray,
        theta: np.ndarray,
        dtheta: np.ndarray,
        acc: np.ndarray,
    ) -> Passes:
        """The arrays closed_loop needs, from MuJoCo (see micromacro.simulation.engine.PASSES)."""
        nom, plant, sensor = self.nominal, self.plant, self.sensor
        m_nom, h_nom = nom.terms(q_nom, v_nom)
        jac = nom.jacobian(self.body_n)
        if sensor is nom:  # nominal kinematics: the sensor's Jacobian below reuses nom's buffer
            jac = jac.copy()
        bias = nom.bias_acceleration(self.body_n)
        tip = nom.position(self.tip_body)
        m_pl, h_pl = plant.terms(q_plant, v_plant)
        p_s = sensor.position(self.body_s)
        v_s = sensor.jacobian(self.body_s).dot(sensor.d.qvel)
        tau_r = self.macro.rnea(theta, dtheta, acc)
        return m_nom, h_nom, jac, bias, tip, m_pl, h_pl, p_s, v_s, tau_r


def mujoco_loop(loop: ClosedLoop, pipeline: str = "forward") -> ClosedLoop:
    """``loop``'s plant, controller and path on :class:`MujocoEngine`."""
    return ClosedLoop(loop.plant, loop.controller, loop.path, MujocoEngine(loop.plant, loop.controller, pipeline))


def peer(fx: Fig6a, rounds: int, configurations: int = 5) -> dict[str, object]:
    loops = {p: mujoco_loop(fx.loop, p) for p in ("forward", "stages")}
    mj = MujocoEngine(fx.plant, fx.controller)
    plant = fx.plant
    # the mass matrices, ours and MuJoCo's projected, at states of the motion and random ones
    rng = np.random.default_rng(0)
    picks = [fx.states[i][1] for i in np.linspace(0, len(fx.states) - 1, configurations).astype(int)]
    picks += [np.concatenate([rng.uniform(-1.5, 1.5, plant.nq), rng.uniform(-1, 1, plant.nq)]) for _ in range(3)]
    m_diff, h_diff = 0.0, 0.0
    for x in picks:
        q, v = x[: plant.nq], x[plant.nq :]
        for robot, mjr in ((plant, mj.plant), (fx.nominal, mj.nominal)):
            m_ours, h_ours = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
            m_mj, h_mj = mjr.modal_terms(x)
            m_diff = max(m_diff, float(np.abs(m_mj - m_ours).max() / np.abs(m_ours).max()))
            h_diff = max(h_diff, float(np.abs(h_mj - h_ours).max() / np.abs(h_ours).max()))
    rhs_diff = max(
        float(np.abs(lp(t, x) - fx.loop(t, x)).max() / np.abs(fx.loop(t, x)).max())
        for lp in loops.values()
        for t, x in fx.states[::10]
    )
    med = interleaved_medians(
        {"ours": rhs_call(fx.loop, fx.states), **{p: rhs_call(lp, fx.states) for p, lp in loops.items()}},
        len(fx.states),
        rounds,
    )
    return {
        "engine": f"MuJoCo {mujoco.__version__}",
        "rhs_us": med["forward"],
        "ours_rhs_us": med["ours"],
        "ratio": med["forward"] / med["ours"],
        "mass_matrix_rel_diff": m_diff,
        "nonlinear_effects_rel_diff": h_diff,
        "rhs_rel_diff": rhs_diff,
        "configurations": len(picks),
        "mujoco_calls": "per model: mj_forward (contacts and constraints disabled), mj_fullM, qfrc_bias, "
        "mj_jacBody, mj_jacDot; rigid macro model: mj_inverse",
        "stages": {
            "rhs_us": med["stages"],
            "ratio": med["stages"] / med["ours"],
            "mujoco_calls": "per model: mj_kinematics, mj_comPos, mj_crb, mj_fullM, mj_comVel, mj_rne(flg_acc=0), "
            "mj_jacBody, mj_jacDot; rigid macro model: mj_kinematics, mj_comPos, mj_comVel, mj_rne(flg_acc=1)",
        },
        "compiler": COMPILER,
    }
