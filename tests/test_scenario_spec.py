"""The scenario spec (issue 28): parsed and checked once into frozen section types; and ``[nominal]
structure = "converged"`` (issue 29): the controller's model on the converged structure, the
shipped fig6a-converged and fig6b-converged cases."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib

import numpy as np
import pytest

import micromacro as mm
from micromacro.exceptions import ScenarioError
from micromacro.model.measurement import coordinate_map, same_structure
from micromacro.results.status import Status
from micromacro.studies.scenario import build
from micromacro.studies.scenario.spec import CHECKS, KEYS, SECTIONS, ScenarioSpec, parse
from micromacro.studies.scenarios import Scenario, models_dir, run

URDF = models_dir() / "micro_macro_4link.urdf"


def _fig6a(**nominal: object) -> Scenario:
    data = tomllib.loads((models_dir() / "fig6a.toml").read_text(encoding="utf-8"))
    data["nominal"].update(nominal)
    return Scenario(name="fig6a-edit", data=data, source=models_dir() / "fig6a.toml")


# ---------------------------------------------------------------- the spec
def test_the_spec_is_typed_frozen_and_read_only() -> None:
    sc = Scenario.load("fig6a")
    spec = sc.spec
    assert isinstance(spec, ScenarioSpec)
    assert spec.plant.payload_mass == 13.0 and spec.controller.micro_angles_deg == (-70.0, 110.0)
    assert spec.integrator.atol == (1e-9, 1e-7) and spec.path.radius == 2.25
    assert spec.nominal.modes is None  # not given: None, the builders' default applies
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.plant.payload_mass = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.data = {}  # type: ignore[misc]
    lengths = Scenario.load("fig6b").spec.plant.lengths
    assert lengths is not None and dict(lengths) == {"link1": 1.05}
    with pytest.raises(TypeError):
        lengths["link1"] = 2.0  # type: ignore[index]


def test_the_spec_is_parsed_once_not_on_each_read() -> None:
    """After load, reading values and building the settings runs no value check again (every
    field's check is wrapped by a counter for the test)."""
    calls: list[str] = []
    saved = [(f, f.metadata) for section in SECTIONS for f in dataclasses.fields(section)]

    def counted(check: object) -> object:
        def spy(v: object, w: str) -> object:
            calls.append(w)
            return check(v, w)  # type: ignore[operator]

        return spy

    try:
        for f, metadata in saved:
            object.__setattr__(f, "metadata", {**metadata, "check": counted(metadata["check"])})
        sc = Scenario.load("fig6a")
        loaded = len(calls)
        assert loaded == sum(len(v) if isinstance(v, dict) else 1 for v in sc.data.values())  # each value once
        for _ in range(3):
            sc.value("plant", "payload_mass")
            sc.controller_config()
            sc.path()
            sc.integrator()
        assert len(calls) == loaded
    finally:
        for f, metadata in saved:
            object.__setattr__(f, "metadata", metadata)


def test_keys_and_checks_come_from_the_section_types() -> None:
    for section in SECTIONS:
        assert KEYS[section.NAME] == tuple(f.name for f in dataclasses.fields(section))
    assert set(CHECKS) == {(s, k) for s, keys in KEYS.items() for k in keys} - {("", "name")}
    assert "structure" in KEYS["nominal"] and "structure" in KEYS["plant"]


def test_the_legacy_accessors_read_the_spec() -> None:
    sc = Scenario.load("fig6a")
    assert sc.value("plant", "payload_mass") == 13.0
    assert sc.value("plant", "damping", 0.5) == 0.5  # absent: the default given
    assert sc.section("plant") == {"gravity": True, "payload_mass": 13.0}  # the file's, as read
    assert sc.motion_time() == pytest.approx(5.0)  # pi / (0.2 pi) [s]


def test_with_values_gives_a_new_parsed_spec() -> None:
    sc = Scenario.load("fig6a")
    other = sc.with_values({"payload_mass": 12.0, "motion_time": 10.0})
    assert other.spec.plant.payload_mass == 12.0 and other.spec.path.w_over_pi == pytest.approx(0.1)
    assert sc.spec.plant.payload_mass == 13.0  # the original is untouched
    with pytest.raises(
        ScenarioError, match=r"fig6a.toml: \[plant\] payload_mass must be > 0 \[kg\] \(a finite number\), got inf"
    ):
        sc.with_values({"payload_mass": math.inf})


def test_parse_names_the_file_and_key() -> None:
    data = tomllib.loads((models_dir() / "fig3a.toml").read_text(encoding="utf-8"))
    bad = copy.deepcopy(data)
    bad["nominal"]["structure"] = "refined"
    with pytest.raises(ScenarioError) as e:
        parse(bad, models_dir() / "fig3a.toml")
    assert str(e.value) == (
        f"{models_dir() / 'fig3a.toml'}: [nominal] structure must be one of 'nominal', 'converged', got 'refined' (str)"
    )
    assert e.value.key == "nominal.structure"


# ---------------------------------------------------------------- [nominal] structure = "converged"
def test_converged_nominal_is_the_converged_robot() -> None:
    """[nominal] structure = "converged" gives the controller the model FlexibleRobot.converged
    builds from the URDF (independently: load_robot + converged), gravity as the file says."""
    nominal = _fig6a(structure="converged").nominal_robot()
    reference = mm.load_robot(str(URDF), gravity=True).converged()
    assert nominal.coordinate_names == reference.coordinate_names
    assert [link.segments for link in nominal.links] == [link.segments for link in reference.links] == [9, 12]
    q = reference.neutral() + 0.2
    np.testing.assert_allclose(nominal.mass_matrix(q), reference.mass_matrix(q), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nominal.gravity_vector(q), reference.gravity_vector(q), rtol=1e-12, atol=1e-9)
    paper = Scenario.load("fig6a").nominal_robot()
    assert [link.segments for link in paper.links] == [8, 8] and paper.n_elastic == 2


def test_converged_nominal_keys_override_it() -> None:
    nominal = _fig6a(structure="converged", modes=3).nominal_robot()
    reference = mm.load_robot(str(URDF)).with_structure(modes=3, shape="clamped-mass")
    assert nominal.n_elastic == 6 and nominal.coordinate_names == reference.coordinate_names
    assert {k: v.shape for k, v in nominal.flexible.items()} == dict.fromkeys(nominal.flexible, "clamped-mass")


def test_both_converged_share_the_structure_and_copy_the_coordinates() -> None:
    sc = Scenario.load("fig6a-converged")
    nominal = sc.nominal_robot()
    plant = sc.plant_robot(nominal)
    assert [link.segments for link in plant.links] == [link.segments for link in nominal.links] == [9, 12]
    assert same_structure(plant, nominal)
    np.testing.assert_array_equal(coordinate_map(plant, nominal), np.eye(nominal.nq))
    assert plant.link_mass("payload") == pytest.approx(13.0)  # [kg] fig6a's parametric error kept


def test_with_nominal_structure_equals_the_file_key() -> None:
    """Scenario.with_nominal_structure("converged") (for reproduce --nominal converged) gives the
    scenario the shipped fig6a-converged holds, bar the name."""
    derived = Scenario.load("fig6a").on_converged_plant().with_nominal_structure("converged")
    shipped = Scenario.load("fig6a-converged")
    for name in ("nominal", "plant", "controller", "path", "rest", "integrator"):
        assert derived.spec.section(name) == shipped.spec.section(name), name
    assert Scenario.load("fig6a").with_nominal_structure("nominal").spec.nominal.structure == "nominal"
    with pytest.raises(ScenarioError, match="structure must be one of nominal, converged, got 'fine'"):
        Scenario.load("fig6a").with_nominal_structure("fine")


def test_build_functions_take_the_spec() -> None:
    spec = Scenario.load("fig6a-converged").spec
    nominal = build.nominal_robot(spec)
    assert build.controller_config(spec, nominal).constraint_joints == ("joint3", "joint4")
    assert build.robot_path(spec) == URDF.resolve()


@pytest.mark.slow
@pytest.mark.parametrize("case", ["fig6a-converged", "fig6b-converged"])
def test_the_converged_cases_end_ok(case: str) -> None:
    """Both models converged, the paper's gains: ok, the three maneuvers of (19), the rest
    state the static-equilibrium solve finds (an independent computation), and the two-stage
    compensation leaving under 1 % of delta_st (docs/converged-plant.md: 0.34 % and 0.44 %)."""
    o = run(case)
    assert o.status is Status.OK, o.message
    assert o.summary["maneuvers"] == 3
    assert o.summary["rest_mismatch_m"] < 1e-8  # [m] the simulated rest vs. the solved equilibrium
    delta_st, delta_ss, final = o.summary["delta_st_m"], o.summary["delta_ss_m"], o.summary["final_error_m"]
    assert isinstance(delta_st, float) and isinstance(delta_ss, float) and isinstance(final, float)
    assert 0.01 < delta_st < 0.05 and delta_ss < 0.1 * delta_st  # [m] one stage leaves a few per cent
    assert final < 0.01 * delta_st  # [m] the second stage removes most of the rest


def test_reproduce_nominal_converged_gives_both_models_the_converged_structure(monkeypatch, tmp_path) -> None:
    """``micromacro reproduce fig6a --plant converged --nominal converged`` runs the scenario the
    shipped fig6a-converged file describes: the same [nominal] and [plant] sections."""
    import micromacro.studies.scenarios as scenarios
    from micromacro.cli import main

    ran: list[Scenario] = []

    def fake_run(sc: Scenario, **_: object) -> None:
        ran.append(sc)
        raise KeyboardInterrupt  # stop before any simulation (the CLI reports "interrupted")

    monkeypatch.setattr(scenarios, "run", fake_run)
    main(["reproduce", "fig6a", "--plant", "converged", "--nominal", "converged", "-o", str(tmp_path), "-q"])
    shipped = Scenario.load("fig6a-converged").spec
    assert len(ran) == 1
    assert ran[0].spec.nominal.structure == shipped.nominal.structure == "converged"
    assert ran[0].spec.plant.structure == shipped.plant.structure == "converged"
    main(["reproduce", "fig6a", "-o", str(tmp_path), "-q"])
    assert ran[1].spec.nominal.structure != "converged"  # the option, not the case, did it
