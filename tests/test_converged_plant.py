"""A plant independent of the controller's model (issue 12, items 2-5): the measured elastic
coordinates q_nom = T q_plant, the closed loop on differing structures against the public-API
path and the numpy oracle, the converged plant's static sag, the scenario keys, ``reproduce
--plant converged`` and the bad inputs.

References: the plant's own kinematics by finite differences (the tip measurement), the numpy
oracle (tests/oracle.py, its own least-squares fit), a finer independent model (3 clamped-mass
modes on 64 segments) for the sag."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import oracle
import pytest
from conftest import PAPER_URDF

import micromacro as mm
from micromacro.cli import main
from micromacro.control import ConstraintController
from micromacro.exceptions import ParameterError, ScenarioError
from micromacro.model.inspection import describe
from micromacro.model.measurement import coordinate_map, sensitivity
from micromacro.model.robot import FlexibleRobot
from micromacro.model.urdf import parse_urdf
from micromacro.simulation import ClosedLoop
from micromacro.studies.scenarios import Scenario

PAPER_Q = np.array([0.3, 0.9, 0.2, 0.3])  # [rad] the locked joint angles


@pytest.fixture(scope="module")
def paper() -> FlexibleRobot:
    return mm.load_robot(PAPER_URDF)


def _near(loop: ClosedLoop, t: float, rng: np.random.Generator) -> np.ndarray:
    q = loop.plant_configuration(loop.controller.reference.configuration(t))
    nr = loop.plant.n_rigid
    q[:nr] += rng.uniform(-0.02, 0.02, nr)
    q[nr:] += rng.uniform(-5e-3, 5e-3, loop.n - nr)
    return np.concatenate([q, rng.uniform(-0.2, 0.2, loop.n)])


# ---------------------------------------------------------------- the measurement
def test_tip_sensitivity_is_the_plants_link_tip_kinematics(paper):
    """S of the tip measurement (deflection, slope times L per unit amplitude) equals the plant's
    own link tip relative to its root, by finite differences of Pinocchio's frame placements."""
    plant = paper.converged()
    eps = 1e-7
    for info in plant.links:
        ms, g = info.modes[0], info.geometry
        axis = g.families[0][0]
        normal = np.cross(axis, g.direction)
        s = plant.elastic_slices[info.name]
        fd = np.zeros((2, ms.count))
        for k in range(ms.count):
            q = np.zeros(plant.nq)
            q[: plant.n_rigid] = PAPER_Q
            q[s.start + k] = eps
            rel = plant.frame_placement(q, info.name).actInv(plant.frame_placement(q, f"{info.name}__tip"))
            rd = rel.rotation @ g.direction
            angle = float(np.arctan2(axis @ np.cross(g.direction, rd), g.direction @ rd))
            fd[:, k] = [rel.translation @ normal / eps, g.length * angle / eps]
        np.testing.assert_allclose(sensitivity(info, "tip"), fd, rtol=1e-5, atol=1e-6, err_msg=info.name)


def test_tip_map_is_the_least_squares_fit(paper):
    """T's elastic blocks satisfy the normal equations S_nom^T (S_nom T - S_plant) = 0 (M1) and the
    rigid joints are copied; equal structures measured give T = I."""
    plant = paper.converged()
    t = coordinate_map(plant, paper)
    np.testing.assert_array_equal(t[:4, :4], np.eye(4))
    assert not t[:4, 4:].any() and not t[4:, :4].any()
    for info_n, info_p in zip(paper.links, plant.links, strict=True):
        s_n, s_p = sensitivity(info_n, "tip"), sensitivity(info_p, "tip")
        block = t[paper.elastic_slices[info_n.name], plant.elastic_slices[info_p.name]]
        np.testing.assert_allclose(s_n.T @ (s_n @ block - s_p), 0.0, atol=1e-12)
    for kind, stations in (("tip", None), ("strain", {"link1": [0.0, 0.4], "link2": [0.1, 0.5]})):
        same = paper.with_structure(modes=2, elastic_measurement=kind, strain_stations=stations)
        nominal = paper.with_structure(modes=2)
        np.testing.assert_allclose(coordinate_map(same, nominal), np.eye(nominal.nq), atol=1e-12)
    assert np.array_equal(coordinate_map(paper, paper), np.eye(paper.nq))  # exact: the shipped cases


# ---------------------------------------------------------------- the closed loop on differing structures
@pytest.mark.parametrize(
    ("case", "structure", "measurement"),
    [
        ("fig6a", {"modes": 2, "shape": "clamped-mass"}, {}),
        (
            "fig3a",
            {"modes": 3},
            {"elastic_measurement": "strain", "strain_stations": {"link1": [0.0, 0.5], "link2": [0.0, 0.3]}},
        ),
        ("fig4b", {"modes": 2, "shape": "clamped-mass", "segments": 12}, {"measurement": "nominal-kinematics"}),
    ],
)
def test_compiled_loop_equals_reference_and_oracle_on_differing_structures(case, structure, measurement):
    """The compiled loop (P_nom T folded into the kernel's projection, separate coordinate counts)
    equals ClosedLoop.reference_rhs (public API) and the numpy oracle (its own fit) to 1e-9."""
    sc = Scenario.load(case)
    plant, nominal, ctrl = sc.build()
    kinematics = measurement.pop("measurement", None) if "measurement" in measurement else None
    plant = plant.with_structure(**structure, **measurement)
    if kinematics:
        ctrl = ConstraintController(nominal, ctrl.path, ctrl.config.replace(measurement=kinematics))
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    assert loop.n == plant.nq != nominal.nq and loop.T.shape == (nominal.nq, plant.nq)
    rng = np.random.default_rng(12)
    for t in (0.5, 2.0, 4.0):
        x = _near(loop, t, rng)
        got = loop.evaluate(t, x, diagnose=False)
        ref = loop.reference_rhs(t, x)
        orc = oracle.rhs(loop, t, x)
        scale = np.abs(ref).max()
        assert np.abs(got - ref).max() < 1e-9 * scale
        assert np.abs(got - orc).max() < 1e-9 * scale
        assert loop.mtilde.shape == (nominal.nq, nominal.nq)


def test_shipped_cases_keep_the_exact_copy():
    """The shipped cases' plants share the nominal structure: T = I, the loop unchanged."""
    plant, _, ctrl = Scenario.load("fig6a").build()
    loop = ClosedLoop(plant, ctrl, ctrl.path)
    assert loop.same_structure and np.array_equal(loop.T, np.eye(plant.nq))


# ---------------------------------------------------------------- the converged plant
def test_converged_plant_static_sag_within_0p1_percent_of_a_finer_model(paper):
    """The paper arm (joints 0.3, 0.9, 0.2, 0.3 rad, gravity on): the converged plant's static
    end-effector sag within 0.1 % of 3 clamped-mass modes on 64 segments; the paper's 1-mode
    clamped-free model is more than 20 % short of it (the issue measured 26 % on its own FE model)."""

    def sag(robot: FlexibleRobot) -> float:
        q = np.concatenate([PAPER_Q, np.zeros(robot.n_elastic)])
        qs = robot.static_equilibrium(q)
        return float(np.linalg.norm(robot.end_effector_position(qs) - robot.end_effector_position(q)))

    fine = sag(paper.with_structure(modes=3, shape="clamped-mass", segments=64))
    converged = paper.converged()
    assert all(spec.shape == "clamped-mass" and spec.modes == 2 for spec in converged.flexible.values())
    assert sag(converged) == pytest.approx(fine, rel=1e-3)
    assert sag(paper) < 0.8 * fine


def test_inspect_reports_convergence_per_link(paper):
    """describe(): per link the model's frequencies, their estimated discretisation error (below
    0.5 % at the default), the tip sag beside the reference, and the converged plant recommended."""
    conv = describe(paper)["convergence"]
    assert [lk["link"] for lk in conv["links"]] == ["link1", "link2"]
    for lk in conv["links"]:
        assert lk["reference"]["modes"] == 3 and lk["reference"]["segments"] >= 32
        assert all(abs(e) < 5e-3 for e in lk["discretisation_error"])
        assert abs(lk["converged_plant_tip_sag_difference_to_reference"]) < 1e-3
        assert abs(lk["frequency_difference_to_reference"][0]) > 0.05  # the paper's mode is far off
    assert "converged" in conv["recommended_actual_robot"]


# ---------------------------------------------------------------- scenarios and the CLI
def test_scenario_plant_structure_keys(tmp_path):
    """[plant] structure = "converged" gives the plant clamped-mass modes, the nominal model keeps
    the paper's; a bad value is one line naming the key."""
    sc = Scenario.load("fig6a").on_converged_plant()
    plant, nominal, _ = sc.build()
    assert nominal.coordinate_names == Scenario.load("fig6a").nominal_robot().coordinate_names
    assert [s.shape for s in plant.flexible.values()] == ["clamped-mass"] * 2
    assert plant.link_mass("payload") == pytest.approx(13.0)
    text = (PAPER_URDF.parent / "fig6a.toml").read_text().replace("payload_mass = 13.0", 'structure = "rigidish"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{PAPER_URDF}"'))
    with pytest.raises(ScenarioError, match=r"\[plant\] structure") as err:
        Scenario.load(str(bad))
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_reproduce_plant_converged_json(capsys, tmp_path):
    """`micromacro reproduce nominal --plant converged --json`: a status and the same metric keys as the
    paper's model."""
    out = {}
    for plant in ("case", "converged"):
        main(["reproduce", "nominal", "--plant", plant, "--json", "--out", str(tmp_path / plant)])
        out[plant] = json.loads(capsys.readouterr().out)["cases"]["nominal"]
    assert out["converged"]["status"] in ("ok", "out-of-reach", "diverged")
    if out["converged"]["status"] == "ok":
        assert set(out["converged"]) == set(out["case"])
        assert out["converged"]["final_error_m"] > out["case"]["final_error_m"]  # spillover: no longer exact


# ---------------------------------------------------------------- bad input
def _without_flexible(link: str) -> FlexibleRobot:
    tree = parse_urdf(str(PAPER_URDF))
    root = tree.getroot()
    for el in root.findall("flexible"):
        if el.get("link") == link:
            root.remove(el)
    return FlexibleRobot(ET.ElementTree(root), path=str(PAPER_URDF))


def test_bad_measurements_are_one_line_errors_naming_the_link(paper):
    three = paper.with_structure(modes=3)
    cases = [
        (lambda: coordinate_map(paper.converged(), three), r"link 'link1'.*fewer measurements than nominal modes"),
        (
            lambda: coordinate_map(
                paper.with_structure(
                    modes=2, elastic_measurement="strain", strain_stations={"link1": [0.2], "link2": [0.2]}
                ),
                paper.with_structure(modes=2, shape="clamped-mass"),
            ),
            r"link 'link1'.*fewer measurements",
        ),
        (lambda: paper.with_structure(strain_stations={"link1": [5.0]}), r"link 'link1'.*outside the link"),
        (lambda: paper.with_structure(strain_stations={"link1": [-0.1]}), r"link 'link1'.*outside the link"),
        (lambda: coordinate_map(paper, _without_flexible("link2")), r"link 'link2' is flexible in the plant but rigid"),
        (lambda: coordinate_map(_without_flexible("link1"), paper), r"link 'link1' is flexible in the controller's"),
        (
            lambda: coordinate_map(paper.with_structure(modes=2, elastic_measurement="exact"), paper),
            r"link 'link1'.*'exact'",
        ),
        (
            lambda: coordinate_map(paper.with_structure(modes=2, elastic_measurement="strain"), paper),
            r"link 'link1'.*needs its strain_stations",
        ),
    ]
    for build, pattern in cases:
        with pytest.raises(ParameterError, match=pattern) as err:
            build()
        assert "\n" not in str(err.value)


def test_with_structure_names_an_unknown_link(paper):
    with pytest.raises(mm.LinkNotFound, match=r"unknown flexible link 'link3'"):
        paper.with_structure(modes={"link3": 2})


def test_the_loop_refuses_an_undetermined_measurement():
    plant, nominal, ctrl = Scenario.load("fig3a").build()
    three = nominal.with_structure(modes=3)
    ctrl3 = ConstraintController(three, ctrl.path, ctrl.config)
    with pytest.raises(ParameterError, match=r"link 'link1'.*fewer measurements"):
        ClosedLoop(plant.converged(), ctrl3, ctrl3.path)
