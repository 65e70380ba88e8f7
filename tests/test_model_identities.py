"""Identities the model must satisfy whatever its parameters: the rigid limit equals Pinocchio's
rigid model of the same URDF, M is symmetric positive definite, free undamped motion conserves
energy, the end-effector Jacobian and Jdot q' agree with finite differences, and the expanded
URDF is a valid URDF for Pinocchio and yourdfpy.

References are computed here: Pinocchio models built directly from the URDF text, finite
differences, and the exact modal stiffness from the test's own mode shapes (tests/conftest.py).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from conftest import PAPER_GRAVITY, PAPER_URDF, cantilever_modal_matrices
from scipy.integrate import solve_ivp

import micromacro as mm

N_RIGID = 4  # joints of the paper robot
MODE_CASES = [(1, "clamped-free"), (2, "clamped-free"), (3, "clamped-free")]
MODE_CASES += [(1, "clamped-mass"), (2, "clamped-mass"), (3, "clamped-mass")]


def _random_state(robot: mm.FlexibleRobot, rng: np.random.Generator, elastic: float = 0.02):
    """Joint angles in [-pi, pi], rates ~ N(0, 1); modal amplitudes / rates of size ``elastic``."""
    q = np.concatenate([rng.uniform(-np.pi, np.pi, robot.n_rigid), rng.normal(0.0, elastic, robot.n_elastic)])
    v = np.concatenate([rng.normal(0.0, 1.0, robot.n_rigid), rng.normal(0.0, 10 * elastic, robot.n_elastic)])
    return q, v


def _symmetrised(m: np.ndarray) -> np.ndarray:
    """Pinocchio's CRBA fills the upper triangle; make the full matrix from it."""
    return np.triu(m) + np.triu(m, 1).T


# ---------------------------------------------------------------- 3. rigid limit
RIGID_EI = 1e9  # [N m^2] on both flexible links
TOL_RIGID_ZERO = 1e-10  # relative, elastic coordinates exactly zero: the segments sum to the link
TOL_RIGID_STATIC = 1e-6  # relative, elastic coordinates at their (tiny) static deflection


@pytest.mark.parametrize(("modes", "shape"), [(1, "clamped-free"), (2, "clamped-mass")])
def test_rigid_limit_matches_pinocchio_rigid_model(modes, shape):
    """With EI = 1e9 the rigid-coordinate blocks of M and h equal those of Pinocchio's own rigid
    model of the same URDF file (pinocchio.buildModelFromUrdf, gravity (0, -9.81, 0)): to 1e-10
    with zero deflection and to 1e-6 with the elastic coordinates at static equilibrium (elastic
    velocities zero), at six random configurations."""
    robot = mm.load_robot(PAPER_URDF, modes=modes, shape=shape).with_parameters(
        EI={"link1": RIGID_EI, "link2": RIGID_EI}
    )
    rigid = pin.buildModelFromUrdf(str(PAPER_URDF))
    rigid.gravity.linear = PAPER_GRAVITY
    data = rigid.createData()
    assert list(rigid.names)[1:] == robot.rigid_joints
    assert robot.model.gravity.linear == pytest.approx(PAPER_GRAVITY)
    rng = np.random.default_rng(20240601)
    r = slice(0, N_RIGID)
    for _ in range(6):
        theta, w = rng.uniform(-np.pi, np.pi, N_RIGID), rng.normal(0.0, 1.5, N_RIGID)
        m_ref = _symmetrised(pin.crba(rigid, data, theta).copy())
        h_ref = pin.rnea(rigid, data, theta, w, np.zeros(N_RIGID)).copy()
        v = np.concatenate([w, np.zeros(robot.n_elastic)])
        q0 = np.concatenate([theta, np.zeros(robot.n_elastic)])
        q_static = robot.static_equilibrium(q0)
        assert 0 < np.abs(q_static[robot.elastic_index]).max() < 1e-6  # [m] nearly rigid
        for q, tol in ((q0, TOL_RIGID_ZERO), (q_static, TOL_RIGID_STATIC)):
            m, h = robot.mass_matrix(q), robot.nonlinear_effects(q, v)
            np.testing.assert_allclose(m[r, r], m_ref, rtol=0, atol=tol * np.abs(m_ref).max())
            np.testing.assert_allclose(h[r], h_ref, rtol=0, atol=tol * np.abs(h_ref).max())


# ---------------------------------------------------------------- 4. M symmetric positive definite
@pytest.mark.parametrize(("modes", "shape"), MODE_CASES)
def test_mass_matrix_symmetric_positive_definite(modes, shape):
    """M(q) is symmetric (to 1e-12 relative) and positive definite (Cholesky succeeds, smallest
    eigenvalue > 1e-9 times the largest) at eight seeded random configurations, and equals the
    projected Pinocchio CRBA P^T M_full P of the expanded model."""
    robot = mm.load_robot(PAPER_URDF, modes=modes, shape=shape)
    rng = np.random.default_rng(1000 + 10 * modes + len(shape))
    p = robot.projection
    data = robot.model.createData()
    for _ in range(8):
        q, _ = _random_state(robot, rng)
        m = robot.mass_matrix(q)
        assert m.shape == (robot.nq, robot.nq)
        scale = np.abs(m).max()
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-12 * scale)
        np.linalg.cholesky(m)
        eig = np.linalg.eigvalsh(0.5 * (m + m.T))
        assert eig[0] > 1e-9 * eig[-1], eig
        m_full = _symmetrised(pin.crba(robot.model, data, p @ q).copy())
        np.testing.assert_allclose(m, p.T @ m_full @ p, rtol=0, atol=1e-12 * scale)


# ---------------------------------------------------------------- 5. energy conservation
TOL_ENERGY_DRIFT = 1e-6  # relative to the largest kinetic energy along the motion
TOL_ENERGY_AGREE = 1e-9  # library energy vs independent energy, relative


@pytest.mark.slow
def test_free_undamped_motion_conserves_energy():
    """Undamped free motion of the paper robot under gravity, q'' = solve(M, -h), integrated
    10 s with DOP853 (rtol 1e-11, atol 1e-12) from a non-equilibrium state: the energy drifts by
    less than 1e-6 of the largest kinetic energy (observed about 1e-10). The energy is checked
    both with robot.energy and with an independent computation: Pinocchio's kinetic and
    potential energy of a model built from robot.expanded_urdf(mimic=False) at P q, P q', plus
    e^T K e / 2 with K = EI int phi'' phi'' dx from the test's own mode shapes."""
    robot = mm.load_robot(PAPER_URDF).with_parameters(damping={"link1": 0.0, "link2": 0.0})
    assert not robot.damping_matrix.any()
    n = robot.nq

    model = pin.buildModelFromXML(robot.expanded_urdf(mimic=False))
    model.gravity.linear = PAPER_GRAVITY
    data = model.createData()
    assert list(model.names) == list(robot.model.names)
    k_elastic = np.diag([cantilever_modal_matrices(1, 1.0, 10.0, ei)[1][0, 0] for ei in (1120.0, 560.0)])
    p = robot.projection

    def independent(q, v):
        kinetic = pin.computeKineticEnergy(model, data, p @ q, p @ v)
        potential = pin.computePotentialEnergy(model, data, p @ q)
        e = q[robot.elastic_index]
        return kinetic, kinetic + potential + 0.5 * e @ k_elastic @ e

    def rhs(_t, x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, np.linalg.solve(robot.mass_matrix(q), -robot.nonlinear_effects(q, v))])

    q0 = np.array([0.3, -0.5, 0.8, 0.2, 0.02, -0.015])  # away from equilibrium, beams deflected
    v0 = np.array([0.2, -0.3, 0.5, 1.0, 0.0, 0.1])
    sol = solve_ivp(
        rhs,
        (0.0, 10.0),
        np.concatenate([q0, v0]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        t_eval=np.linspace(0.0, 10.0, 101),
    )
    assert sol.status == 0
    lib = np.array([robot.energy(x[:n], x[n:]) for x in sol.y.T])
    kin, ind = np.array([independent(x[:n], x[n:]) for x in sol.y.T]).T
    scale = kin.max()
    assert scale > 1.0  # [J] a real motion
    assert np.ptp(sol.y[N_RIGID:n], axis=1).min() > 0.01  # the beams vibrate
    np.testing.assert_allclose(lib, ind, rtol=0, atol=TOL_ENERGY_AGREE * scale)
    drift_lib = np.abs(lib - lib[0]).max() / scale
    drift_ind = np.abs(ind - ind[0]).max() / scale
    print(f"\nmax kinetic energy {scale:.4g} J, relative drift {drift_lib:.3e} (robot.energy), {drift_ind:.3e}")
    assert drift_lib < TOL_ENERGY_DRIFT
    assert drift_ind < TOL_ENERGY_DRIFT


# ---------------------------------------------------------------- 6. Jacobian and Jdot q'
TOL_JAC = 1e-7  # relative to max |J|, central differences with step 1e-6
TOL_JDOT = 1e-6  # relative to |Jdot q'|


@pytest.mark.parametrize(("modes", "shape"), [(1, "clamped-free"), (2, "clamped-mass"), (3, "clamped-free")])
@pytest.mark.parametrize("frame", [None, "motor3", "link1__seg3"])
def test_jacobian_and_bias_acceleration_match_finite_differences(modes, shape, frame):
    """At five random states: J against central differences of end_effector_position (step 1e-6,
    1e-7 relative); Jdot q' (end_effector_bias_acceleration) against (a) the central difference
    of J(q + t q') q' (t = 1e-5), (b) the end-effector velocity along the trajectory
    q(t) = q + q' t + a t^2 / 2: d/dt (J q') = J a + Jdot q' (t = 1e-5), and (c) the second
    difference of the position along q + t q' (t = 3e-4), all to 1e-6 relative (observed < 5e-8,
    (c) being the least accurate)."""
    robot = mm.load_robot(PAPER_URDF, modes=modes, shape=shape)
    rng = np.random.default_rng(7 + modes)

    def pos(q):
        return robot.end_effector_position(q, frame)

    def jac(q):
        return robot.end_effector_jacobian(q, frame)

    for _ in range(5):
        q, v = _random_state(robot, rng, elastic=0.03)
        a = rng.normal(0.0, 1.0, robot.nq)
        j = jac(q)
        step = 1e-6
        j_fd = np.column_stack([(pos(q + step * e) - pos(q - step * e)) / (2 * step) for e in np.eye(robot.nq)])
        np.testing.assert_allclose(j, j_fd, rtol=0, atol=TOL_JAC * np.abs(j).max())

        bias = robot.end_effector_bias_acceleration(q, v, frame)
        scale = np.linalg.norm(bias)
        assert scale > 1e-3
        t = 1e-5
        fd_a = (jac(q + t * v) @ v - jac(q - t * v) @ v) / (2 * t)

        xdot = [jac(q + v * s + 0.5 * a * s**2) @ (v + a * s) for s in (t, -t)]  # along q(s)
        fd_b = (xdot[0] - xdot[1]) / (2 * t) - j @ a
        t2 = 3e-4
        fd_c = (pos(q + t2 * v) - 2 * pos(q) + pos(q - t2 * v)) / t2**2
        for fd in (fd_a, fd_b, fd_c):
            assert np.linalg.norm(bias - fd) < TOL_JDOT * scale, (bias, fd)


# ---------------------------------------------------------------- expanded URDF is a valid URDF
def _fk_yourdfpy(urdf: yourdfpy.URDF, joint_values: dict[str, float], frame: str) -> np.ndarray:
    urdf.update_cfg(np.array([joint_values[name] for name in urdf.actuated_joint_names]))
    return urdf.get_transform(frame)[:3, 3]


@pytest.mark.parametrize(("modes", "shape"), [(1, "clamped-free"), (2, "clamped-mass")])
def test_expanded_urdf_is_valid_urdf(tmp_path, modes, shape):
    """robot.expanded_urdf() (what ``micromacro expand`` writes) loads with
    pinocchio.buildModelFromXML (same joints as the robot's model; with mimic=True, one
    coordinate per rigid joint and mode when the projection is a mimic) and with yourdfpy (valid,
    and its forward kinematics of the end-effector, driven by the joint values that the file
    itself gives through <mimic> or <flexible_projection>, equals robot.end_effector_position to
    1e-9 m). The source URDF with its <flexible> and <gravity> elements also loads in both."""
    robot = mm.load_robot(PAPER_URDF, modes=modes, shape=shape)
    text = robot.expanded_urdf()
    path = tmp_path / "expanded.urdf"
    path.write_text(text)

    model = pin.buildModelFromXML(text)
    assert list(model.names) == list(robot.model.names)
    assert model.nq == robot.model.nq
    if modes == 1:
        assert pin.buildModelFromXML(text, True).nq == robot.nq  # mimic joints: P has rank nq

    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    assert urdf.validate()
    root = ET.fromstring(text)
    rng = np.random.default_rng(99)
    for _ in range(3):
        q, _ = _random_state(robot, rng, elastic=0.05)
        values = dict(zip(robot.rigid_joints, q[: robot.n_rigid], strict=True))
        for note in root.findall("flexible_projection"):
            link = note.get("link")
            e = q[robot.elastic_slices[link]]
            if note.get("coordinate") is not None:  # one mode: the lead joint, the rest mimic it
                values[f"{link}__flex0"] = float(note.get("lead_joint_per_unit_amplitude")) * e[0]
            else:
                joints = note.get("joints").split()
                t = np.array([float(x) for x in note.text.split()]).reshape(len(joints), len(e))
                values.update(zip(joints, t @ e, strict=True))
        assert set(urdf.actuated_joint_names) <= set(values)
        np.testing.assert_allclose(
            _fk_yourdfpy(urdf, values, "end_effector"), robot.end_effector_position(q), atol=1e-9
        )

    source = pin.buildModelFromXML(PAPER_URDF.read_text())
    assert source.nq == N_RIGID
    assert yourdfpy.URDF.load(str(PAPER_URDF), load_meshes=False, build_collision_scene_graph=False).validate()


# ---------------------------------------------------------------- static sag
@pytest.mark.parametrize(("modes", "shape"), [(1, "clamped-free"), (3, "clamped-mass")])
def test_static_equilibrium_balances_gravity(modes, shape):
    """The sag solves K e + g_e(theta, e) = 0 (residual from the public gravity_vector, to 1e-10 N),
    leaves the joint angles alone, and a warm start from a perturbed sag finds the same one."""
    robot = mm.load_robot(PAPER_URDF, modes=modes, shape=shape)
    rng = np.random.default_rng(7)
    s = robot.elastic_index
    for _ in range(4):
        q0 = np.concatenate([rng.uniform(-np.pi, np.pi, robot.n_rigid), np.zeros(robot.n_elastic)])
        q = robot.static_equilibrium(q0)
        residual = robot.stiffness_matrix[s, s] @ q[s] + robot.gravity_vector(q)[s]
        assert np.abs(residual).max() < 1e-10 * max(1.0, np.abs(robot.gravity_vector(q)).max())  # [N]
        np.testing.assert_array_equal(q[: robot.n_rigid], q0[: robot.n_rigid])
        start = q.copy()
        start[s] *= 1.0 + rng.uniform(-0.2, 0.2, robot.n_elastic)
        np.testing.assert_allclose(robot.static_equilibrium(start, warm=True), q, rtol=0, atol=1e-9)  # [m]


# ---------------------------------------------------------------- workspaces and threads
THREAD_CALLS = 200  # states queried per thread and round
THREAD_ROUNDS = 3  # concurrent rounds (with a shared Data, one round caught the race in 8 runs of 10)


def _queries(robot: mm.FlexibleRobot, states: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """Per state: M(q), the end-effector position and Jdot q' (two passes each) and one
    dynamics_terms pass (M, h, position, Jacobian, Jdot q') flattened."""
    out = []
    for q, v in states:
        out.append(robot.mass_matrix(q))
        out.append(robot.end_effector_position(q))
        out.append(robot.end_effector_bias_acceleration(q, v))
        out.append(np.concatenate([np.ravel(a) for a in robot.dynamics_terms(q, v)]))
    return out


def test_one_robot_queried_from_two_threads_gives_the_serial_numbers():
    """Two threads query one robot at the same time, in three rounds, each at its own 200 seeded
    states (the interpreter switching threads every microsecond, so the Pinocchio passes of the
    two threads interleave): every M(q), end-effector position, Jdot q' and dynamics_terms(q, q')
    equals, bit for bit, the serial result at that state. (With one Pinocchio Data shared by the
    threads, as before the workspace split, this test failed in 10 runs out of 10.)"""
    import sys
    import threading

    robot = mm.load_robot(PAPER_URDF)
    rng = np.random.default_rng(4242)
    states = [[_random_state(robot, rng, elastic=0.05) for _ in range(THREAD_CALLS)] for _ in range(2)]
    serial = [_queries(robot, s) for s in states]
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # [s] switch threads as often as the interpreter can
    try:
        for _ in range(THREAD_ROUNDS):
            results: list[list[np.ndarray] | None] = [None, None]
            errors: list[BaseException] = []
            barrier = threading.Barrier(2)

            def work(i: int, results=results, errors=errors, barrier=barrier) -> None:
                try:
                    barrier.wait()
                    results[i] = _queries(robot, states[i])
                except BaseException as e:  # reported below, in the test's thread
                    errors.append(e)

            threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert not errors, errors
            for got, want in zip(results, serial, strict=True):
                assert got is not None and len(got) == 4 * THREAD_CALLS
                for a, b in zip(got, want, strict=True):
                    np.testing.assert_array_equal(a, b)
    finally:
        sys.setswitchinterval(old)
    assert not np.array_equal(serial[0][0], serial[1][0])  # the two threads did ask different things


def test_workspaces_are_independent():
    """robot.workspace() gives a new Pinocchio Data each call: forward kinematics at q1 in one and
    at q2 in another leave each with its own end-effector placement (the robot's own queries,
    on the calling thread's workspace, change neither), and the zero buffer is zeros (nv,),
    read-only."""
    robot = mm.load_robot(PAPER_URDF)
    ws1, ws2 = robot.workspace(), robot.workspace()
    assert ws1.data is not ws2.data and ws1.model is robot.model
    np.testing.assert_array_equal(ws1.zero, np.zeros(robot.model.nv))
    with pytest.raises(ValueError, match="read-only"):
        ws1.zero[0] = 1.0
    rng = np.random.default_rng(5)
    (q1, _), (q2, _) = _random_state(robot, rng), _random_state(robot, rng)
    fid = robot.end_effector_frame_id
    pin.framesForwardKinematics(ws1.model, ws1.data, robot.full_configuration(q1))
    pin.framesForwardKinematics(ws2.model, ws2.data, robot.full_configuration(q2))
    p1, p2 = robot.end_effector_position(q1), robot.end_effector_position(q2)
    assert np.linalg.norm(p1 - p2) > 1e-3  # [m] distinct placements
    np.testing.assert_allclose(ws1.data.oMf[fid].translation, p1, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ws2.data.oMf[fid].translation, p2, rtol=0, atol=1e-14)


def test_each_thread_has_its_own_query_workspace():
    """The deprecated robot.data is the calling thread's workspace: another thread gets another
    Data, and the same thread the same one."""
    import threading

    robot = mm.load_robot(PAPER_URDF)
    with pytest.warns(DeprecationWarning, match=r"robot\.workspace\(\)"):
        mine, again = robot.data, robot.data
    theirs = []

    def other() -> None:
        with pytest.warns(DeprecationWarning):
            theirs.append(robot.data)

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert mine is again and len(theirs) == 1 and theirs[0] is not mine


def test_rigid_is_built_once_even_when_two_threads_ask_at_once():
    import threading

    robot = mm.load_robot(PAPER_URDF)
    barrier = threading.Barrier(2)
    got: list[mm.FlexibleRobot] = []

    def ask() -> None:
        barrier.wait()
        got.append(robot.rigid())

    threads = [threading.Thread(target=ask) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 2 and got[0] is got[1] is robot.rigid()
    assert got[0].n_elastic == 0 and got[0].rigid_joints == robot.rigid_joints
