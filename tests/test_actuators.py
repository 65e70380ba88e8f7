"""Rotor inertia (``armature``) of the actuated joints, and the closed loop's poles.

References are independent of the library's own passes: the closed-form frequency of a rigid
pendulum, Pinocchio models built here without armature (plus the rotor's own 1/2 J_m w^2), the
M of the same robot without armature, and the closed loop linearised through the public API
(:meth:`ClosedLoop.reference_rhs`: the controller's ``torques`` and the plant's ``mass_matrix``
and ``nonlinear_effects``, not the compiled kernels) by central differences written here.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_GRAVITY, PAPER_URDF, cantilever_urdf
from scipy.integrate import solve_ivp

import micromacro as mm
from micromacro.control.controller import ConstraintController
from micromacro.exceptions import LinkNotFound, ParameterError, ScenarioError, StateError, URDFError
from micromacro.results.schema import describe_robot, robot_from_description
from micromacro.simulation import ClosedLoop, closed_loop_poles, initial_state
from micromacro.studies.scenarios import Scenario

J_M = 0.05  # [kg m^2] a rotor inertia reflected to the joint side
MACRO_ARMATURE = {"joint1": 0.5, "joint2": 0.5}  # [kg m^2] on the macro joints of the paper robot


def _pendulum_urdf(mass: float, length: float, inertia: float, actuator: str = "") -> str:
    """One revolute joint ``pivot`` about y; a body of ``mass`` [kg] whose centre of mass hangs
    ``length`` [m] below the pivot (gravity -z), rotary inertia ``inertia`` [kg m^2] about it."""
    return f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <joint name="pivot" type="revolute">
    <parent link="base"/><child link="bob"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="10"/>
  </joint>
  <link name="bob">
    <inertial><origin xyz="0 0 {-length!r}" rpy="0 0 0"/><mass value="{mass!r}"/>
      <inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="{inertia!r}"/></inertial>
  </link>{actuator}
</robot>
"""


# ---------------------------------------------------------------- 1. the model
def test_armature_adds_exactly_to_its_diagonal_entry():
    """With J_m on joint2 of the flexible paper robot, M(q) grows by J_m at (joint2, joint2) and
    nowhere else (to 1e-12 of M's scale) at random states; h(q, q') is unchanged (the rotor
    inertia only multiplies q''), the segment joints of the expanded model keep zero armature."""
    base = mm.load_robot(PAPER_URDF)
    robot = mm.load_robot(PAPER_URDF, armature={"joint2": J_M})
    j = robot.rigid_joints.index("joint2")
    expected = np.zeros((robot.nq, robot.nq))
    expected[j, j] = J_M
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.concatenate([rng.uniform(-np.pi, np.pi, 4), rng.normal(0.0, 0.02, robot.n_elastic)])
        v = rng.normal(0.0, 1.0, robot.nq)
        m0 = base.mass_matrix(q)
        scale = np.abs(m0).max()
        np.testing.assert_allclose(robot.mass_matrix(q) - m0, expected, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(robot.nonlinear_effects(q, v), base.nonlinear_effects(q, v), rtol=1e-12, atol=1e-9)
    arm = np.asarray(robot.model.armature)
    joint2 = robot.model.idx_vs[robot.model.getJointId("joint2")]
    assert arm[joint2] == J_M
    assert np.count_nonzero(arm) == 1  # the virtual segment joints keep 0
    assert dict(robot.armature) == {"joint1": 0.0, "joint2": J_M, "joint3": 0.0, "joint4": 0.0}


def test_pendulum_frequency_with_armature(write_urdf):
    """A rigid pendulum (mass m, centre of mass l below the pivot, inertia I_c about it) with a
    rotor inertia J_m: small oscillations at w = sqrt(m g l / (I_c + m l^2 + J_m)). Checked two
    ways to 1e-9: from M and the gravity stiffness (central difference of the gravity vector),
    and from Pinocchio's ABA on the robot's model (q'' = -w^2 q at a small angle, zero torque),
    which shows that ABA accounts for the armature; RNEA at that q'' returns zero torque."""
    m, length, i_c, g = 2.0, 0.7, 0.03, 9.81
    for where in ("urdf", "argument"):
        element = f'\n  <actuator joint="pivot" rotor_inertia="{J_M!r}"/>' if where == "urdf" else ""
        path = write_urdf(_pendulum_urdf(m, length, i_c, element))
        robot = mm.load_robot(path, armature=None if where == "urdf" else {"pivot": J_M})
        exact = math.sqrt(m * g * length / (i_c + m * length**2 + J_M))
        h = 1e-6
        stiffness = (robot.gravity_vector(np.array([h]))[0] - robot.gravity_vector(np.array([-h]))[0]) / (2 * h)
        w_model = math.sqrt(stiffness / robot.mass_matrix(robot.neutral())[0, 0])
        assert w_model == pytest.approx(exact, rel=1e-9)
        q = np.array([1e-5])
        data = robot.model.createData()
        qdd = pin.aba(robot.model, data, q, np.zeros(1), np.zeros(1))
        assert -qdd[0] / q[0] == pytest.approx(exact**2, rel=1e-9)
        assert abs(pin.rnea(robot.model, data, q, np.zeros(1), qdd)[0]) < 1e-14
        no_rotor = math.sqrt(m * g * length / (i_c + m * length**2))
        assert w_model < no_rotor * (1 - 1e-3)  # the armature is really there


def test_free_undamped_motion_with_armature_conserves_energy():
    """Undamped free motion of the flexible paper robot under gravity with rotor inertias on all
    four joints, q'' = solve(M, -h), 2 s with DOP853 (rtol 1e-11, atol 1e-12): the energy drifts
    by less than 1e-6 of the largest kinetic energy (observed ~1e-11). The energy is also
    computed independently: Pinocchio's kinetic and potential energy of a model built without
    armature, plus sum 1/2 J_m theta'^2, plus 1/2 e^T K e; it agrees with robot.energy to 1e-9."""
    arm = {"joint1": 3.0, "joint2": 2.0, "joint3": 0.05, "joint4": 0.01}
    robot = mm.load_robot(PAPER_URDF, armature=arm).with_parameters(damping={"link1": 0.0, "link2": 0.0})
    assert not robot.damping_matrix.any()
    n = robot.nq
    model = pin.buildModelFromXML(robot.expanded_urdf(mimic=False))
    model.gravity.linear = PAPER_GRAVITY
    assert not np.any(model.armature)
    data = model.createData()
    p = robot.projection
    j_m = np.array([arm[name] for name in robot.rigid_joints])
    k = robot.stiffness_matrix

    def independent(q, v):
        kinetic = pin.computeKineticEnergy(model, data, p @ q, p @ v) + 0.5 * j_m @ v[:4] ** 2
        return kinetic, kinetic + pin.computePotentialEnergy(model, data, p @ q) + 0.5 * q @ k @ q

    def rhs(_t, x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, np.linalg.solve(robot.mass_matrix(q), -robot.nonlinear_effects(q, v))])

    x0 = np.array([0.3, -0.5, 0.8, 0.2, 0.02, -0.015, 0.2, -0.3, 0.5, 1.0, 0.0, 0.1])
    sol = solve_ivp(rhs, (0.0, 2.0), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=np.linspace(0, 2, 41))
    assert sol.status == 0
    lib = np.array([robot.energy(x[:n], x[n:]) for x in sol.y.T])
    kin, ind = np.array([independent(x[:n], x[n:]) for x in sol.y.T]).T
    scale = kin.max()
    assert scale > 1.0  # [J] a real motion
    rotor = max(0.5 * j_m @ x[n : n + 4] ** 2 for x in sol.y.T)
    assert rotor > 1e-2 * scale  # the rotors carry a real share of the energy
    np.testing.assert_allclose(lib, ind, rtol=0, atol=1e-9 * scale)
    assert np.abs(lib - lib[0]).max() / scale < 1e-6


def test_armature_is_rebuilt_from_options_pickles_and_carries_to_rigid():
    """robot.options records the armature; robot_from_description rebuilds the same M (from the
    saved URDF text); a pickled copy and with_actuation keep it; rigid() (the macro law's model)
    carries it; with_parameters merges a new armature into the old one."""
    import pickle

    robot = mm.load_robot(PAPER_URDF, armature={"joint1": 0.2})
    assert robot.options["armature"] == {"joint1": 0.2}
    q = np.array([0.3, -0.5, 0.8, 0.2, 0.02, -0.015])
    m = robot.mass_matrix(q)
    for copy in (
        robot_from_description(describe_robot(robot)),
        pickle.loads(pickle.dumps(robot)),
        robot.with_actuation(robot.actuation_matrix),
    ):
        np.testing.assert_array_equal(copy.mass_matrix(q), m)
    rigid = robot.rigid()
    assert rigid.armature["joint1"] == 0.2
    m_rigid = rigid.mass_matrix(q[:4])
    assert m_rigid[0, 0] - mm.load_robot(PAPER_URDF, rigid=True).mass_matrix(q[:4])[0, 0] == pytest.approx(0.2)
    both = robot.with_parameters(armature={"joint2": 0.1})
    assert dict(both.armature) == {"joint1": 0.2, "joint2": 0.1, "joint3": 0.0, "joint4": 0.0}
    assert not mm.load_robot(PAPER_URDF).model.armature.any()  # the default stays zero
    assert "armature" not in mm.load_robot(PAPER_URDF).options  # shipped results' options unchanged


def test_argument_overrides_the_urdf_element(write_urdf):
    """The armature argument overrides the URDF's <actuator rotor_inertia> of the joints it names."""
    path = write_urdf(
        cantilever_urdf(flexible=False).replace("</robot>", '<actuator joint="shoulder" rotor_inertia="0.4"/></robot>')
    )
    assert mm.load_robot(path).armature["shoulder"] == 0.4
    assert mm.load_robot(path, armature={"shoulder": 0.1}).armature["shoulder"] == 0.1
    assert mm.load_robot(path, rigid=True).armature["shoulder"] == 0.4


# ---------------------------------------------------------------- 2. bad input
@pytest.mark.parametrize(
    ("armature", "error", "match"),
    [
        ({"nope": 0.1}, LinkNotFound, r"unknown actuated joint 'nope'; the robot has: joint1, joint2, joint3, joint4"),
        ({"joint1": -0.1}, ParameterError, r"armature\['joint1'\] must be >= 0 \[kg m\^2\]"),
        ({"joint1": float("nan")}, ParameterError, r"armature\['joint1'\] must be >= 0"),
        ({"joint1": float("inf")}, ParameterError, r"finite"),
        ({"joint1": "x"}, ParameterError, r"armature\['joint1'\]"),
        (0.1, ParameterError, r"armature must be a table"),
    ],
)
def test_bad_armature_is_refused(armature, error, match):
    with pytest.raises(error, match=match) as info:
        mm.load_robot(PAPER_URDF, armature=armature)
    assert "\n" not in str(info.value)


def test_a_segment_joint_is_not_actuated():
    """A virtual segment joint of the expanded model takes no armature: LinkNotFound lists the
    actuated (rigid) joints only."""
    robot = mm.load_robot(PAPER_URDF)
    virtual = [name for name in robot.model.names[1:] if name not in robot.rigid_joints]
    assert virtual
    with pytest.raises(LinkNotFound, match=r"the robot has: joint1, joint2, joint3, joint4$"):
        mm.load_robot(PAPER_URDF, armature={virtual[0]: 0.1})


@pytest.mark.parametrize(
    ("element", "error", "match"),
    [
        ('<actuator rotor_inertia="0.1"/>', URDFError, "no 'joint' attribute"),
        ('<actuator joint="shoulder" rotor_inertia="abc"/>', URDFError, "rotor_inertia='abc' is not a number"),
        ('<actuator joint="shoulder" gear="3"/>', URDFError, "unknown attribute"),
        ('<actuator joint="shoulder" rotor_inertia="-1"/>', ParameterError, ">= 0"),
        ('<actuator joint="elbow" rotor_inertia="1"/>', LinkNotFound, "unknown actuated joint 'elbow'"),
        ('<actuator joint="shoulder"/><actuator joint="shoulder"/>', URDFError, "more than one"),
    ],
)
def test_bad_actuator_element_is_refused(write_urdf, element, error, match):
    path = write_urdf(cantilever_urdf(flexible=False).replace("</robot>", element + "</robot>"))
    with pytest.raises(error, match=match):
        mm.load_robot(path)


def test_scenario_armature_keys(tmp_path):
    """[plant] armature and [nominal] armature reach the robots; the plant starts from the
    nominal's; a bad value is a one-line ScenarioError naming the key."""
    sc = Scenario.load("fig3a")
    data = {**sc.data, "nominal": {**sc.data["nominal"], "armature": {"joint1": 0.1}}}
    data["plant"] = {**sc.data["plant"], "armature": {"joint2": 0.2}}
    plant, nominal, _ = Scenario(name="arm", data=data, source=sc.source).build()
    assert dict(nominal.armature) == {"joint1": 0.1, "joint2": 0.0, "joint3": 0.0, "joint4": 0.0}
    assert dict(plant.armature) == {"joint1": 0.1, "joint2": 0.2, "joint3": 0.0, "joint4": 0.0}
    data["plant"] = {**sc.data["plant"], "armature": {"joint2": -1.0}}
    with pytest.raises(ScenarioError, match=r"\[plant\] armature\['joint2'\] must be >= 0"):
        Scenario(name="arm", data=data, source=sc.source).build()


# ---------------------------------------------------------------- 3. the closed loop's poles
@pytest.fixture(scope="module")
def fig3a():
    return Scenario.load("fig3a").build()


def _reference_poles(plant, controller, x0):
    """Eigenvalues of the loop linearised through the public API (reference_rhs), central
    differences with a relative step of 1e-6, written here."""
    loop = ClosedLoop(plant, controller, controller.path)
    jac = np.empty((x0.size, x0.size))
    for i in range(x0.size):
        h = 1e-6 * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        jac[:, i] = (loop.reference_rhs(0.0, xp) - loop.reference_rhs(0.0, xm)) / (2 * h)
    w = np.linalg.eigvals(jac)
    return w[np.argsort(w.real)]


def test_fig3a_fastest_pole_and_an_independent_linearisation(fig3a):
    """fig3a at rest before the motion: a fast real pole (the macro PD through the rigid inertia)
    below -5e3 1/s (measured -1.97e4), all poles stable. Every pole agrees to 1e-7 (relative)
    with the eigenvalues of the loop linearised through the public API (not the compiled
    kernels) by this test's own central differences, and to 1e-4 with those of the integrator's
    forward-difference Jacobian (its O(step) error)."""
    plant, _, controller = fig3a
    x0 = initial_state(plant, controller)
    poles = closed_loop_poles(plant, controller, x0)
    assert poles.shape == (2 * plant.nq,)
    assert np.all(np.diff(poles.real) >= 0)
    fastest = poles[0]
    assert fastest.real < -5e3 and abs(fastest.imag) < 1e-6 * abs(fastest.real)
    assert np.all(poles.real < 0)
    reference = _reference_poles(plant, controller, x0)
    forward = closed_loop_poles(plant, controller, x0, central=False)
    ordered = np.sort_complex(poles)
    np.testing.assert_allclose(np.sort_complex(reference), ordered, rtol=1e-7)  # observed < 1e-8
    np.testing.assert_allclose(np.sort_complex(forward), ordered, rtol=1e-4)  # O(step) error: observed 1e-5
    assert forward[0].real == pytest.approx(fastest.real, rel=1e-7)


def test_macro_armature_slows_the_fastest_pole(fig3a):
    """0.5 kg m^2 on each macro joint (plant and nominal model) moves fig3a's fastest pole
    toward zero by more than a factor of 2 (measured -1.97e4 -> about -3e3 1/s), and the poles of
    the loop with armature match the public-API linearisation too (so the compiled loop sees the
    armature in the plant's CRBA and in the rigid macro model's RNEA)."""
    plant, nominal, controller = fig3a
    fastest = closed_loop_poles(plant, controller)[0].real
    plant_a = plant.with_parameters(armature=MACRO_ARMATURE)
    ctrl_a = ConstraintController(nominal.with_parameters(armature=MACRO_ARMATURE), controller.path, controller.config)
    x0 = initial_state(plant_a, ctrl_a)
    poles = closed_loop_poles(plant_a, ctrl_a, x0)
    assert abs(poles[0].real) < abs(fastest) / 2
    assert np.all(poles.real < 0)
    assert _reference_poles(plant_a, ctrl_a, x0)[0].real == pytest.approx(poles[0].real, rel=1e-5)


def test_bad_pole_input_is_refused(fig3a):
    plant, _, controller = fig3a
    with pytest.raises(StateError, match="shape"):
        closed_loop_poles(plant, controller, np.zeros(3))
    with pytest.raises(ParameterError, match="t"):
        closed_loop_poles(plant, controller, t=float("nan"))


def test_simulate_reports_the_poles_of_its_start(fig3a):
    """simulate's metadata["closed_loop_poles"]: the fastest and slowest real parts [1/s] and the
    count of unstable poles of the loop at its start state, the same as closed_loop_poles."""
    plant, _, controller = fig3a
    result = mm.simulate(plant, controller, t_final=0.02, output_dt=0.01)
    report = result.metadata["closed_loop_poles"]
    poles = closed_loop_poles(plant, controller)
    assert report["t_s"] == 0.0
    assert report["fastest_real_1_per_s"] == pytest.approx(poles[0].real, rel=1e-9)
    assert report["slowest_real_1_per_s"] == pytest.approx(poles[-1].real, rel=1e-6)
    assert report["positive_real_count"] == 0


def test_inspection_reports_the_rotor_inertia():
    from micromacro.model.inspection import describe

    d = describe(mm.load_robot(PAPER_URDF, armature={"joint2": J_M}))
    assert [a["rotor_inertia_kg_m2"] for a in d["actuators"]] == [0.0, J_M, 0.0, 0.0]
