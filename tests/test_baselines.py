"""The baseline controllers (micromacro.control.baselines), each against its own theory.

The references are written here and never read the numbers they check from the code under test:
the computed torque's closed-form error dynamics e'' + Kd e' + Kp e = 0 (exact, through
scipy's expm) on the rigid arm; the joint PD against the linear simulation of its closed form
M0 e'' + KD e' + KP e = 0; the strain-rate design against the roots of its single-mode
characteristic polynomial expanded by hand, and on a one-link arm against the plant's own
linearisation; the input shapers on a single-mode linear oscillator integrated by scipy; the
composite controller's fast subsystem rebuilt from the mass matrix; the LQR against a quadrature of
the zero-order hold and a directly iterated Riccati recursion. Then every baseline runs on fig3a's
plant for 0.5 s.
"""

from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest
import scipy.linalg
from conftest import PAPER_URDF, cantilever_urdf
from scipy.integrate import quad_vec, solve_ivp

import micromacro as mm
from micromacro.control import CONTROLLERS
from micromacro.control.baselines import BASELINES, baselines_for, build_baseline, joint_pd
from micromacro.control.composite import CompositeController
from micromacro.control.computed_torque import RigidComputedTorque
from micromacro.control.damping import StrainRateDamping
from micromacro.control.lqr import DiscreteLQR
from micromacro.control.paths import ArcPath
from micromacro.control.reference import RigidReference
from micromacro.control.shaping import ShapedComputedTorque, residual_vibration, zv_shaper, zvd_shaper
from micromacro.control.task import joint_gains, joint_task, task_of
from micromacro.simulation.plant import Plant
from micromacro.studies.scenarios import Scenario

TIGHT = {"rtol": 1e-10, "atol": 1e-12}  # the library's runs compared with closed forms [-], [rad, rad/s]


# ------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def case():
    """fig3a: (plant, nominal, the paper's controller); no gravity, payload 13 kg on the plant."""
    return Scenario.load("fig3a").build()


@pytest.fixture(scope="module")
def task(case):
    return joint_task(case[2])


def _one_link(write_urdf, **kw) -> mm.FlexibleRobot:
    """A one-link flexible arm (conftest's cantilever: joint ``shoulder``, beam of one mode)."""
    spec = {"length": 1.0, "rho": 2.0, "EI": 50.0, "tip_mass": 1.0, "damping": 0.02, **kw}
    return mm.load_robot(write_urdf(cantilever_urdf(**spec)), gravity=False)


def _rest_task(robot: mm.FlexibleRobot, kp: float, kd: float):
    """A task holding the joints of ``robot`` at 0 (a hand-made rigid reference, no path motion)."""
    times = np.array([0.0, 1.0])
    ref = RigidReference(
        times,
        np.zeros((2, robot.n_rigid)),
        np.zeros((2, robot.n_elastic)),
        list(range(robot.n_rigid)),
        [],
        np.zeros(0),
        False,
    )
    return task_of(ref, ArcPath(), joint_gains(kp, kd, robot.n_rigid))


def _linearised(robot: mm.FlexibleRobot, controller, x0: np.ndarray, t: float = 0.0) -> np.ndarray:
    """df/dx of the plant under the controller at (t, x0): the plant's closed form and the
    controller's own derivative (chain rule)."""
    plant = Plant(robot)
    data, cdata = plant.create_data(), controller.create_data()
    tau = controller.calc(cdata, t, x0).copy()
    fx, fu = plant.calc_diff(data, x0, tau)
    return fx + fu @ controller.calc_diff(cdata, t, x0)


def _least_damping(poles: np.ndarray) -> float:
    """min over the oscillatory poles of -Re s / |s| (written here, not the library's)."""
    osc = poles[np.abs(poles.imag) > 1e-9 * np.abs(poles)]
    return float(np.min(-osc.real / np.abs(osc)))


# ------------------------------------------------------------------------------ (a) computed torque, PD
@pytest.mark.parametrize("gravity", [False, True])
def test_computed_torque_error_obeys_its_linear_dynamics_on_the_rigid_arm(case, task, gravity):
    """On the rigid arm (the controller's model exact), e = q_r - theta follows
    e'' + Kd e' + Kp e = 0 per joint: the run against exp([[0, 1], [-kp, -kd]] t) [e0; e0'],
    through and after the move, from a start 0.05 rad off the reference, to 1e-7 rad."""
    rigid = mm.load_robot(PAPER_URDF, gravity=gravity).rigid()
    ct = RigidComputedTorque(rigid, task)
    ref = case[2].reference  # scipy's spline of the reference grid: q_r(t) independently of the law's own
    e0, de0 = np.array([0.05, -0.03, 0.04, -0.02]), np.array([0.1, 0.05, -0.2, 0.1])
    q0, v0, _ = ref(0.0)
    res = mm.simulate(rigid, ct, t_final=3.0, x0=np.concatenate([q0 - e0, v0 - de0]), **TIGHT)
    assert res.metadata["controller_kind"] == "computed-torque"
    kp, kd = task.gains
    worst = 0.0
    for k, t in enumerate(res.t):
        qr = ref(float(t))[0]
        for j in range(4):
            want = scipy.linalg.expm(np.array([[0.0, 1.0], [-kp[j], -kd[j]]]) * t) @ [e0[j], de0[j]]
            worst = max(worst, abs((qr[j] - res.q[k, j]) - want[0]))
    assert worst < 1e-7


def test_joint_pd_is_the_linear_simulation_of_its_closed_form(case, task):
    """The joint PD along the task (rigid arm, no gravity), started 1e-4 rad off the final rest
    point: M0 e'' + KD e' + KP e = 0 with M0 = M(q_r(T)), KP = diag(J_j Kp_j) (J_j the rigid
    inertia about joint j at the start), integrated as a linear system by expm, to 1e-3 of
    the error's size (the neglected terms are quadratic in it)."""
    rigid = case[1].rigid()
    pd = joint_pd(rigid, task)
    assert pd.kind == "pd"
    start = case[2].reference.configuration(0.0)[:4]
    inertia = np.diag(rigid.mass_matrix(start))
    kp_n, kd_n = inertia * task.gains.kp, inertia * task.gains.kd
    np.testing.assert_allclose(pd.model.kp, kp_n, rtol=1e-12)
    t_end = task.motion_time
    qf = case[2].reference(t_end + 1.0)[0]
    e0, de0 = 1e-4 * np.array([1.0, -0.5, 0.8, -1.0]), 1e-4 * np.array([0.0, 1.0, -1.0, 2.0])
    res = mm.simulate(rigid, pd, t0=t_end, t_final=t_end + 1.5, x0=np.concatenate([qf - e0, -de0]), **TIGHT)
    m0 = rigid.mass_matrix(qf)
    a = np.block(
        [[np.zeros((4, 4)), np.eye(4)], [-np.linalg.solve(m0, np.diag(kp_n)), -np.linalg.solve(m0, np.diag(kd_n))]]
    )
    worst = max(
        float(np.max(np.abs((qf - res.q[k]) - (scipy.linalg.expm(a * (t - t_end)) @ np.concatenate([e0, de0]))[:4])))
        for k, t in enumerate(res.t)
    )
    assert worst < 1e-3 * np.max(np.abs(e0))


# ------------------------------------------------------------------------------ (b) strain-rate damping
def test_strain_rate_design_gives_the_damping_ratio_of_the_single_mode_polynomial(case, task):
    """Each macro link's designed gain: the roots of det(M s^2 + C s + K) of its single-mode model,
    expanded by hand, (J mu - c^2) s^4 + (J d + kd mu - c g) s^3 + (J k + kd d + kp mu) s^2
    + (kd k + kp d) s + kp k, have the designed least damping ratio (to 1e-8)."""
    nominal = case[1]
    for ratio in (0.4, 0.6):
        ctl = StrainRateDamping(nominal, task, damping_ratio=ratio)
        assert ctl.links == {0: "link1", 1: "link2"}
        q0 = case[2].reference.configuration(0.0)
        for i, (j, link) in enumerate(ctl.links.items()):
            mode = nominal.elastic_slices[link].start
            m = nominal.mass_matrix(q0)
            big_j, c, mu = m[j, j], m[j, mode], m[mode, mode]
            k, d = nominal.stiffness_matrix[mode, mode], nominal.damping_matrix[mode, mode]
            kp, kd, g = ctl.model.kp[j], ctl.model.kd[j], ctl.modal_gains[i]
            poly = [
                big_j * mu - c * c,
                big_j * d + kd * mu - c * g,
                big_j * k + kd * d + kp * mu,
                kd * k + kp * d,
                kp * k,
            ]
            roots = np.roots(poly)
            assert np.all(roots.real < 0)
            assert _least_damping(roots) == pytest.approx(ratio, abs=1e-8)
            # g = the strain gain times the root curvature of the clamped-free mode normalised to
            # phi(L) = 1: phi''(0) = beta_1^2, beta_1 L = 1.8751040687 (L = 1 m)
            assert ctl.strain_gains[i] * 1.8751040687**2 == pytest.approx(g, rel=1e-6)


def test_strain_rate_damping_on_a_one_link_arm_is_the_plants_own_damping(write_urdf):
    """On a one-link arm the single-mode model is the arm: the eigenvalues of the plant's own
    linearisation under the controller (Plant.calc_diff, the controller's calc_diff) have the
    designed damping ratio, which the PD alone does not reach."""
    robot = _one_link(write_urdf)
    task = _rest_task(robot, kp=100.0, kd=20.0)  # a stiff joint servo: the mode rings at zeta ~ 0.2
    x0 = np.zeros(2 * robot.nq)
    pd_only = StrainRateDamping(robot, task, rate_gains=0.0)
    designed = StrainRateDamping(robot, task, damping_ratio=0.4)
    assert _least_damping(np.linalg.eigvals(_linearised(robot, pd_only, x0))) < 0.3
    poles = np.linalg.eigvals(_linearised(robot, designed, x0))
    assert np.all(poles.real < 0)
    assert _least_damping(poles) == pytest.approx(0.4, abs=1e-7)


def test_strain_rate_feedback_damps_the_paper_arm(case, task):
    """On the paper arm linearised at the start, the designed strain-rate feedback raises the
    least damping ratio of the closed loop above the PD's own (the physics, not the design model)."""
    nominal = case[1]
    x0 = task.start()
    pd_only = StrainRateDamping(nominal, task, rate_gains=0.0)
    damped = StrainRateDamping(nominal, task)
    z_pd = _least_damping(np.linalg.eigvals(_linearised(nominal, pd_only, x0)))
    z = _least_damping(np.linalg.eigvals(_linearised(nominal, damped, x0)))
    assert z > 2.0 * z_pd


# ------------------------------------------------------------------------------ (c) input shaping
def _oscillator(f_hz: float, zeta: float, u, t_end: float, knots: float) -> np.ndarray:
    """x'' = -2 zeta w x' - w^2 (x - u(t)), from rest at u(0); scipy's DOP853 at 1e-12; the
    state at ``t_end``."""
    w = 2 * math.pi * f_hz
    sol = solve_ivp(
        lambda t, y: [y[1], -2 * zeta * w * y[1] - w * w * (y[0] - u(t))],
        (0.0, t_end),
        [u(0.0), 0.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        max_step=knots,
    )
    return sol.y[:, -1]


def _amplitude(f_hz: float, zeta: float, y: np.ndarray, u_final: float, t: float) -> float:
    """The free oscillation's amplitude about u_final, times exp(zeta w t) (constant once free):
    R with x - u_f = R exp(-zeta w t) cos(w_d t + phi)."""
    w = 2 * math.pi * f_hz
    wd = w * math.sqrt(1 - zeta * zeta)
    r = y[0] - u_final
    return math.hypot(r, (y[1] + zeta * w * r) / wd) * math.exp(zeta * w * t)


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_shaped_reference_leaves_no_residual_vibration_in_its_mode(case, task, kind):
    """The macro joint 1's shaped reference drives a linear oscillator of the shaper's mode (the
    nominal's first locked mode at the start, as natural_frequencies gives it): after the shaped
    move its residual vibration is below 1e-6 of the unshaped move's."""
    nominal = case[1]
    shaped = ShapedComputedTorque(nominal, task, shaper=kind, modes=1)
    q0 = case[2].reference.configuration(0.0)
    f = float(nominal.natural_frequencies(q0)[0])
    assert shaped.frequencies_hz[0] == pytest.approx(f, rel=1e-10)
    z = float(shaped.damping_ratios[0])
    assert 0.005 < z < 0.05  # the links' 2 % modal damping, as the locked mode sees it
    t_end = task.motion_time + shaped.shaper.duration + 1.0
    ref = case[2].reference
    u_final = float(ref(t_end)[0][0])
    unshaped = _amplitude(f, z, _oscillator(f, z, lambda t: float(ref(t)[0][0]), t_end, 0.01), u_final, t_end)
    residual = _amplitude(
        f, z, _oscillator(f, z, lambda t: float(shaped.reference(t)[0][0]), t_end, 0.01), u_final, t_end
    )
    assert unshaped > 1e-3  # the unshaped move rings
    assert residual < 1e-6 * unshaped
    # the micro joints' reference is constant and left as it is
    np.testing.assert_array_equal(shaped.reference(1.0)[0][2:], ref(1.0)[0][2:])


def test_zv_zvd_impulses_and_residual_vibration():
    """Undamped: ZV is [1/2, 1/2] at [0, 1/(2 f)], ZVD [1/4, 1/2, 1/4] at [0, 1/(2 f), 1/f];
    off the design frequency by 10 % ZVD leaves less vibration than ZV, and the residual an
    oscillator integrated by scipy shows is Singer and Seering's V (to 1e-6)."""
    zv, zvd = zv_shaper(2.0, 0.0), zvd_shaper(2.0, 0.0)
    np.testing.assert_allclose(zv.amplitudes, [0.5, 0.5], rtol=1e-15)
    np.testing.assert_allclose(zv.times, [0.0, 0.25], rtol=1e-15)
    np.testing.assert_allclose(zvd.amplitudes, [0.25, 0.5, 0.25], rtol=1e-15)
    np.testing.assert_allclose(zvd.times, [0.0, 0.25, 0.5], rtol=1e-15)
    f, z = 1.0, 0.05
    shapers = {k: s(f, z) for k, s in (("zv", zv_shaper), ("zvd", zvd_shaper))}
    for s in shapers.values():
        assert residual_vibration(s, f, z) < 1e-14
    off = 1.1 * f
    assert residual_vibration(shapers["zvd"], off, z) < 0.3 * residual_vibration(shapers["zv"], off, z)
    # V measured: a smooth step (1 - cos) of 0.3 s, shaped, on an oscillator 10 % off the design
    step = lambda t: 0.0 if t <= 0 else 1.0 if t >= 0.3 else 0.5 * (1 - math.cos(math.pi * t / 0.3))  # noqa: E731
    for s in shapers.values():
        shaped = lambda t, s=s: sum(a * step(t - ti) for a, ti in zip(s.amplitudes, s.times, strict=True))  # noqa: E731
        t_end = 0.3 + s.duration + 0.5
        a_u = _amplitude(off, z, _oscillator(off, z, step, t_end, 0.005), 1.0, t_end)
        a_s = _amplitude(off, z, _oscillator(off, z, shaped, t_end, 0.005), 1.0, t_end)
        w = 2 * math.pi * off
        # V compares the amplitudes the same time after each move ends: exp(-zeta w t_k) a_s / a_u
        assert math.exp(-z * w * s.duration) * a_s / a_u == pytest.approx(residual_vibration(s, off, z), abs=1e-6)


# ------------------------------------------------------------------------------ (d) composite
@pytest.mark.parametrize("fast_damping", [0.5, 0.9])
def test_composite_fast_subsystem_has_the_designed_eigenvalues(case, task, fast_damping):
    """A_f - B_f F, with (SP2) rebuilt here from the nominal's M, K, D at the start
    (A_f = [[0, I], [-H22 K, -H22 D]], B_f = [0; (M^-1 B)_2 S_f], S_f the macro actuators), has
    the eigenvalues w_i (-zeta +- j sqrt(1 - zeta^2)), w_i^2 the eigenvalues of H22 K (to 1e-8)."""
    nominal = case[1]
    c = CompositeController(nominal, task, fast_damping=fast_damping)
    assert c.fast_actuators == [0, 1]
    q0 = case[2].reference.configuration(0.0)
    h = np.linalg.inv(nominal.mass_matrix(q0))
    e = slice(4, 6)
    k, d = nominal.stiffness_matrix[e, e], nominal.damping_matrix[e, e]
    a_f = np.block([[np.zeros((2, 2)), np.eye(2)], [-h[e, e] @ k, -h[e, e] @ d]])
    b_f = np.vstack([np.zeros((2, 2)), (h @ nominal.actuation_matrix)[e][:, [0, 1]]])
    w = np.sqrt(np.sort(np.linalg.eigvals(h[e, e] @ k).real))
    r = math.sqrt(1 - fast_damping**2)
    want = np.sort_complex(
        np.concatenate([wi * np.array([-fast_damping + 1j * r, -fast_damping - 1j * r]) for wi in w])
    )
    got = np.sort_complex(np.linalg.eigvals(a_f - b_f @ c.gain))
    np.testing.assert_allclose(got, want, rtol=1e-8)
    assert json.dumps(c.describe())


def test_composite_fast_gain_on_a_one_link_arm_is_the_closed_form(write_urdf):
    """One mode, one actuator: e'' = -h22 k e - h22 d e' + h21 u, u = -F1 e - F2 e' has
    s^2 + (h22 d + h21 F2) s + h22 k + h21 F1; keeping w^2 = h22 k and damping zeta gives
    F1 = 0 and F2 = (2 zeta w - h22 d) / h21."""
    robot = _one_link(write_urdf)
    task = _rest_task(robot, kp=4.0, kd=4.0)
    c = CompositeController(robot, task, fast_damping=0.7)
    h = np.linalg.inv(robot.mass_matrix(np.zeros(2)))
    k, d = robot.stiffness_matrix[1, 1], robot.damping_matrix[1, 1]
    w = math.sqrt(h[1, 1] * k)
    np.testing.assert_allclose(c.gain, [[0.0, (2 * 0.7 * w - h[1, 1] * d) / h[1, 0]]], atol=1e-9 * abs(c.gain).max())


# ------------------------------------------------------------------------------ (e) discrete LQR
def test_lqr_discretisation_and_riccati_solution_are_the_theorys(case, task):
    """At 250 Hz: Ad = expm(A T) and Bd = int_0^T expm(A s) ds B by quadrature (to 1e-9); the
    gain of a directly iterated Riccati recursion P <- Q + Ad^T P Ad - Ad^T P Bd (R + Bd^T P Bd)^-1
    Bd^T P Ad gives the same gain and closed-loop poles (to 1e-6), all inside the unit circle;
    A, B are eq. (1)'s by central differences of Plant.calc."""
    nominal = case[1]
    lqr = DiscreteLQR(nominal, task, rate_hz=250.0)
    assert lqr.rate_hz == 250.0 and lqr.kind == "lqr"
    t = 1.0 / 250.0
    np.testing.assert_allclose(lqr.ad, scipy.linalg.expm(lqr.a * t), rtol=1e-9, atol=1e-12)
    bd, _ = quad_vec(lambda s: scipy.linalg.expm(lqr.a * s) @ lqr.b, 0.0, t, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(lqr.bd, bd, rtol=1e-9, atol=1e-14)
    plant = Plant(nominal)
    data = plant.create_data()
    x0, tau0 = lqr.x0, lqr.tau0
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = 1e-6
        col = (plant.calc(data, x0 + dx, tau0).copy() - plant.calc(data, x0 - dx, tau0).copy()) / 2e-6
        np.testing.assert_allclose(lqr.a[:, i], col, rtol=1e-5, atol=1e-4)
    q, r, ad = lqr.q_weight, lqr.r_weight, lqr.ad
    p = q.copy()
    for _ in range(200_000):
        g = np.linalg.solve(r + lqr.bd.T @ p @ lqr.bd, lqr.bd.T @ p @ ad)
        new = q + ad.T @ p @ ad - ad.T @ p @ lqr.bd @ g
        if np.max(np.abs(new - p)) <= 1e-13 * np.max(np.abs(new)):
            p = new
            break
        p = new
    else:
        pytest.fail("the Riccati recursion did not converge")
    k_it = np.linalg.solve(r + lqr.bd.T @ p @ lqr.bd, lqr.bd.T @ p @ ad)
    np.testing.assert_allclose(lqr.gain, k_it, rtol=1e-6, atol=1e-6 * np.abs(k_it).max())
    got = np.sort_complex(np.linalg.eigvals(ad - lqr.bd @ lqr.gain))
    np.testing.assert_allclose(got, np.sort_complex(np.linalg.eigvals(ad - lqr.bd @ k_it)), atol=1e-6)
    assert np.max(np.abs(got)) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(ad))) >= 1.0 - 1e-12  # the open loop is not (a free rigid arm)


# ------------------------------------------------------------------------------ all: on fig3a's plant
@pytest.mark.parametrize("kind", list(BASELINES))
def test_each_baseline_moves_fig3a_along_the_start_of_its_path(case, task, kind):
    """simulate(plant, baseline, t_final=0.5) of fig3a's plant (13 kg payload, 10 kg in the
    model) from rest at the reference's start: no error, and the end-effector has moved along the
    arc (polar angle up from 0 but not beyond twice the path's, within 5 cm of its radius)."""
    plant, nominal, paper = case
    ctl = build_baseline(kind, nominal, task, plant=plant)
    assert ctl.kind == kind
    json.dumps(ctl.describe())
    res = mm.simulate(plant, ctl, t_final=0.5, x0=task.start())
    assert res.metadata["controller_kind"] == kind
    ee = plant.end_effector_position(res.q[-1])
    angle, radius = math.atan2(ee[1], ee[0]), math.hypot(ee[0], ee[1])
    path = paper.path
    wanted = math.atan2(path.position(0.5)[1], path.position(0.5)[0])
    assert 0.002 < angle < 2 * wanted
    assert abs(radius - path.radius) < 0.05


def test_baselines_read_a_plant_of_another_structure(case, task):
    """Built on the 1-mode model, read on the converged plant (2 clamped-mass modes per link,
    measured by tip deflection and slope): torques from the nominal coordinates T x, and
    d tau / d x through blockdiag(T, T), as forward differences of calc show (to 1e-6)."""
    plant, nominal, paper = case
    converged = plant.converged()
    bl = baselines_for(paper, ("damping", "lqr", "computed-torque"), plant=converged)
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [task.start()[:4], 1e-3 * rng.standard_normal(converged.nq - 4), 0.1 * rng.standard_normal(converged.nq)]
    )
    for kind, ctl in bl.items():
        t_map = ctl.coordinate_map
        assert t_map is not None and t_map.shape == (nominal.nq, converged.nq), kind
        on_nominal = build_baseline(kind, nominal, task)
        xn = np.concatenate([t_map @ x[: converged.nq], t_map @ x[converged.nq :]])
        data = ctl.create_data()
        np.testing.assert_allclose(
            ctl.calc(data, 0.3, x), on_nominal.calc(on_nominal.create_data(), 0.3, xn), rtol=1e-12
        )
        jac = ctl.calc_diff(data, 0.3, x).copy()
        base = ctl.calc(data, 0.3, x).copy()
        for i in range(x.size):
            dx = np.zeros_like(x)
            dx[i] = 1e-7
            col = (ctl.calc(data, 0.3, x + dx) - base) / 1e-7
            np.testing.assert_allclose(jac[:, i], col, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(jac).max()))


# ------------------------------------------------------------------------------ errors and registry
def test_one_line_errors_name_the_bad_setting(case, task):
    nominal = case[1]
    with pytest.raises(mm.ControlError, match=r"unknown baseline 'bang-bang'; valid: pd, computed-torque"):
        build_baseline("bang-bang", nominal, task)
    with pytest.raises(mm.ControlError, match=r"rate_hz must be a finite number > 0 \[Hz\], got 0"):
        DiscreteLQR(nominal, task, rate_hz=0)
    with pytest.raises(mm.ControlError, match=r"damping_ratio must lie in \(0, 1\), got 1.5"):
        StrainRateDamping(nominal, task, damping_ratio=1.5)
    with pytest.raises(mm.ControlError, match=r"link 'link1': strain-rate feedback cannot damp the mode to 0.95"):
        StrainRateDamping(nominal, task, damping_ratio=0.95)
    with pytest.raises(
        mm.ControlError, match=r"rate_gains must be one or 2 finite numbers \[N m\^2 s\] .*joint1, joint2"
    ):
        StrainRateDamping(nominal, task, rate_gains=[1.0, 2.0, 3.0])
    with pytest.raises(mm.ControlError, match=r"unknown shaper 'zvdd'; valid: zv, zvd"):
        ShapedComputedTorque(nominal, task, shaper="zvdd")
    with pytest.raises(mm.ControlError, match=r"the joint gain kp must be finite and > 0 \[1/s\^2\]"):
        joint_gains([1.0, -1.0, 1.0, 1.0], 1.0, 4)
    with pytest.raises(mm.ControlError, match=r"fast_actuators: joint9 is not an actuator; the actuators are joint1"):
        CompositeController(nominal, task, fast_actuators=["joint9"])
    with pytest.raises(mm.ControlError, match=r"baseline 'pd': unknown setting\(s\) shaper; valid: \(none\)"):
        build_baseline("pd", nominal, task, shaper="zv")
    with pytest.raises(mm.ControlError, match=r"baseline 'shaped': unknown setting\(s\) zeta; valid: shaper, modes"):
        build_baseline("shaped", nominal, task, zeta=0.1)
    with pytest.raises(mm.ControlError, match=r"a shaper's frequency must be finite and > 0 \[Hz\], got -1"):
        zv_shaper(-1.0, 0.0)


def test_the_registry_names_each_kind_once():
    kinds = {cls.kind for cls in BASELINES.values()}
    assert kinds == set(BASELINES)
    for kind, cls in BASELINES.items():
        assert CONTROLLERS[kind] is cls


def test_baselines_pickle_for_a_worker_process(case, task):
    """A pickled baseline (sent to a Dask worker) gives the same torques once unpickled."""
    plant, _, paper = case
    x = task.start() + 0.01
    for kind, ctl in baselines_for(paper, plant=plant).items():
        want = ctl.calc(ctl.create_data(), 0.4, x).copy()
        back = pickle.loads(pickle.dumps(ctl))
        np.testing.assert_array_equal(back.calc(back.create_data(), 0.4, x), want, err_msg=kind)
