"""A flexible link on a locked joint stays flexible: ``load_robot(locked_joints=...)`` makes the
joint ``fixed`` at its value and the link's beam is clamped to the parent there (the clamped root
its modes assume), with the unlocked robot's modes and modal coordinates.

References, none of them numbers printed by this code:

- the unlocked robot at the locked angles, a different Pinocchio model (the joints free): its M,
  K, h at zero rates of the locked joints, frequencies, static equilibrium and frame positions,
  restricted to the coordinates that remain;
- Pinocchio's own ``buildReducedModel`` of the unlocked expanded model at the locked values;
- Euler-Bernoulli theory of a cantilever carrying a tip body (tests/conftest.py).
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pinocchio as pin
import pytest
from conftest import PAPER_GRAVITY, PAPER_URDF, cantilever_urdf, frequencies_hz, tip_roots

import micromacro as mm
from micromacro.exceptions import LinkNotFound, ParameterError, URDFError

PAPER_LOCKS = {"joint1": 0.3, "joint2": 0.9, "joint3": 0.2, "joint4": 0.3}  # [rad] every rigid joint
LOCK_CASES = {
    "all": PAPER_LOCKS,
    "joint1": {"joint1": 0.3},
    "joint2": {"joint2": 0.9},
    "joint1+joint3": {"joint1": 0.3, "joint3": 0.2},
}
STRUCTURES = {"default": {}, "clamped-mass-2": {"shape": "clamped-mass", "modes": 2}}
TOL = 1e-10  # [-] relative to the reference's largest entry: the same physics through two models
TOL_POSITION = 1e-12  # [m] frame positions, locked vs unlocked robot
SAMPLES = 3  # random states per case


@functools.cache
def _paper(structure: str, locks: str | None = None) -> mm.FlexibleRobot:
    """The paper robot with a structure of STRUCTURES and a lock case of LOCK_CASES (``None``:
    unlocked), loaded once per test session."""
    kwargs = STRUCTURES[structure]
    if locks is None:
        return mm.load_robot(PAPER_URDF, **kwargs)
    return mm.load_robot(PAPER_URDF, locked_joints=LOCK_CASES[locks], **kwargs)


def _close(actual: np.ndarray, expected: np.ndarray, tol: float = TOL) -> None:
    np.testing.assert_allclose(actual, expected, rtol=tol, atol=tol * max(float(np.abs(expected).max()), 1.0))


def _unlocked_state(locked: mm.FlexibleRobot, free: mm.FlexibleRobot, q: np.ndarray, v: np.ndarray):
    """The unlocked robot's (q, v) for the locked robot's (q, v): locked joints at their values,
    at rest; and the indices of the locked robot's coordinates in the unlocked robot's."""
    names = free.coordinate_names
    index = [names.index(n) for n in locked.coordinate_names]
    q_free, v_free = np.zeros(free.nq), np.zeros(free.nq)
    for name, value in locked.locked_joints.items():
        q_free[names.index(name)] = value
    q_free[index], v_free[index] = q, v
    return q_free, v_free, index


def _random_state(robot: mm.FlexibleRobot, rng: np.random.Generator):
    """Joint angles in [-pi, pi] [rad], rates ~ N(0, 1) [rad/s]; modal amplitudes ~ N(0, 0.02)
    [m], their rates ~ N(0, 0.2) [m/s]."""
    q = np.concatenate([rng.uniform(-np.pi, np.pi, robot.n_rigid), rng.normal(0.0, 0.02, robot.n_elastic)])
    v = np.concatenate([rng.normal(0.0, 1.0, robot.n_rigid), rng.normal(0.0, 0.2, robot.n_elastic)])
    return q, v


# ---------------------------------------------------------------- 1. M, K, h: the unlocked robot's blocks
@pytest.mark.parametrize("structure", list(STRUCTURES))
@pytest.mark.parametrize("locks", list(LOCK_CASES))
def test_locked_dynamics_are_the_unlocked_blocks(structure, locks):
    """The locked robot's coordinates are the unlocked robot's without the locked joints; its
    M(q), K and h(q, q') (gravity on, damping on) equal the unlocked robot's rows and columns of
    those coordinates at the locked angles with the locked joints at rest, to 1e-10 relative, at
    SAMPLES seeded random states."""
    robot, free = _paper(structure, locks), _paper(structure)
    assert dict(robot.locked_joints) == LOCK_CASES[locks]
    assert robot.coordinate_names == [n for n in free.coordinate_names if n not in LOCK_CASES[locks]]
    assert robot.gravity_enabled and robot.model.gravity.linear == pytest.approx(PAPER_GRAVITY)
    assert list(robot.flexible) == ["link1", "link2"]  # both links keep their <flexible> and modes
    assert robot.n_elastic == free.n_elastic
    rng = np.random.default_rng(20250301)
    for _ in range(SAMPLES):
        q, v = _random_state(robot, rng)
        q_free, v_free, i = _unlocked_state(robot, free, q, v)
        _close(robot.mass_matrix(q), free.mass_matrix(q_free)[np.ix_(i, i)])
        _close(robot.nonlinear_effects(q, v), free.nonlinear_effects(q_free, v_free)[i])
    _close(robot.stiffness_matrix, free.stiffness_matrix[np.ix_(i, i)])
    _close(robot.damping_matrix, free.damping_matrix[np.ix_(i, i)])


@pytest.mark.parametrize("structure", list(STRUCTURES))
def test_fully_locked_robot_is_pinocchios_reduced_model(structure):
    """Every rigid joint locked: the expanded model is Pinocchio's buildReducedModel of the
    unlocked expanded model at the locked values (same joints, CRBA and RNEA with gravity equal to
    1e-10 relative), and what remains is the elastic coordinates alone (B of shape (n, 0))."""
    robot, free = _paper(structure, "all"), _paper(structure)
    assert robot.n_rigid == 0 and robot.nq == robot.n_elastic == free.n_elastic
    assert robot.coordinate_names == free.coordinate_names[free.n_rigid :]
    assert robot.actuation_matrix.shape == (robot.nq, 0) and robot.actuator_names == []
    q_ref, _, _ = _unlocked_state(robot, free, np.zeros(robot.nq), np.zeros(robot.nq))
    ids = [free.model.getJointId(n) for n in PAPER_LOCKS]
    reduced = pin.buildReducedModel(free.model, ids, free.full_configuration(q_ref))
    assert list(reduced.names) == list(robot.model.names)
    reduced.gravity.linear = PAPER_GRAVITY
    data, mine = reduced.createData(), robot.model.createData()
    rng = np.random.default_rng(7)
    for _ in range(SAMPLES):
        q, v = _random_state(robot, rng)
        qf, vf = robot.full_configuration(q), robot.projection @ v
        _close(pin.crba(robot.model, mine, qf), pin.crba(reduced, data, qf))
        _close(pin.rnea(robot.model, mine, qf, vf, 0 * vf), pin.rnea(reduced, data, qf, vf, 0 * vf))


# ---------------------------------------------------------------- 2. frequencies, 3. static equilibrium
@pytest.mark.parametrize("converged", [False, True], ids=["default", "converged"])
def test_fully_locked_frequencies(converged):
    """natural_frequencies of the fully locked robot equal the unlocked robot's
    natural_frequencies(q, locked=True) at the locked angles (1e-10 relative), for the default
    model and robot.converged(); with no rigid joint, locked=False gives the same."""
    robot, free = _paper("default", "all"), _paper("default")
    if converged:
        robot, free = robot.converged(), free.converged()
        assert dict(robot.locked_joints) == PAPER_LOCKS
        assert robot.coordinate_names == free.coordinate_names[free.n_rigid :]
    rng = np.random.default_rng(11)
    for _ in range(SAMPLES):
        q, _ = _random_state(robot, rng)
        q_free, _, _ = _unlocked_state(robot, free, q, q)
        expected = free.natural_frequencies(q_free, locked=True)
        _close(robot.natural_frequencies(q), expected)
        _close(robot.natural_frequencies(q, locked=False), expected)


@pytest.mark.parametrize("converged", [False, True], ids=["default", "converged"])
def test_fully_locked_static_equilibrium(converged):
    """The fully locked robot's static equilibrium under gravity is the elastic part of the
    unlocked robot's at the locked angles (1e-10 relative); the sag is not zero."""
    robot, free = _paper("default", "all"), _paper("default")
    if converged:
        robot, free = robot.converged(), free.converged()
    q_free, _, _ = _unlocked_state(robot, free, np.zeros(robot.nq), np.zeros(robot.nq))
    expected = free.static_equilibrium(q_free)[free.elastic_index]
    assert np.abs(expected).max() > 1e-3  # [m] gravity bends the arm
    _close(robot.static_equilibrium(robot.neutral()), expected)


# ---------------------------------------------------------------- 4. partial lock: kinematics
@pytest.mark.parametrize("locks", ["joint1", "joint2"])
def test_partial_lock_kinematics(locks):
    """One joint locked: the remaining coordinates are the unlocked robot's without it; the
    end-effector position and every frame of the locked model lie where the unlocked robot puts
    them at the locked angle (1e-12 m), and the end-effector Jacobian is the unlocked one without
    the locked joint's column."""
    robot, free = _paper("default", locks), _paper("default")
    assert robot.coordinate_names == [n for n in free.coordinate_names if n not in LOCK_CASES[locks]]
    assert robot.end_effector_frame == free.end_effector_frame == "end_effector"
    frames = [f.name for f in robot.model.frames if f.name != "universe"]
    rng = np.random.default_rng(5)
    for _ in range(SAMPLES):
        q, _ = _random_state(robot, rng)
        q_free, _, i = _unlocked_state(robot, free, q, q)
        np.testing.assert_allclose(
            robot.end_effector_position(q), free.end_effector_position(q_free), atol=TOL_POSITION
        )
        _close(robot.end_effector_jacobian(q), free.end_effector_jacobian(q_free)[:, i])
        for name in frames:
            np.testing.assert_allclose(
                robot.frame_placement(q, name).translation,
                free.frame_placement(q_free, name).translation,
                atol=TOL_POSITION,
                err_msg=name,
            )


# ---------------------------------------------------------------- the rest of the API with n_rigid = 0
def test_fully_locked_robot_api():
    """With every joint locked: with_parameters edits the same beams as on the unlocked robot
    (its elastic block of M and K at the locked angles, 1e-10); converged() and with_structure
    keep the locks; rigid() is Pinocchio's rigid model with no joint left (nq = 0), whose
    end-effector lies where the unlocked rigid robot puts it at the locked angles (1e-12 m)."""
    robot, free = _paper("default", "all"), _paper("default")
    edit = {"EI": {"link1": 2000.0}, "masses": {"payload": 4.0}, "damping": {"link2": 0.05}}
    stiff, stiff_free = robot.with_parameters(**edit), free.with_parameters(**edit)
    q = np.array([0.01, -0.02])  # [m]
    q_free, _, i = _unlocked_state(stiff, stiff_free, q, q)
    _close(stiff.mass_matrix(q), stiff_free.mass_matrix(q_free)[np.ix_(i, i)])
    _close(stiff.stiffness_matrix, stiff_free.stiffness_matrix[np.ix_(i, i)])
    _close(stiff.damping_matrix, stiff_free.damping_matrix[np.ix_(i, i)])
    assert stiff.stiffness_matrix[0, 0] != pytest.approx(robot.stiffness_matrix[0, 0])
    off = robot.with_parameters(gravity=False)
    assert np.all(off.static_equilibrium(off.neutral()) == 0.0)
    assert dict(robot.with_structure(modes=2).locked_joints) == PAPER_LOCKS

    rigid = robot.rigid()
    assert rigid.nq == rigid.n_rigid == rigid.n_elastic == 0 and rigid.model.nq == 0
    empty = np.zeros(0)
    assert rigid.mass_matrix(empty).shape == (0, 0)
    assert rigid.nonlinear_effects(empty, empty).shape == (0,)
    assert rigid.natural_frequencies(empty).shape == (0,)
    assert rigid.static_equilibrium(empty).shape == (0,)
    assert rigid.actuation_matrix.shape == (0, 0)
    expected = free.rigid().end_effector_position(np.array(list(PAPER_LOCKS.values())))
    np.testing.assert_allclose(rigid.end_effector_position(empty), expected, atol=TOL_POSITION)


# ---------------------------------------------------------------- theory: a clamped cantilever
L, RHO, EI, TIP_RATIO = 1.0, 2.0, 100.0, 1.0  # [m], [kg/m], [N m^2], tip mass / beam mass [-]
TOL_THEORY = 0.005  # [-] first two frequencies, 2 clamped-mass modes on 20 segments


def _fixed_shoulder(text: str, angle: float, axis: bool) -> str:
    """The cantilever's shoulder made ``fixed`` in the file at ``angle`` [rad] about z (the
    bending axis given to its <flexible> element when ``axis``)."""
    text, n = re.subn(
        r'<joint name="shoulder" type="revolute">(.*?)<origin xyz="0 0 0" rpy="0 0 0"/>'
        r'<axis xyz="0 0 1"/>\s*<limit[^>]*/>',
        rf'<joint name="shoulder" type="fixed">\1<origin xyz="0 0 0" rpy="0 0 {angle!r}"/>',
        text,
        flags=re.S,
    )
    assert n == 1
    return text.replace('<flexible link="beam"', '<flexible link="beam" axis="0 0 1"') if axis else text


def test_locked_cantilever_is_clamped(write_urdf):
    """A cantilever whose only joint is locked (at 0.7 rad) has no rigid coordinate left and its
    first two frequencies are Euler-Bernoulli's for a beam clamped at its root carrying its tip
    body (within 0.5 %, 2 clamped-mass modes on 20 segments). The same beam on a joint fixed in
    the file at that angle, with its bending axis given, is the same robot (M, K, h to 1e-12);
    without the axis it is refused in one line that names what is valid."""
    kwargs = dict(length=L, rho=RHO, EI=EI, tip_mass=TIP_RATIO * RHO * L, modes=2, shape="clamped-mass", segments=20)
    text = cantilever_urdf(**kwargs, gravity=(0.0, -9.81, 0.0))
    locked = mm.load_robot(write_urdf(text), locked_joints={"shoulder": 0.7})
    assert locked.n_rigid == 0 and locked.coordinate_names == ["beam:mode1", "beam:mode2"]
    exact = frequencies_hz(tip_roots(2, TIP_RATIO, 0.0), L, RHO, EI)
    rel = locked.natural_frequencies(locked.neutral()) / exact - 1.0
    assert np.all(np.abs(rel) < TOL_THEORY), rel

    fixed = mm.load_robot(write_urdf(_fixed_shoulder(text, 0.7, axis=True), "fixed.urdf"))
    assert fixed.coordinate_names == locked.coordinate_names and not fixed.locked_joints
    rng = np.random.default_rng(3)
    for _ in range(SAMPLES):
        q, v = _random_state(locked, rng)
        _close(fixed.mass_matrix(q), locked.mass_matrix(q), 1e-12)
        _close(fixed.nonlinear_effects(q, v), locked.nonlinear_effects(q, v), 1e-12)
    _close(fixed.stiffness_matrix, locked.stiffness_matrix, 1e-12)

    no_axis = write_urdf(_fixed_shoulder(text, 0.7, axis=False), "no_axis.urdf")
    with pytest.raises(
        URDFError, match="flexible link 'beam' hangs on the fixed joint 'shoulder', which has no axis"
    ) as e:
        mm.load_robot(no_axis)
    assert "\n" not in str(e.value) and "axis=" in str(e.value) and "locked_joints" in str(e.value)


# ---------------------------------------------------------------- 5. bad input: one line
@pytest.mark.parametrize(
    ("locks", "exc", "match"),
    [
        ({"joint1": 4.0}, URDFError, r"locked joint 'joint1': value 4 is outside its limits \[-3.14159, 3.14159\] rad"),
        ({"joint2": -3.5}, URDFError, r"locked joint 'joint2': value -3.5 is outside its limits"),
        (
            {"joint9": 0.1},
            LinkNotFound,
            r"unknown joint to lock \(movable joint\) 'joint9'; the robot has: joint1, joint2, joint3, joint4$",
        ),
        ({"link1__flex0": 0.1}, LinkNotFound, r"unknown joint to lock \(movable joint\) 'link1__flex0'"),
        ({"joint1": float("nan")}, ParameterError, r"locked_joints\['joint1'\] must be a finite number, got nan"),
    ],
    ids=["above-limit", "below-limit", "unknown", "virtual-joint", "nan"],
)
def test_bad_locks_on_a_flexible_link_joint(locks, exc, match):
    """A bad lock of a joint a flexible link hangs on is refused in one line naming the joint and
    what is valid (the limits, the movable joints)."""
    with pytest.raises(exc, match=match) as e:
        mm.load_robot(PAPER_URDF, locked_joints=locks)
    assert "\n" not in str(e.value)
