"""The plant open to any controller (``mm.Plant``, ``mm.simulate`` with the controllers of
``micromacro.control``), each against a reference written here.

The references call Pinocchio directly on the robot's segment chain (``robot.model``, ``robot.projection``)
and integrate with scipy's ``solve_ivp``: eq. (1) as M q'' + h = B tau with
M = P^T crba(P q) P and M q'' + h = P^T rnea(P q, P q', P q'') + K q + D q'; on the rigid robot
(P = I) q'' = aba(q, q', tau). Nothing here compares against numbers the library printed.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_URDF
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

import micromacro as mm
from micromacro.simulation.methods import EXPLICIT_RHO

Array = NDArray[np.float64]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
REF_RTOL, REF_ATOL = 1e-12, 1e-13  # the references' DOP853 tolerances [-], [rad, rad/s]
LIB_RTOL, LIB_ATOL = 1e-11, 1e-12  # the library runs compared with them [-], [rad, rad/s]

# a state away from rest: joints [rad], modes [m], then their rates [rad/s, m/s]
X_MOVING = np.array([0.3, -0.5, 0.4, 0.2, 0.01, -0.005, 0.5, -0.3, 0.8, -1.0, 0.0, 0.0])
KP = np.array([2000.0, 1000.0, 100.0, 50.0])  # [N m/rad] a soft joint PD
KD = np.array([200.0, 100.0, 10.0, 5.0])  # [N m s/rad]
SETPOINT = np.array([0.5, -0.3, 0.2, 0.1])  # [rad]


# ------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def robot() -> mm.FlexibleRobot:
    """The paper arm, flexible (link1, link2: one mode each, 2 % modal damping), gravity on."""
    return mm.load_robot(PAPER_URDF, gravity=True)


@pytest.fixture(scope="module")
def undamped(robot: mm.FlexibleRobot) -> mm.FlexibleRobot:
    """The paper arm without modal damping (a conservative plant under zero torque)."""
    return robot.with_parameters(damping={"link1": 0.0, "link2": 0.0})


@pytest.fixture(scope="module")
def rigid(robot: mm.FlexibleRobot) -> mm.FlexibleRobot:
    return robot.rigid()


@pytest.fixture(scope="module")
def free_response(undamped: mm.FlexibleRobot) -> mm.SimulationResult:
    """The undamped arm released from X_MOVING under zero torque, method chosen by "auto"."""
    return mm.simulate(undamped, t_final=1.5, x0=X_MOVING, rtol=1e-10, atol=1e-12, frames=["payload"])


# ----------------------------------------------------------------------- independent references
def pin_terms(robot: mm.FlexibleRobot, data: pin.Data, q: Array, v: Array) -> tuple[Array, Array]:
    """(M, h) of eq. (1) straight from Pinocchio: P^T crba(P q) P and P^T rnea(P q, P v, 0) + K q + D v."""
    p = robot.projection
    qf, vf = p @ q, p @ v
    m_full = pin.crba(robot.model, data, qf)
    m_full = np.triu(m_full) + np.triu(m_full, 1).T  # whatever Pinocchio leaves below the diagonal
    h_full = pin.rnea(robot.model, data, qf, vf, np.zeros(robot.model.nv))
    return p.T @ m_full @ p, p.T @ h_full + robot.stiffness_matrix @ q + robot.damping_matrix @ v


def generalised_forces(robot: mm.FlexibleRobot, data: pin.Data, q: Array, v: Array, a: Array) -> Array:
    """M q'' + h of eq. (1) by inverse dynamics: P^T rnea(P q, P v, P a) + K q + D v [N m, N]."""
    p = robot.projection
    return (
        p.T @ pin.rnea(robot.model, data, p @ q, p @ v, p @ a) + robot.stiffness_matrix @ q + robot.damping_matrix @ v
    )


def aba_reference(rigid: mm.FlexibleRobot, torque, t_span, x0, t_eval, breaks=()) -> Array:
    """[q, v] (N, 8) of the rigid robot under tau = torque(t, q, v), q'' = aba(q, v, tau) on its
    own Pinocchio model, integrated by solve_ivp piece by piece between ``breaks`` (kinks of tau)."""
    model, data, n = rigid.model, rigid.model.createData(), rigid.nq

    def f(t, x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, pin.aba(model, data, q, v, np.asarray(torque(t, q, v), dtype=float))])

    edges = [t_span[0], *[b for b in breaks if t_span[0] < b < t_span[1]], t_span[1]]
    out = np.empty((len(t_eval), 2 * n))
    x = np.asarray(x0, dtype=float)
    for lo, hi in itertools.pairwise(edges):
        sol = solve_ivp(f, (lo, hi), x, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL, dense_output=True)
        assert sol.success, sol.message
        inside = (t_eval >= lo) & (t_eval <= hi)
        out[inside] = sol.sol(t_eval[inside]).T
        x = sol.y[:, -1]
    return out


def random_states(robot: mm.FlexibleRobot, count: int, seed: int) -> list[tuple[Array, Array, Array]]:
    """(q, v, tau) at seeded random states: joints in [-pi, pi] rad, modes within 5 cm, rates
    within 2 rad/s and 0.5 m/s, torques within 50 N m."""
    rng = np.random.default_rng(seed)
    nr, ne, m = robot.n_rigid, robot.n_elastic, robot.actuation_matrix.shape[1]
    out = []
    for _ in range(count):
        q = np.concatenate([rng.uniform(-np.pi, np.pi, nr), rng.uniform(-0.05, 0.05, ne)])
        v = np.concatenate([rng.uniform(-2.0, 2.0, nr), rng.uniform(-0.5, 0.5, ne)])
        out.append((q, v, rng.uniform(-50.0, 50.0, m)))
    return out


def assert_one_line(error: pytest.ExceptionInfo) -> None:
    assert "\n" not in str(error.value)


# ------------------------------------------------------------------------------ 1. plant model
class TestPlantModel:
    """Plant.calc / calc_diff / terms against eq. (1) built from Pinocchio and the robot's API."""

    def test_calc_solves_eq1(self, robot: mm.FlexibleRobot) -> None:
        plant = mm.Plant(robot)
        data, pdata = plant.create_data(), robot.model.createData()
        b = robot.actuation_matrix
        for q, v, tau in random_states(robot, 8, seed=1):
            xdot = np.array(plant.calc(data, np.concatenate([q, v]), tau))
            expected = np.linalg.solve(robot.mass_matrix(q), b @ tau - robot.nonlinear_effects(q, v))
            np.testing.assert_array_equal(xdot[: robot.nq], v)
            np.testing.assert_allclose(xdot[robot.nq :], expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
            # and by inverse dynamics on the segment chain: M q'' + h = B tau
            lhs = generalised_forces(robot, pdata, q, v, xdot[robot.nq :])
            np.testing.assert_allclose(lhs, b @ tau, rtol=0, atol=1e-9 * max(1.0, np.abs(b @ tau).max()))

    def test_terms_equal_mass_matrix_and_nonlinear_effects(self, robot: mm.FlexibleRobot) -> None:
        plant = mm.Plant(robot)
        data, pdata = plant.create_data(), robot.model.createData()
        for q, v, _ in random_states(robot, 5, seed=2):
            m, h = (np.array(a) for a in plant.terms(data, np.concatenate([q, v])))
            np.testing.assert_allclose(m, robot.mass_matrix(q), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(h, robot.nonlinear_effects(q, v), rtol=1e-12, atol=1e-10)
            m_ref, h_ref = pin_terms(robot, pdata, q, v)
            np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(h, h_ref, rtol=1e-12, atol=1e-10)

    def test_calc_diff_equals_central_differences(self, robot: mm.FlexibleRobot) -> None:
        plant = mm.Plant(robot)
        data = plant.create_data()
        n, m = robot.nq, robot.actuation_matrix.shape[1]

        def f(x: Array, tau: Array) -> Array:
            return np.array(plant.calc(data, x, tau))

        for q, v, tau in random_states(robot, 4, seed=3):
            x = np.concatenate([q, v])
            fx, fu = (np.array(a) for a in plant.calc_diff(data, x, tau))
            fx_fd, fu_fd = np.empty((2 * n, 2 * n)), np.empty((2 * n, m))
            for i in range(2 * n):
                step = 1e-6 * max(1.0, abs(x[i]))
                e = np.zeros(2 * n)
                e[i] = step
                fx_fd[:, i] = (f(x + e, tau) - f(x - e, tau)) / (2.0 * step)
            for j in range(m):
                e = np.zeros(m)
                e[j] = 1e-3  # [N m] f is affine in tau: any step
                fu_fd[:, j] = (f(x, tau + e) - f(x, tau - e)) / 2e-3
            np.testing.assert_allclose(fx, fx_fd, rtol=1e-6, atol=1e-6 * np.abs(fx).max())
            np.testing.assert_allclose(fu, fu_fd, rtol=1e-6, atol=1e-6 * np.abs(fu).max())
            # d q'/d x = [0 I] exactly, d q''/d tau = M^-1 B
            np.testing.assert_array_equal(fx[:n], np.hstack([np.zeros((n, n)), np.eye(n)]))
            np.testing.assert_allclose(
                fu[n:], np.linalg.solve(robot.mass_matrix(q), robot.actuation_matrix), rtol=1e-10, atol=1e-12
            )

    def test_calc_rejects_wrong_sizes(self, robot: mm.FlexibleRobot) -> None:
        plant = mm.Plant(robot)
        data = plant.create_data()
        with pytest.raises(mm.StateError, match=r"x = \[q; q'\] must have shape \(12,\), got \(11,\)"):
            plant.calc(data, np.zeros(11), np.zeros(4))
        with pytest.raises(mm.StateError, match=r"torques must have shape \(4,\).*joint1, joint2"):
            plant.calc(data, np.zeros(12), np.zeros(3))


# ------------------------------------------------------------------------ 2. free response energy
def test_free_response_conserves_energy(undamped: mm.FlexibleRobot, free_response: mm.SimulationResult) -> None:
    """No damping, no torque: T + V_gravity + e^T K e / 2 is constant (the kinetic energy swings
    by ~800 J; rtol 1e-10)."""
    res = free_response
    assert res.t[-1] == pytest.approx(1.5)
    energy = np.array([undamped.energy(q, v) for q, v in zip(res.q, res.v, strict=True)])
    kinetic = np.array([0.5 * v @ undamped.mass_matrix(q) @ v for q, v in zip(res.q, res.v, strict=True)])
    assert np.ptp(kinetic) > 10.0  # [J] it does move: energy changes form
    assert np.abs(energy - energy[0]).max() < 1e-10 * np.abs(kinetic).max()
    np.testing.assert_array_equal(res.U, np.zeros((len(res.t), 4)))
    np.testing.assert_array_equal(res.tau, res.U)
    info = res.metadata["integrator"]
    assert info["method"] == "DOP853" and info["chosen_by"] == "auto"
    assert 0.0 < info["spectral_radius_1_per_s"] <= EXPLICIT_RHO
    assert info["rhs_evaluations"] > 0


# --------------------------------------------------------------- 3. joint PD on the rigid robot
def test_rigid_robot_is_its_pinocchio_model(rigid: mm.FlexibleRobot) -> None:
    """The reference below integrates aba on robot.model: that needs P = I in the joints' order."""
    assert rigid.nq == rigid.model.nq == rigid.model.nv == 4
    np.testing.assert_array_equal(rigid.projection, np.eye(4))
    assert list(rigid.model.names)[1:] == rigid.coordinate_names == ["joint1", "joint2", "joint3", "joint4"]
    np.testing.assert_array_equal(rigid.stiffness_matrix, 0.0)
    np.testing.assert_array_equal(rigid.damping_matrix, 0.0)
    np.testing.assert_array_equal(rigid.actuation_matrix, np.eye(4))


def test_joint_pd_setpoint_equals_aba_integration(rigid: mm.FlexibleRobot) -> None:
    res = mm.simulate(rigid, mm.JointPD(rigid, KP, KD, setpoint=SETPOINT), t_final=1.0, rtol=LIB_RTOL, atol=LIB_ATOL)
    ref = aba_reference(rigid, lambda t, q, v: KP * (SETPOINT - q) - KD * v, (0.0, 1.0), np.zeros(8), res.t)
    np.testing.assert_allclose(res.q, ref[:, :4], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.v, ref[:, 4:], rtol=0, atol=1e-7)
    tau_ref = KP * (SETPOINT - res.q) - KD * res.v
    np.testing.assert_allclose(res.U, tau_ref, rtol=1e-12, atol=1e-9)
    assert np.abs(res.q[-1] - res.q[0]).max() > 0.1  # [rad] it moved


def test_joint_pd_trajectory_equals_aba_integration(rigid: mm.FlexibleRobot) -> None:
    """r(t): the cubic spline through the knots with zero end rates, held after the last knot."""
    times = np.array([0.0, 0.4, 1.0])
    positions = np.array([[0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.4, -0.1], [0.6, -0.4, 0.2, 0.3]])
    spline = CubicSpline(times, positions, axis=0, bc_type="clamped")
    dspline = spline.derivative()

    def law(t: float, q: Array, v: Array) -> Array:
        if t > times[-1]:
            return KP * (positions[-1] - q) - KD * v
        return KP * (spline(t) - q) + KD * (dspline(t) - v)

    res = mm.simulate(
        rigid,
        mm.JointPD(rigid, KP, KD, trajectory=(times, positions)),
        t_final=1.4,
        rtol=LIB_RTOL,
        atol=LIB_ATOL,
    )
    ref = aba_reference(rigid, law, (0.0, 1.4), np.zeros(8), res.t, breaks=times)
    np.testing.assert_allclose(res.q, ref[:, :4], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.v, ref[:, 4:], rtol=0, atol=1e-7)
    tau_ref = np.array([law(t, q, v) for t, q, v in zip(res.t, res.q, res.v, strict=True)])
    np.testing.assert_allclose(res.U, tau_ref, rtol=1e-10, atol=1e-8)


# ------------------------------------------------------- 4. a Python callable as the same PD law
def test_torque_function_equals_compiled_joint_pd(robot: mm.FlexibleRobot) -> None:
    """The flexible arm under tau = kp (r - q_j) - kd q_j' (j the actuated joints), once compiled
    (JointPD) and once as a Python callable: the same DOP853 steps, the same motion."""
    joints = slice(0, 4)

    def pd(t: float, q: Array, v: Array) -> Array:
        return KP * (SETPOINT - q[joints]) + KD * (0.0 - v[joints])

    opts = dict(t_final=1.0, x0=X_MOVING, method="DOP853", rtol=1e-10, atol=1e-12)
    compiled = mm.simulate(robot, mm.JointPD(robot, KP, KD, setpoint=SETPOINT), **opts)
    python = mm.simulate(robot, mm.TorqueFunction(robot, pd), **opts)
    np.testing.assert_array_equal(python.t, compiled.t)
    np.testing.assert_allclose(python.q, compiled.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(python.U, compiled.U, rtol=0, atol=1e-9 * np.abs(compiled.U).max())
    assert python.metadata["integrator"]["method"] == compiled.metadata["integrator"]["method"] == "DOP853"
    assert python.metadata["controller_kind"] == "function" and compiled.metadata["controller_kind"] == "pd"


# ------------------------------------------------------------------------ 5. open-loop torques
def test_open_loop_torques_interpolated_and_motion(rigid: mm.FlexibleRobot) -> None:
    times = np.array([0.0, 0.25, 0.6, 1.0])  # [s]
    table = np.array(  # [N m] one column per actuator
        [[300.0, 80.0, 5.0, 1.0], [420.0, 120.0, -4.0, 2.0], [250.0, 60.0, 8.0, -1.5], [380.0, 90.0, 0.0, 0.5]]
    )
    res = mm.simulate(rigid, mm.OpenLoopTorques(rigid, times, table), t_final=1.2, rtol=LIB_RTOL, atol=LIB_ATOL)
    interp = np.column_stack([np.interp(res.t, times, table[:, j]) for j in range(4)])
    np.testing.assert_allclose(res.U, interp, rtol=1e-12, atol=1e-12)
    assert res.metadata["controller_kind"] == "open-loop"

    def torque(t: float, q: Array, v: Array) -> Array:
        return np.array([np.interp(t, times, table[:, j]) for j in range(4)])

    ref = aba_reference(rigid, torque, (0.0, 1.2), np.zeros(8), res.t, breaks=times)
    np.testing.assert_allclose(res.q, ref[:, :4], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.v, ref[:, 4:], rtol=0, atol=1e-7)


# ----------------------------------------------------------------------- 6. prescribed motion
SPIN_RATE, SPIN_RAMP = 1.5, 0.6  # [rad/s] W, [s] T of joint1's spin-up
PRESCRIBED_T_FINAL = 1.0  # [s]
FIXED, FREE = np.array([0, 1]), np.array([2, 3, 4, 5])  # joint1, joint2 prescribed; joint3, joint4, modes free


def joint2_motion(t: float) -> tuple[float, float, float]:
    """q2 = 0.3 sin 2t [rad] (and its rate [rad/s], acceleration [rad/s^2])."""
    return 0.3 * math.sin(2.0 * t), 0.6 * math.cos(2.0 * t), -1.2 * math.sin(2.0 * t)


def prescribed_reference(t: float) -> tuple[Array, Array, Array]:
    """(q, v, a) (2,) of joint1 and joint2 at t [s]: the spin-up of Kane, Ryan and Banerjee
    written out here (theta = (W/T) [t^2/2 + (T/2pi)^2 (cos(2 pi t/T) - 1)] up to T, then
    W t - W T/2) and joint2_motion."""
    w, big_t = SPIN_RATE, SPIN_RAMP
    c = 2.0 * math.pi / big_t  # [rad/s]
    if t <= big_t:
        spin = (
            w / big_t * (t * t / 2.0 + (math.cos(c * t) - 1.0) / c**2),
            w / big_t * (t - math.sin(c * t) / c),
            w / big_t * (1.0 - math.cos(c * t)),
        )
    else:
        spin = (w * t - w * big_t / 2.0, w, 0.0)
    q2, v2, a2 = joint2_motion(t)
    return np.array([spin[0], q2]), np.array([spin[1], v2]), np.array([spin[2], a2])


@pytest.fixture(scope="module")
def prescribed_run(robot: mm.FlexibleRobot) -> mm.SimulationResult:
    """joint1 spun up (SpinUp) and joint2 along a callable on the flexible arm, gravity on;
    joint3, joint4 unactuated (their torque zero), the links free to bend. The free micro arm
    swings through ~2 rad and amplifies integration error (at rtol 1e-10 scipy's DOP853 and the
    compiled one both land 1e-9..1e-8 rad from the converged motion), hence rtol 1e-12."""
    ctrl = mm.PrescribedMotion(robot, {"joint1": mm.SpinUp(SPIN_RATE, SPIN_RAMP), "joint2": joint2_motion})
    return mm.simulate(robot, ctrl, t_final=PRESCRIBED_T_FINAL, rtol=1e-12, atol=1e-14)


class TestPrescribedMotion:
    def test_realised_motion_is_prescribed(self, prescribed_run: mm.SimulationResult) -> None:
        run = prescribed_run
        for t, q, v in zip(run.t, run.q, run.v, strict=True):
            qp, vp, _ = prescribed_reference(float(t))
            np.testing.assert_allclose(q[FIXED], qp, rtol=0, atol=1e-9)
            np.testing.assert_allclose(v[FIXED], vp, rtol=0, atol=1e-9)
        assert run.q[-1, 0] == pytest.approx(SPIN_RATE * (1.0 - SPIN_RAMP / 2.0), abs=1e-12)  # [rad] W (t - T/2)
        assert run.metadata["controller_kind"] == "prescribed"

    def test_torques_equal_inverse_dynamics(self, robot: mm.FlexibleRobot, prescribed_run: mm.SimulationResult) -> None:
        """tau_p = (P^T rnea(P q, P v, P a) + K q + D v)_p with the free accelerations from the
        free rows M_ff a_f = -h_f - M_fp a_p (robot.mass_matrix / nonlinear_effects); the
        unprescribed actuators (joint3, joint4) apply none."""
        run, data = prescribed_run, robot.model.createData()
        for t, q, v, u in zip(run.t, run.q, run.v, run.U, strict=True):
            _, _, ap = prescribed_reference(float(t))
            m, h = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
            a = np.empty(robot.nq)
            a[FIXED] = ap
            a[FREE] = np.linalg.solve(m[np.ix_(FREE, FREE)], -h[FREE] - m[np.ix_(FREE, FIXED)] @ ap)
            forces = generalised_forces(robot, data, q, v, a)
            scale = max(1.0, np.abs(forces).max())
            np.testing.assert_allclose(u[:2], forces[FIXED], rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_array_equal(u[2:], 0.0)
            np.testing.assert_allclose(forces[FREE], 0.0, atol=1e-9 * scale)  # the free rows: no force
        assert np.abs(run.U[:, 0]).max() > 10.0  # [N m] the spin-up takes torque

    def test_free_coordinates_equal_independent_integration(
        self, robot: mm.FlexibleRobot, prescribed_run: mm.SimulationResult
    ) -> None:
        """joint3, joint4 and both modes integrated here: the free rows of eq. (1) from Pinocchio."""
        run, data, n = prescribed_run, robot.model.createData(), robot.nq

        def f(t: float, y: Array) -> Array:
            qp, vp, ap = prescribed_reference(t)
            q, v = np.empty(n), np.empty(n)
            q[FIXED], v[FIXED], q[FREE], v[FREE] = qp, vp, y[:4], y[4:]
            m, h = pin_terms(robot, data, q, v)
            af = np.linalg.solve(m[np.ix_(FREE, FREE)], -h[FREE] - m[np.ix_(FREE, FIXED)] @ ap)
            return np.concatenate([y[4:], af])

        sol = solve_ivp(
            f, (0.0, PRESCRIBED_T_FINAL), np.zeros(8), method="DOP853", rtol=REF_RTOL, atol=REF_ATOL, t_eval=run.t
        )
        assert sol.success, sol.message
        np.testing.assert_allclose(run.q[:, FREE], sol.y[:4].T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.v[:, FREE], sol.y[4:].T, rtol=0, atol=3e-8)
        assert np.abs(run.q[:, 4:]).max() > 1e-3  # the links do bend

    def test_table_motion_is_the_clamped_spline(self, robot: mm.FlexibleRobot) -> None:
        """A (times, positions) table: the cubic spline through it with zero end rates, held after."""
        times, positions = np.array([0.0, 0.2, 0.5]), np.array([0.0, 0.1, -0.2])  # [s], [rad]
        spline = CubicSpline(times, positions, bc_type="clamped")
        ctrl = mm.PrescribedMotion(robot, {"joint2": (times, positions)})
        res = mm.simulate(robot, ctrl, t_final=0.7, rtol=1e-9, atol=1e-11)
        inside = res.t <= times[-1]
        np.testing.assert_allclose(res.q[inside, 1], spline(res.t[inside]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.v[inside, 1], spline(res.t[inside], 1), rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.q[~inside, 1], positions[-1], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(res.v[~inside, 1], 0.0)
        np.testing.assert_array_equal(res.U[:, [0, 2, 3]], 0.0)


def test_prescribed_radau_agrees_with_dop853(robot: mm.FlexibleRobot, prescribed_run: mm.SimulationResult) -> None:
    """The implicit path (Radau with the prescribed system's Jacobian) gives the same motion."""
    ctrl = mm.PrescribedMotion(robot, {"joint1": mm.SpinUp(SPIN_RATE, SPIN_RAMP), "joint2": joint2_motion})
    radau = mm.simulate(
        robot, ctrl, t_final=PRESCRIBED_T_FINAL, method="Radau", rtol=1e-8, atol=1e-10, max_evaluations=100_000
    )
    assert radau.metadata["integrator"]["method"] == "Radau"
    np.testing.assert_allclose(radau.q, prescribed_run.q, rtol=0, atol=1e-7)
    np.testing.assert_allclose(radau.U, prescribed_run.U, rtol=0, atol=1e-6 * np.abs(prescribed_run.U).max())


def test_prescribed_radau_metadata_names_its_jacobian(robot: mm.FlexibleRobot) -> None:
    """PrescribedSystem.jacobian is documented (and written) as forward differences of whole
    evaluations; the run's metadata must not call it closed-form."""
    ctrl = mm.PrescribedMotion(robot, {"joint1": mm.SpinUp(SPIN_RATE, SPIN_RAMP)})
    res = mm.simulate(robot, ctrl, t_final=0.1, method="Radau")
    assert res.metadata["integrator"]["jacobian"] == "differences"


def test_every_joint_prescribed_torque_is_rnea(rigid: mm.FlexibleRobot) -> None:
    """Nothing left to integrate on the rigid arm: the torques are Pinocchio's inverse dynamics."""
    amplitude = np.array([0.2, 0.4, 0.6, 0.8])  # [rad] q_k = A_k sin t

    def motion(k: int):
        return lambda t: (amplitude[k] * math.sin(t), amplitude[k] * math.cos(t), -amplitude[k] * math.sin(t))

    ctrl = mm.PrescribedMotion(rigid, {name: motion(k) for k, name in enumerate(rigid.rigid_joints)})
    res = mm.simulate(rigid, ctrl, t_final=1.0)
    data = rigid.model.createData()
    for t, q, v, u in zip(res.t, res.q, res.v, res.U, strict=True):
        np.testing.assert_allclose(q, amplitude * math.sin(t), rtol=0, atol=1e-15)
        np.testing.assert_allclose(v, amplitude * math.cos(t), rtol=0, atol=1e-15)
        tau = pin.rnea(rigid.model, data, q, v, -amplitude * math.sin(t))
        np.testing.assert_allclose(u, tau, rtol=1e-10, atol=1e-10 * np.abs(tau).max())


# ----------------------------------------------------------------------- 7. method = "auto"
def numeric_spectral_radius(rigid: mm.FlexibleRobot, torque, x: Array) -> float:
    """max |eig(df/dx)| [1/s] of the rigid robot's [v; aba(q, v, tau(q, v))] by central differences."""
    model, data, n = rigid.model, rigid.model.createData(), rigid.nq

    def f(y: Array) -> Array:
        return np.concatenate([y[n:], pin.aba(model, data, y[:n], y[n:], torque(y[:n], y[n:]))])

    jac = np.empty((2 * n, 2 * n))
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = 1e-7
        jac[:, i] = (f(x + e) - f(x - e)) / 2e-7
    return float(np.abs(np.linalg.eigvals(jac)).max())


def test_auto_chooses_radau_for_a_stiff_pd(rigid: mm.FlexibleRobot) -> None:
    """kp = 1e7 N m/rad, kd = 1e5 N m s/rad on the rigid arm: poles near -kd/I ~ -1e5..-1e6 1/s,
    far beyond EXPLICIT_RHO. The overdamped slow pole (~ -kp/kd = -100 1/s) leaves the arm at
    its static equilibrium kp (r - q) = g(q) after 0.3 s (e^-30 of its start)."""
    kp, kd = 1e7, 1e5
    res = mm.simulate(rigid, mm.JointPD(rigid, kp, kd, setpoint=SETPOINT), t_final=0.3, rtol=1e-8, atol=1e-11)
    info = res.metadata["integrator"]
    assert info["method"] == "Radau" and info["chosen_by"] == "auto"
    rho = numeric_spectral_radius(rigid, lambda q, v: kp * (SETPOINT - q) - kd * v, np.zeros(8))
    assert rho > EXPLICIT_RHO
    assert info["spectral_radius_1_per_s"] == pytest.approx(rho, rel=1e-4)
    q_eq = SETPOINT.copy()
    for _ in range(20):  # fixed point of q = r - g(q) / kp (contracting: |dg/dq| << kp)
        q_eq = SETPOINT - rigid.gravity_vector(q_eq) / kp
    assert np.abs(q_eq - SETPOINT).max() > 1e-6  # [rad] gravity does sag it
    np.testing.assert_allclose(res.q[-1], q_eq, rtol=0, atol=1e-10)


def test_auto_spectral_radius_of_free_response(undamped: mm.FlexibleRobot, free_response: mm.SimulationResult) -> None:
    """The reported rho is max |eig(df/dx)| at x0 of eq. (1) built here from Pinocchio."""
    data, n = undamped.model.createData(), undamped.nq

    def f(x: Array) -> Array:
        m, h = pin_terms(undamped, data, x[:n], x[n:])
        return np.concatenate([x[n:], np.linalg.solve(m, -h)])

    jac = np.empty((2 * n, 2 * n))
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = 1e-6
        jac[:, i] = (f(X_MOVING + e) - f(X_MOVING - e)) / 2e-6
    rho = float(np.abs(np.linalg.eigvals(jac)).max())
    assert free_response.metadata["integrator"]["spectral_radius_1_per_s"] == pytest.approx(rho, rel=1e-5)


def test_forced_radau_agrees_with_dop853(undamped: mm.FlexibleRobot) -> None:
    opts = dict(t_final=1.0, x0=X_MOVING, rtol=1e-8, atol=1e-10, max_evaluations=100_000)
    radau = mm.simulate(undamped, method="Radau", **opts)
    dop = mm.simulate(undamped, method="DOP853", **opts)
    assert radau.metadata["integrator"]["method"] == "Radau"
    assert radau.metadata["integrator"]["jacobian"] == "closed-form"
    assert "chosen_by" not in radau.metadata["integrator"]
    np.testing.assert_allclose(radau.q, dop.q, rtol=0, atol=1e-7)  # measured 2e-9
    np.testing.assert_allclose(radau.v, dop.v, rtol=0, atol=5e-6)  # the modes' rates: ~136 rad/s times q's


# ----------------------------------------------------------------------- 8. recorded frames
def test_recorded_frames_positions_and_velocities(
    undamped: mm.FlexibleRobot, free_response: mm.SimulationResult
) -> None:
    res = free_response
    assert set(res.frames) == set(res.frame_velocities) == {"payload"}
    model, data, p = undamped.model, undamped.model.createData(), undamped.projection
    fid = model.getFrameId("payload")
    for q, v, pos, vel, ee in zip(
        res.q, res.v, res.frames["payload"], res.frame_velocities["payload"], res.ee, strict=True
    ):
        np.testing.assert_allclose(pos, undamped.end_effector_position(q, frame="payload"), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ee, undamped.end_effector_position(q), rtol=0, atol=1e-12)
        jac = pin.computeFrameJacobian(model, data, p @ q, fid, LWA)[:3] @ p
        np.testing.assert_allclose(vel, jac @ v, rtol=0, atol=1e-12 * max(1.0, np.abs(jac @ v).max()))


def test_frame_velocity_is_the_rate_of_its_position(robot: mm.FlexibleRobot) -> None:
    """Central differences in time of the recorded positions, fine samples (dt = 1e-4 s:
    truncation ~ dt^2 |p'''| / 6)."""
    dt = 1e-4
    res = mm.simulate(robot, t_final=0.2, x0=X_MOVING, rtol=1e-11, atol=1e-13, output_dt=dt, frames=["payload"])
    pos, vel = res.frames["payload"], res.frame_velocities["payload"]
    rate = (pos[2:] - pos[:-2]) / (2.0 * dt)
    np.testing.assert_allclose(vel[1:-1], rate, rtol=0, atol=1e-5 * np.abs(vel).max())


# ----------------------------------------------------------------------------- 9. bad input
class TestBadInput:
    def test_controller_for_another_robot(self, robot: mm.FlexibleRobot, rigid: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.ControlError, match=r"JointPD was built for a robot with coordinates .*link1:mode1") as e:
            mm.simulate(robot, mm.JointPD(rigid, KP, KD), t_final=0.1)
        assert_one_line(e)

    def test_open_loop_wrong_columns(self, robot: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.ControlError, match=r"must be a \(2, 4\) table.*got \(2, 3\)") as e:
            mm.OpenLoopTorques(robot, [0.0, 1.0], np.zeros((2, 3)))
        assert_one_line(e)

    @pytest.mark.parametrize(
        ("name", "what"), [("link1:mode1", "a flexible link's mode"), ("nonexistent", "not a joint of the robot")]
    )
    def test_prescribed_not_a_joint(self, robot: mm.FlexibleRobot, name: str, what: str) -> None:
        with pytest.raises(mm.ControlError, match=rf"{name!r} is {what}; the rigid joints are joint1, joint2") as e:
            mm.PrescribedMotion(robot, {name: mm.SpinUp(1.0, 1.0)})
        assert_one_line(e)

    def test_prescribed_x0_off_its_motion(self, robot: mm.FlexibleRobot) -> None:
        ctrl = mm.PrescribedMotion(robot, {"joint1": mm.SpinUp(1.0, 1.0)})
        with pytest.raises(mm.StateError, match=r"x0 disagrees with the prescribed motion of joint1 at t0 = 0 s") as e:
            mm.simulate(robot, ctrl, t_final=0.1, x0=X_MOVING)
        assert_one_line(e)

    def test_torque_function_raises(self, robot: mm.FlexibleRobot) -> None:
        def f(t: float, q: Array, v: Array) -> Array:
            if t > 0.05:
                raise RuntimeError("sensor lost")
            return np.zeros(4)

        with pytest.raises(mm.ControlError, match=r"raised RuntimeError at t = 0\.05\d* s: sensor lost") as e:
            mm.simulate(robot, mm.TorqueFunction(robot, f), t_final=0.2)
        assert_one_line(e)

    def test_torque_function_returns_nan(self, robot: mm.FlexibleRobot) -> None:
        def f(t: float, q: Array, v: Array) -> Array:
            return np.array([0.0, 0.0, math.nan if t > 0.05 else 0.0, 0.0])

        with pytest.raises(mm.ControlError, match=r"non-finite torque for joint3 at t = 0\.05\d* s") as e:
            mm.simulate(robot, mm.TorqueFunction(robot, f), t_final=0.2)
        assert_one_line(e)

    def test_torque_function_wrong_size(self, robot: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.ControlError, match=r"returned shape \(3,\) at t = 0 s; it must return 4 torques") as e:
            mm.simulate(robot, mm.TorqueFunction(robot, lambda t, q, v: np.zeros(3)), t_final=0.2)
        assert_one_line(e)

    def test_unknown_frame(self, robot: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.FrameNotFound, match=r"no_such_frame.*payload") as e:
            mm.simulate(robot, t_final=0.1, frames=["no_such_frame"])
        assert_one_line(e)

    def test_t_final_required(self, robot: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.ParameterError, match=r"t_final \[s\] is required with a ZeroTorque") as e:
            mm.simulate(robot, mm.ZeroTorque(robot))
        assert_one_line(e)

    def test_x0_wrong_shape(self, robot: mm.FlexibleRobot) -> None:
        with pytest.raises(mm.StateError, match=r"x0 must have shape \(12,\) = \[q; q'\], got \(8,\)") as e:
            mm.simulate(robot, t_final=0.1, x0=np.zeros(8))
        assert_one_line(e)


# ----------------------------------------------------------------------- 10. save and load
def test_save_load_round_trip(free_response: mm.SimulationResult, tmp_path) -> None:
    path = free_response.save(tmp_path / "free.npz")
    back = mm.SimulationResult.load(path)
    for name in ("t", "q", "v", "U", "ee"):
        np.testing.assert_array_equal(getattr(back, name), getattr(free_response, name))
    assert set(back.frames) == set(back.frame_velocities) == {"payload"}
    np.testing.assert_array_equal(back.frames["payload"], free_response.frames["payload"])
    np.testing.assert_array_equal(back.frame_velocities["payload"], free_response.frame_velocities["payload"])
    np.testing.assert_array_equal(back.tau, free_response.tau)
    assert not back.constrained
    assert back.metadata["integrator"]["method"] == "DOP853"
    assert back.metadata["controller_kind"] == "none"
