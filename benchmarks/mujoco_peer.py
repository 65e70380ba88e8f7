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
:class:`~micromacro.simulate.ClosedLoop` (the same Python, the same control law and plant solve)
with MuJoCo-backed models in place of the Pinocchio ones: the comparison is of the two engines as
used from Python.
"""

from __future__ import annotations

import micromacro  # noqa: F401  (first: sets OPENBLAS_NUM_THREADS=1 before numpy is imported)

# isort: split

import copy

import mujoco
import numpy as np
from fixtures import Fig6a, interleaved_medians
from rhs_cost import rhs_call

from micromacro.robot import FlexibleRobot
from micromacro.simulate import ClosedLoop

COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true" boundmass="1e-12" boundinertia="1e-12"/></mujoco>'


class MujocoRobot:
    """A FlexibleRobot's expanded model on MuJoCo, in the robot's modal coordinates: the hot-path
    interface the closed loop calls (``_full_state``, ``_dynamics``, ``_frame_*``), so that the
    MuJoCo loop is ours with only the engine swapped."""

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
        self._kd = robot._kd
        self.nq, self.n_rigid = robot.nq, robot.n_rigid
        self.coordinate_names = robot.coordinate_names
        self._M = np.zeros((nv, nv))
        self._bias = np.zeros(nv)
        self._jac = np.zeros((3, nv))
        self._jacdot = np.zeros((3, nv))
        # Pinocchio frame id -> the MuJoCo body whose origin that frame is (a link, or a joint's child link)
        self._frame_id = robot._frame_id
        self._bodies = {i: self._body(robot, f.name) for i, f in enumerate(robot.model.frames) if i > 0}

    def _body(self, robot: FlexibleRobot, frame: str) -> int:
        try:
            return int(self.m.body(frame).id)
        except KeyError:
            try:
                return int(self.m.jnt_bodyid[self.m.joint(frame).id])
            except KeyError:
                return -1

    def _full_state(self, x: np.ndarray) -> np.ndarray:
        return x.reshape(2, self.nq).dot(self._pt)

    def _dynamics(self, x: np.ndarray, xf: np.ndarray, bias: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(M, h) of eq. (1) at x = [q; q'], from MuJoCo's CRB and RNE."""
        m, d = self.m, self.d
        d.qpos[:] = xf[0]
        d.qvel[:] = xf[1]
        pt = self._pt
        if self.pipeline == "forward":  # the documented way: mj_forward, then qM and qfrc_bias
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, self._M)
            return pt.dot(self._M).dot(self.projection), pt.dot(d.qfrc_bias) + self._kd.dot(x)
        mujoco.mj_kinematics(m, d)  # only the stages the terms need
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_fullM(m, d, self._M)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, self._bias)  # = qfrc_bias
        return pt.dot(self._M).dot(self.projection), pt.dot(self._bias) + self._kd.dot(x)

    def _frame_position(self, fid: int) -> np.ndarray:
        return self.d.xpos[self._bodies[fid]].copy()

    def _frame_velocity(self, fid: int) -> np.ndarray:
        mujoco.mj_jacBody(self.m, self.d, self._jac, None, self._bodies[fid])
        return self._jac.dot(self.d.qvel)

    def _frame_jacobian(self, fid: int, rows=slice(0, 3)) -> np.ndarray:
        mujoco.mj_jacBody(self.m, self.d, self._jac, None, self._bodies[fid])
        return self._jac[rows].dot(self.projection)

    def _frame_bias(self, fid: int) -> np.ndarray:
        """Jdot q' [m/s^2] at the body origin."""
        body = self._bodies[fid]
        mujoco.mj_jacDot(self.m, self.d, self._jacdot, None, self.d.xpos[body], body)
        return self._jacdot.dot(self.d.qvel)


class MujocoMacro:
    """The macro law of :class:`micromacro.control.macro.MacroComputedTorque` with MuJoCo's RNE."""

    def __init__(self, law, pipeline: str = "forward") -> None:
        self.law = law
        self.mj = MujocoRobot(law.rigid, pipeline)
        self.pipeline = pipeline
        self.out = np.zeros(self.mj.m.nv)
        dof = [int(self.mj.m.joint(n).dofadr[0]) for n in law.rigid.rigid_joints]
        if dof != list(range(len(dof))):
            raise RuntimeError("the rigid model's dofs are not in joint order")

    def __call__(self, t: float, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        law, m, d = self.law, self.mj.m, self.mj.d
        d.qpos[:] = theta
        d.qvel[:] = dtheta
        d.qacc[:] = law._feedforward(t) - law._kp * theta - law._kd * dtheta
        if self.pipeline == "forward":  # inverse dynamics the documented way
            mujoco.mj_inverse(m, d)
            return d.qfrc_inverse[law._macro]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 1, self.out)
        return self.out[law._macro]


def mujoco_loop(loop: ClosedLoop, pipeline: str = "forward") -> ClosedLoop:
    """``loop`` with MuJoCo as the engine of the plant, the controller model and the macro law.

    ``pipeline``: ``forward`` (mj_forward, then mj_fullM and qfrc_bias; mj_inverse for the macro
    law: MuJoCo's documented way to its mass matrix and bias forces) or ``stages`` (only the
    pipeline stages those terms need, called one by one)."""
    out = copy.copy(loop)
    ctrl = copy.copy(loop.controller)
    ctrl.nominal = MujocoRobot(loop.controller.nominal, pipeline)  # type: ignore[assignment]
    ctrl.macro_law = MujocoMacro(loop.controller.macro_law, pipeline)  # type: ignore[assignment]
    out.controller = ctrl
    out.plant = MujocoRobot(loop.plant, pipeline)  # type: ignore[assignment]
    out._sensor = ctrl.nominal if loop.nominal_kinematics else out.plant
    out._shared_projection = np.array_equal(out.plant.projection, ctrl.nominal.projection)
    return out


def peer(fx: Fig6a, rounds: int, configurations: int = 5) -> dict[str, object]:
    loops = {p: mujoco_loop(fx.loop, p) for p in ("forward", "stages")}
    mj = loops["forward"]
    plant = fx.plant
    # the mass matrices, ours and MuJoCo's projected, at states of the motion and random ones
    rng = np.random.default_rng(0)
    picks = [fx.states[i][1] for i in np.linspace(0, len(fx.states) - 1, configurations).astype(int)]
    picks += [np.concatenate([rng.uniform(-1.5, 1.5, plant.nq), rng.uniform(-1, 1, plant.nq)]) for _ in range(3)]
    m_diff, h_diff = 0.0, 0.0
    for x in picks:
        q, v = x[: plant.nq], x[plant.nq :]
        for robot, mjr in ((plant, mj.plant), (fx.nominal, mj.controller.nominal)):
            m_ours, h_ours = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
            m_mj, h_mj = mjr._dynamics(x, mjr._full_state(x))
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
