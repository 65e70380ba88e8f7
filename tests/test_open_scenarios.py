"""Scenarios of the plant under the other controllers ([controller] kind): the shipped free-response
and spin-up cases end ok through the command line, the free response is the locked arm released
from its own static sag (checked against the robot's static equilibrium and energy), and bad
scenario input gets one line naming the key."""

from __future__ import annotations

import json

import numpy as np
import pytest

from micromacro import cli
from micromacro.exceptions import ScenarioError
from micromacro.results.result import SimulationResult
from micromacro.studies.scenarios import Scenario, models_dir
from micromacro.studies.scenarios import run as run_scenario

ROBOT = (models_dir() / "micro_macro_4link.urdf").as_posix()


@pytest.mark.parametrize("case", ["free-response", "spinup"])
def test_the_shipped_case_ends_ok_through_the_command_line(case, tmp_path, capsys):
    assert cli.main(["run", case, "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)["cases"][case]
    assert report["status"] == "ok"
    res = SimulationResult.load(tmp_path / f"{case}.npz")
    frame = "payload" if case == "free-response" else "tip"
    assert res.frames[frame].shape == (len(res.t), 3)
    assert (tmp_path / f"{case}.png").is_file()
    assert res.metadata["integrator"]["method"] == "DOP853"  # auto: the plant alone is not stiff


def test_the_free_response_starts_at_the_sag_and_keeps_its_energy():
    """At t = 0 the arm is at rest at its static equilibrium under gravity (the robot's own
    solve); released with gravity off and no damping, its energy (kinetic + elastic) stays the
    energy stored at the start."""
    sc = Scenario.load("free-response")
    out = run_scenario(sc)
    assert out.status == "ok", out.message
    res = out.result
    nominal = sc.nominal_robot()
    plant = sc.plant_robot(nominal)
    sag = plant.with_parameters(gravity=True).static_equilibrium(plant.neutral())
    np.testing.assert_allclose(res.q[0], sag, rtol=0, atol=1e-12)
    assert np.abs(res.v[0]).max() == 0.0
    energy = np.array([plant.energy(q, v) for q, v in zip(res.q, res.v, strict=True)])
    assert np.abs(energy - energy[0]).max() < 1e-6 * energy[0]
    assert np.ptp(res.frames["payload"][:, 1]) > 0.01  # it does vibrate (tens of mm)


def _scenario(tmp_path, text: str) -> Scenario:
    path = tmp_path / "s.toml"
    path.write_text(f'robot = "{ROBOT}"\n' + text)
    return Scenario.load(str(path))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[controller]\nkind = "spin"\n', r"\[controller\] kind must be one of 'constraint'"),
        ('[controller]\nkind = "none"\n', r"needs \[run\] t_final"),
        ('[controller]\nkind = "none"\n[run]\nt_final = 1.0\n[path]\ntype = "arc"\n', r"\[path\] is for the paper"),
        ('[controller]\nkind = "pd"\nkp = 100.0\n[run]\nt_final = 1.0\n', r"\[controller\] kp is not a setting"),
        ('[controller]\nkind = "pd"\n[run]\nt_final = 1.0\n', r"needs \[controller\] joint_kp"),
        ('[controller]\nkind = "prescribed"\n[run]\nt_final = 1.0\n', r"needs \[controller\] motion"),
        ('[controller]\nkind = "open-loop"\ntimes = [0.0]\n[run]\nt_final = 1.0\n', r"times = \[...\]"),
        ('compensation = "delta_st"\n[controller]\nkind = "none"\n[run]\nt_final = 1.0\n', r"needs kind"),
        ("[run]\nt_final = 1.0\n", r"\[run\] is for the other controller kinds"),
        ("[controller]\njoint_kp = 1.0\n", r"\[controller\] joint_kp is for the other controller kinds"),
        ('[controller]\nkind = "none"\n[run]\nt_final = -1.0\n', r"\[run\] t_final"),
        ('[controller]\nkind = "none"\n[run]\nt_final = 1.0\n[output]\nframes = "tip"\n', r"list of frame names"),
    ],
)
def test_bad_scenario_input_names_the_key(tmp_path, text, match):
    with pytest.raises(ScenarioError, match=match):
        _scenario(tmp_path, text)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            '[controller]\nkind = "prescribed"\n'
            'motion = { link1 = { profile = "spin-up", rate = 1.0, ramp_time = 1.0 } }\n',
            "'link1' is not a joint of the robot",
        ),
        (
            '[controller]\nkind = "prescribed"\nmotion = { joint1 = { profile = "spin-up", rate = 1.0 } }\n',
            "takes rate .* and ramp_time",
        ),
        (
            '[controller]\nkind = "open-loop"\ntimes = [0.0, 1.0]\ntorques = { joint9 = [1.0, 2.0] }\n',
            "'joint9' is not an actuator",
        ),
        ('[controller]\nkind = "open-loop"\ntimes = [0.0, 1.0]\ntorques = { joint1 = [1.0] }\n', "torques.joint1"),
        ('[controller]\nkind = "none"\n[start]\ninitial_deg = { joint7 = 1.0 }\n', "'joint7' is not a joint"),
        ('[controller]\nkind = "none"\n[output]\nframes = ["nowhere"]\n', "nowhere"),
    ],
)
def test_bad_values_end_the_run_with_one_line(tmp_path, text, match):
    sc = _scenario(tmp_path, text + "[run]\nt_final = 0.05\n")
    out = run_scenario(sc)
    assert out.status == "error"
    assert "\n" not in out.message
    assert __import__("re").search(match, out.message), out.message
