"""Spatial flexible links (two bending families) and the controller with p = 3 on a real robot:
the UR5 of example-robot-data with flexible upper arm and forearm (models/ur5_flex.urdf, the
ur5-flex scenario)."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg
from conftest import CANTILEVER_LAMBDAS, PAPER_URDF, REPO, frequencies_hz
from test_flexify import trimmed_ur5

import micromacro as mm
from micromacro import FlexibleLink
from micromacro.control import ConstraintController
from micromacro.control.paths import LinePath
from micromacro.exceptions import SingularPartition
from micromacro.model.geometry import inertia_of, link_element, set_inertial
from micromacro.model.urdf import tree_bytes
from micromacro.simulation.integrate import initial_state, simulate
from micromacro.studies.scenarios import Scenario

UR5_FLEX = REPO / "models" / "ur5_flex.urdf"
WRIST = ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")


@pytest.fixture(scope="module")
def scenario():
    return Scenario.load("ur5-flex")


@pytest.fixture(scope="module")
def ur5():
    return mm.load_robot(UR5_FLEX)


# ---------------------------------------------------------------- two bending families
def test_spatial_link_deflects_in_any_transverse_direction(ur5):
    """Per unit modal amplitude the tip moves 1 m (phi(L) = 1), along two directions that are
    orthogonal to each other and to the beam: any transverse deflection is reachable."""
    q = ur5.neutral()
    q[:3] = [0.3, -0.7, 1.2]
    for info in ur5.links:
        tip = f"{info.name}__tip"
        root = ur5.frame_placement(q, info.name)
        beam = root.rotation @ info.geometry.direction
        jac = ur5.end_effector_jacobian(q, frame=tip)[:, ur5.elastic_slices[info.name]]
        assert jac.shape == (3, 2)
        np.testing.assert_allclose(np.linalg.norm(jac, axis=0), 1.0, atol=1e-9)
        assert abs(jac[:, 0] @ jac[:, 1]) < 1e-9
        np.testing.assert_allclose(beam @ jac, 0.0, atol=1e-9)
        # a deflection in an arbitrary transverse direction d is a combination of the two modes
        d = np.cross(beam, np.array([0.3, -0.5, 0.8]))
        d /= np.linalg.norm(d)
        amp = np.linalg.lstsq(jac, d, rcond=None)[0]
        np.testing.assert_allclose(jac @ amp, d, atol=1e-9)


def test_families_carry_their_own_stiffness_and_planar_case_unchanged(ur5):
    for info in ur5.links:
        s = ur5.elastic_slices[info.name]
        k = ur5.stiffness_matrix[s, s]
        (_, ei_a), (_, ei_b) = info.geometry.families
        assert info.coordinates == [f"{info.name}:mode1", f"{info.name}:mode1b"]
        assert k[0, 1] == 0.0 and k[0, 0] / k[1, 1] == pytest.approx(ei_a / ei_b)
    planar = mm.load_robot(PAPER_URDF)
    assert planar.n_elastic == 2 and not any(c.endswith("b") for c in planar.coordinate_names)
    assert all(len(info.geometry.families) == 1 for info in planar.links)


@pytest.mark.parametrize("link", ["forearm_link", "upper_arm_link"])
def test_real_link_matches_euler_bernoulli_in_each_plane(tmp_path, link):
    """A UR5 link with everything beyond it removed (a massless frame marks its tip: the
    beam runs from its joint to the next joint's origin, tilted for the upper arm), base locked,
    its mass spread as a uniform beam (rho A = m / L; Euler-Bernoulli has no rotary inertia and
    a centred mass), one clamped-free mode per family: f_1 = (beta_1 L)^2 sqrt(EI / rho A L^4)
    / 2 pi per plane, each with its own EI."""
    full = trimmed_ur5(link)
    src = mm.load_robot("example-robot-data:ur5", rigid=True)
    child = {"upper_arm_link": "elbow_joint", "forearm_link": "wrist_1_joint"}[link]
    tip = src.model.jointPlacements[src.model.getJointId(child)].translation
    root = full.getroot()
    ET.SubElement(root, "link", name="beam_tip")
    j = ET.SubElement(root, "joint", name="beam_tip_mount", type="fixed")
    ET.SubElement(j, "parent", link=link)
    ET.SubElement(j, "child", link="beam_tip")
    ET.SubElement(j, "origin", xyz=" ".join(repr(float(v)) for v in tip), rpy="0 0 0")
    length = float(np.linalg.norm(tip))
    u = tip / length
    el = link_element(root, link)
    mass = inertia_of(el).mass
    rod = mass * length**2 / 12.0 * (np.eye(3) - np.outer(u, u)) + 1e-6 * np.outer(u, u)
    set_inertial(el, pin.Inertia(mass, u * length / 2.0, rod))
    plain = tmp_path / "link.urdf"
    plain.write_bytes(tree_bytes(full))
    flex = tmp_path / "link_flex.urdf"
    EI, EI_t = 200.0, 50.0
    mm.flexify(plain, flex, {link: FlexibleLink(EI=EI, EI_transverse=EI_t, segments=16)})
    robot = mm.load_robot(flex)
    assert robot.coordinate_names[robot.n_rigid :] == [f"{link}:mode1", f"{link}:mode1b"]
    freqs = robot.natural_frequencies(robot.neutral(), locked=True)
    # which plane each frequency belongs to: the dominant coordinate of its mode shape
    s = robot.elastic_index
    w2, vecs = scipy.linalg.eigh(robot.stiffness_matrix[s, s], robot.mass_matrix(robot.neutral())[s, s])
    np.testing.assert_allclose(np.sqrt(w2) / (2 * np.pi), freqs, rtol=1e-12)
    rho = mass / length
    for k, ei in enumerate((EI, EI_t)):  # k: the family's coordinate
        mode = int(np.argmax(np.abs(vecs[k])))  # the mode shaped mostly by that coordinate
        assert abs(vecs[1 - k, mode]) < 1e-6 * abs(vecs[k, mode])  # the planes do not couple
        theory = frequencies_hz(CANTILEVER_LAMBDAS[:1], length, rho, ei)[0]
        assert freqs[mode] == pytest.approx(theory, rel=0.02)
        assert freqs[mode] == pytest.approx(theory, rel=1e-3)  # 16 segments: 0.03 % measured
    # EI_transverse x 4 doubles the transverse family's frequency (K linear in EI, M unchanged)
    # and leaves the first plane's alone; EI x 4 the other way round
    for key, k in (("EI_transverse", 1), ("EI", 0)):
        edited = robot.with_parameters(**{key: {link: 4.0 * (EI, EI_t)[k]}})
        f2 = edited.natural_frequencies(edited.neutral(), locked=True)
        mode = int(np.argmax(np.abs(vecs[k])))
        other = 1 - mode
        assert f2[np.argmin(np.abs(f2 - 2.0 * freqs[mode]))] == pytest.approx(2.0 * freqs[mode], rel=1e-9)
        assert np.min(np.abs(f2 - freqs[other])) < 1e-9 * freqs[other]


# ---------------------------------------------------------------- controller with p = 3
def _closed_form(delta0, ddelta0, kp, kv, t):
    a = np.array([[0.0, 1.0], [-kp, -kv]])
    return np.array([(scipy.linalg.expm(a * ti) @ np.vstack([delta0, ddelta0]))[0] for ti in t])


@pytest.mark.parametrize(
    ("constraint", "micro_deg"),
    [
        (WRIST, (0.0, 150.0, 90.0)),  # the scenario's partition: macro = pan, lift, elbow
        (("elbow_joint", "wrist_2_joint", "wrist_3_joint"), (80.0, 150.0, 90.0)),  # macro = pan, lift, wrist_1
    ],
    ids=["wrist", "elbow-wrist"],
)
def test_exact_model_error_dynamics_in_space(scenario, constraint, micro_deg):
    """Plant = nominal: delta'' + kv delta' + kp delta = 0 in x, y and z, from a start off the
    path (joint angles perturbed, at rest), during the motion, with gravity."""
    nominal = scenario.nominal_robot()
    plant = scenario.plant_robot(nominal)
    cfg = scenario.controller_config()
    assert cfg.axes == (0, 1, 2) and cfg.constraint_joints == WRIST
    micro = [math.radians(a) for a in micro_deg]
    cfg = cfg.replace(constraint_joints=constraint, micro_angles=micro, reference_grid=40)
    ctrl = ConstraintController(nominal, scenario.path(), cfg)
    x0 = initial_state(plant, ctrl)
    x0[:6] += [0.02, -0.015, 0.01, 0.03, -0.02, 0.025]
    res = simulate(plant, ctrl, t_final=2.0, x0=x0, method="BDF", rtol=1e-8, atol=(1e-10, 1e-7))
    assert np.all(np.abs(res.delta[0]) > 5e-3)  # off the path in every axis
    np.testing.assert_allclose(res.ddelta[0], 0.0, atol=1e-12)
    exact = _closed_form(res.delta[0], res.ddelta[0], ctrl.gains.kp, ctrl.gains.kv, res.t)
    assert np.abs(res.delta - exact).max(axis=0) == pytest.approx(np.zeros(3), abs=1e-6)
    # the arm did bend in both planes of both links while the end-effector followed
    assert np.abs(res.q[:, 6:]).max(axis=0).min() > 5e-4
    assert np.linalg.norm(res.ee[-1] - res.desired[-1]) < 1e-6


def test_ur5_flex_scenario_runs_to_rest():
    from micromacro.studies.scenarios import run

    out = run("ur5-flex", check_static=False)
    assert out.status == "ok", out.message
    s = out.summary
    assert s["peak_error_m"] < 1e-4 and s["final_error_m"] < 1e-8
    assert 5e-3 < s["peak_macro_deviation_m"] < 0.05  # the flexible macro arm deflects by cm


# ---------------------------------------------------------------- bad partition
def test_partition_that_cannot_move_the_end_effector_names_the_direction():
    """With the tool point ``tool0`` on the wrist_3 axis, wrist_3 cannot move it: the wrist has
    rank 2 at that point and the controller says in which direction it cannot move."""
    robot = mm.load_robot(UR5_FLEX, end_effector="tool0")
    q = robot.neutral()
    q[:6] = [0.0, -0.8, 1.4, 0.0, math.radians(150), math.radians(90)]
    p0 = robot.end_effector_position(robot.static_equilibrium(q))
    path = LinePath(start=tuple(p0), end=tuple(p0 + np.array([-0.1, 0.1, 0.1])))
    cfg = Scenario.load("ur5-flex").controller_config().replace(reference_grid=10)
    with pytest.raises(SingularPartition, match=r"cannot move the end-effector 'tool0' in the direction \[") as e:
        ConstraintController(robot, path, cfg)
    msg = str(e.value)
    assert "rank 2 < p = 3" in msg and all(j in msg for j in WRIST)
    direction = np.array([float(v) for v in re.search(r"direction \[([^\]]+)\]", msg).group(1).split(",")])
    assert np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-3)
    # it is the direction orthogonal to what wrist_1 and wrist_2 can do there
    ctrl_q = np.concatenate([q[:6], np.zeros(robot.n_elastic)])
    ctrl_q = robot.static_equilibrium(ctrl_q)
    jac = robot.end_effector_jacobian(ctrl_q)[:, 3:5]
    np.testing.assert_allclose(direction @ jac, 0.0, atol=2e-3 * np.abs(jac).max())
