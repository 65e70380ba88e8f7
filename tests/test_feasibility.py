"""The feasibility check before a run (issue 29, micromacro.studies.feasibility): a path out of the
arm's reach is refused in a fraction of a second with a message naming the keys to change and the
direction, by the same rule as the run's own reference solve (which refuses it too, at the same
point); every shipped case passes; the stock talos_arm and UR10 of example-robot-data, flexified
as docs/stock-arms.md shows, pass or are refused naming a key. The numbers are checked against the
paper arm's planar geometry read from its URDF, not against what the check printed."""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

import micromacro as mm
from micromacro.cli import main
from micromacro.exceptions import PathError, ScenarioError
from micromacro.studies.feasibility import Feasibility, check_feasibility
from micromacro.studies.scenarios import Scenario, available_cases

MODELS = REPO / "models"
ARC = 'type = "arc"\nradius = 2.25                        # [m]\ntheta_f_deg = 45.0                   # [deg]\n'


def _variant(tmp_path: Path, name: str, edits: dict[str, str], case: str = "fig3a") -> Path:
    """``models/<case>.toml`` with each ``old -> new`` of ``edits`` applied (each must be there),
    its robot by absolute path, written as ``<name>.toml``."""
    text = (MODELS / f"{case}.toml").read_text()
    robot = re.search(r'^robot = "([^"]+)"', text, re.M)
    assert robot is not None
    text = text.replace(robot.group(0), f'robot = "{MODELS / robot.group(1)}"')
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(f'name = "{case}"', f'name = "{name}"'))
    return path


def _paper_lengths() -> list[float]:
    """The paper arm's link lengths [m] from its URDF: joint1 -> joint2 -> joint3 -> joint4 ->
    end-effector (the x offsets of the joints' and the end-effector mount's origins)."""
    root = ET.parse(MODELS / "micro_macro_4link.urdf").getroot()
    x = {j.get("name"): float(j.find("origin").get("xyz").split()[0]) for j in root.findall("joint")}
    return [x["joint2"], x["joint3"], x["joint4"], x["end_effector_mount"]]


def _macro_reach(micro_deg: tuple[float, float]) -> float:
    """The farthest the paper arm reaches from joint1 [m] with joint3, joint4 held at ``micro_deg``:
    l1 + |w|, w the vector from joint2 to the end-effector in link 2's frame (planar geometry)."""
    l1, l2, l3, l4 = _paper_lengths()
    a3, a4 = (math.radians(a) for a in micro_deg)
    w = np.array([l2, 0.0]) + l3 * np.array([math.cos(a3), math.sin(a3)])
    w += l4 * np.array([math.cos(a3 + a4), math.sin(a3 + a4)])
    return l1 + float(np.linalg.norm(w))


def _number(pattern: str, text: str) -> float:
    found = re.search(pattern, text)
    assert found is not None, (pattern, text)
    return float(found.group(1))


def _late(path: Path) -> PathError:
    """The run's own refusal: the controller's reference solve on the nominal model."""
    sc = Scenario.load(str(path))
    with pytest.raises(PathError) as late:
        sc.controller(sc.nominal_robot())
    return late.value


# ---------------------------------------------------------------- the paper arm out of reach
def test_an_arc_beyond_the_full_reach_is_refused_naming_the_radius_and_the_run_refuses_it_too(tmp_path):
    """radius 3 m > l1 + l2 + l3 + l4 = 2.5 m: refused by the reach bound, the excess stated and
    "[path] radius smaller (by about 0.5 m)" first; the run's reference refuses the same point."""
    path = _variant(tmp_path, "far", {"radius = 2.25 ": "radius = 3.0 "})
    total = sum(_paper_lengths())
    with pytest.raises(ScenarioError) as early:
        check_feasibility(str(path))
    message = str(early.value)
    assert early.value.key == "path.radius"
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert _number(r"([\d.]+) m beyond the arm's full reach", message) == pytest.approx(3.0 - total, abs=1e-3)
    assert _number(r"full reach ([\d.]+) m", message) == pytest.approx(total, abs=1e-3)
    assert f"[path] radius smaller (by about {3.0 - total:.2g} m)" in message
    assert "[nominal] end_effector" in message
    late = _late(path)
    assert late.time == 0.0  # the first point: the one refused early
    assert "[path] radius" in str(late) and "micromacro check" in str(late)  # the late message names the keys


def test_an_arc_beyond_the_reach_at_the_micro_posture_is_refused_by_how_much_and_the_posture_that_fixes_it(tmp_path):
    """radius 2.4 m: within the full reach 2.5 m, beyond l1 + |w| with joint3, joint4 at -70, 110
    deg (2.279 m): refused by the reference solve, 2.4 - 2.279 m out; the micro posture it proposes
    reaches farther (planar geometry) and the run's reference then solves the whole arc."""
    path = _variant(tmp_path, "wide", {"radius = 2.25 ": "radius = 2.4 "})
    reach = _macro_reach((-70.0, 110.0))
    with pytest.raises(ScenarioError) as early:
        check_feasibility(str(path))
    message = str(early.value)
    assert early.value.key == "path.radius"
    assert _number(r"is ([\d.]+) m out of the macro arm's reach", message) == pytest.approx(2.4 - reach, abs=1e-3)
    assert f"[path] radius smaller (by about {2.4 - reach:.2g} m)" in message
    assert _late(path).time == 0.0
    found = re.search(r"\[controller\] micro_angles_deg = \[([-\d.]+), ([-\d.]+)\]", message)
    assert found is not None and "every path point is then within reach" in message
    posture = (float(found.group(1)), float(found.group(2)))
    assert _macro_reach(posture) >= 2.4 - 1e-3  # it does reach the arc
    fixed = _variant(
        tmp_path,
        "wide-fixed",
        {"radius = 2.25 ": "radius = 2.4 ", "[-70.0, 110.0]": f"[{posture[0]}, {posture[1]}]"},
    )
    assert isinstance(check_feasibility(str(fixed)), Feasibility)
    sc = Scenario.load(str(fixed))
    sc.controller(sc.nominal_robot())  # the run's reference solves it too


def test_a_line_leaving_the_reach_mid_path_names_the_end_and_where_it_leaves(tmp_path):
    """A line from 2.06 m to 2.45 m from joint1: it leaves the annulus of radius l1 + |w| at the
    share s* of its length (solved from the geometry); the check says "[path] end closer to the
    start" with that share, the worst point (the end) and how far out, and the run's reference
    fails at the same time."""
    start, end = np.array([2.0, 0.5]), np.array([2.4, 0.5])
    path = _variant(tmp_path, "line", {ARC: 'type = "line"\nstart = [2.0, 0.5, 0.0]\nend = [2.4, 0.5, 0.0]\n'})
    reach = _macro_reach((-70.0, 110.0))
    d = end - start  # |start + s d| = reach
    a, b, c = d @ d, 2 * start @ d, start @ start - reach**2
    s_star = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    with pytest.raises(ScenarioError) as early:
        check_feasibility(str(path))
    message = str(early.value)
    assert early.value.key == "path.end"
    share = _number(r"within reach for (\d+)% of its length", message) / 100
    assert share == pytest.approx(s_star, abs=0.015)  # the last point solved, 201 samples, to 1 %
    assert _number(r"up to ([\d.]+) m out", message) == pytest.approx(np.linalg.norm(end) - reach, abs=1e-3)
    t_early = _number(r"leaves the macro arm's reach at t = ([\d.]+) s", message)
    w = math.pi * 0.5  # fig3a's w_over_pi = 0.5: s(t) = (1 - cos w t) / 2 crosses s* at
    assert 0.5 * (1 - math.cos(w * t_early)) > s_star > 0.5 * (1 - math.cos(w * (t_early - 0.01)))
    assert _late(path).time == pytest.approx(t_early, abs=5e-4)


def test_a_start_pose_outside_the_limits_names_the_joint_its_limit_and_the_key(tmp_path):
    """joint4 at 200 deg ([controller] micro_angles_deg) and joint1 at 190 deg (initial_deg),
    beyond the URDF's +-3.14159 rad: each named with its limit, the key and the direction."""
    root = ET.parse(MODELS / "micro_macro_4link.urdf").getroot()
    upper = {
        j.get("name"): math.degrees(float(j.find("limit").get("upper")))
        for j in root.iter("joint")
        if j.find("limit") is not None
    }
    micro = _variant(tmp_path, "micro", {"[-70.0, 110.0]": "[-70.0, 200.0]"})
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(micro))
    assert e.value.key == "controller.micro_angles_deg"
    assert "joint 'joint4' at 200 deg" in str(e.value)
    assert f"upper limit {upper['joint4']:.4g} deg" in str(e.value) and "at most" in str(e.value)
    macro = _variant(tmp_path, "macro", {"measurement = ": "initial_deg = { joint1 = 190.0 }\nmeasurement = "})
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(macro))
    assert e.value.key == "controller.initial_deg"
    assert "joint 'joint1' at 190 deg" in str(e.value) and f"upper limit {upper['joint1']:.4g} deg" in str(e.value)


def test_the_reference_rates_against_the_urdf_limit_stop_refuses_warn_reports(tmp_path):
    """w = 5 pi on the 45 deg arc about joint1: joint1 turns at phi' = theta_f w sin(w t) / 2, peak
    theta_f w / 2 = 6.17 rad/s > the URDF's 5 rad/s (the arm's shape is fixed on an arc about its
    base). "stop": refused naming [path] w_over_pi and the factor; "warn": a warning and the
    negative margin."""
    vmax = 5.0
    peak = math.radians(45.0) * 5 * math.pi / 2
    edits = {"w_over_pi = 0.5 ": "w_over_pi = 5.0 ", "[integrator]": '[limits]\nvelocities = "stop"\n\n[integrator]'}
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(_variant(tmp_path, "fast", edits)))
    assert e.value.key == "path.w_over_pi"
    assert "joint 'joint1'" in str(e.value) and f"at most {vmax / peak:.2g} times" in str(e.value)
    edits['velocities = "stop"'] = 'velocities = "warn"'
    report = check_feasibility(str(_variant(tmp_path, "fast-warn", edits)))
    assert report.margin("reference rates") == pytest.approx(vmax - peak, abs=2e-3)
    assert len(report.warnings) == 1 and "joint 'joint1'" in report.warnings[0]
    slow = _variant(
        tmp_path, "slow", {"[integrator]": '[limits]\nvelocities = "stop"\npositions = "stop"\n\n[integrator]'}
    )
    ok = check_feasibility(str(slow))
    assert ok.margin("reference rates") == pytest.approx(vmax - math.radians(45.0) * 0.5 * math.pi / 2, abs=2e-3)
    assert ok.margin("reference positions") > 0


def test_the_reference_positions_beyond_a_limit_are_refused(tmp_path):
    """An arc of 400 deg about joint1 turns it by 400 deg: beyond its range [-180, 180] deg
    whatever the start, refused with [limits] positions = "stop"."""
    edits = {
        "theta_f_deg = 45.0 ": "theta_f_deg = 400.0 ",
        "[integrator]": '[limits]\npositions = "stop"\n\n[integrator]',
    }
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(_variant(tmp_path, "round", edits)))
    assert e.value.key == "path" and "joint 'joint1'" in str(e.value) and '[limits] positions = "warn"' in str(e.value)


# ---------------------------------------------------------------- every shipped case passes
@pytest.mark.parametrize("case", available_cases())
def test_every_shipped_case_passes(case):
    """No simulation: the checks of its kind pass with positive margins."""
    report = check_feasibility(case)
    assert report.scenario == case and report.checks
    assert all(c.margin > 0 for c in report.checks), report
    names = [c.name for c in report.checks]
    if report.kind == "constraint":
        assert names[0] == "start pose" and "rigid reference" in names and report.points > 1
    else:
        assert names == ["start pose"] and report.points == 0


def test_fig3a_margins_from_its_geometry():
    """fig3a: the 2.25 m arc about joint1 leaves 2.5 - 2.25 m of the full reach; the start pose's
    closest limit is joint4's (110 deg against pi)."""
    report = check_feasibility("fig3a")
    assert report.margin("reach") == pytest.approx(sum(_paper_lengths()) - 2.25, abs=1e-9)
    assert report.margin("start pose") == pytest.approx(3.14159 - math.radians(110.0), abs=1e-9)
    assert "joint4" in str(report)


# ---------------------------------------------------------------- the command
def test_check_command_prints_the_margins_or_the_one_line_refusal(tmp_path, capsys):
    assert main(["check", "fig3a"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("fig3a: feasible") and "reach: margin 0.25 m" in out
    assert main(["check", "fig3a", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["feasible"] and [c["name"] for c in data["checks"]][:2] == ["start pose", "reach"]
    far = _variant(tmp_path, "far", {"radius = 2.25 ": "radius = 3.0 "})
    assert main(["check", str(far)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("micromacro check: error: ") and "\n" not in err and "[path] radius smaller" in err


# ---------------------------------------------------------------- stock arms: talos_arm, UR10
@pytest.fixture(scope="module")
def arms(tmp_path_factory) -> Path:
    """talos_arm with a flexible upper arm, UR10 with a flexible forearm (docs/stock-arms.md)."""
    d = tmp_path_factory.mktemp("arms")
    mm.flexify("example-robot-data:talos_arm", d / "talos_flex.urdf", {"arm_left_3_link": mm.FlexibleLink(EI=200.0)})
    mm.flexify("example-robot-data:ur10", d / "ur10_flex.urdf", {"forearm_link": mm.FlexibleLink(EI=500.0)})
    return d


TALOS_ARC = """name = "talos-arc"
robot = "talos_flex.urdf"

[path]
type = "arc"                      # radius derived: about the world z axis, through the start point

[controller]
axes = [0, 1, 2]
constraint_joints = ["arm_left_4_joint", "arm_left_5_joint", "arm_left_6_joint"]   # not the spherical wrist
reference_grid = 50
"""

TALOS_PLANAR = """name = "talos-planar"
robot = "talos_flex.urdf"

[nominal]
locked_joints = { arm_left_3_joint = 0.0, arm_left_5_joint = 0.0 }

[path]
type = "line"
relative = true
start = [0.0, 0.0, 0.0]
end = [0.05, 0.0, 0.05]

[controller]
axes = [0, 2]
initial_deg = { arm_left_2_joint = 20.0, arm_left_4_joint = -60.0 }
reference_grid = 50
"""

UR10_LINE = """name = "ur10-line"
robot = "ur10_flex.urdf"

[nominal]
end_effector = { link = "wrist_3_link", xyz = [0.0, 0.0922, 0.15], name = "tool" }

[path]
type = "line"
relative = true
start = [0.0, 0.0, 0.0]
end = END

[controller]
axes = [0, 1, 2]
initial_deg = { shoulder_lift_joint = -45.0, elbow_joint = 80.0 }
reference_grid = 50
"""


def _arm(arms: Path, name: str, text: str) -> Path:
    path = arms / f"{name}.toml"
    path.write_text(text)
    Scenario.load(str(path)).preflight()  # the names are right: what follows is the feasibility
    return path


def test_talos_arm_an_arc_about_the_world_z_axis_is_refused_naming_the_radius(arms):
    """The issue's talos_arm: the derived arc turns about the world z axis, about which no joint of
    the arm turns; refused at its second point, naming [path] radius and centre first."""
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(_arm(arms, "talos-arc", TALOS_ARC)))
    assert e.value.key == "path.radius" and "[path] radius and centre" in str(e.value)
    assert _number(r"leaves the macro arm's reach at t = ([\d.]+) s", str(e.value)) == pytest.approx(0.2)


def test_talos_arm_a_planar_line_passes(arms):
    report = check_feasibility(str(_arm(arms, "talos-planar", TALOS_PLANAR)))
    assert report.points == 51 and all(c.margin > 0 for c in report.checks)


def test_ur10_a_line_within_reach_passes_and_one_beyond_names_the_end(arms):
    report = check_feasibility(str(_arm(arms, "ur10-near", UR10_LINE.replace("END", "[0.1, 0.1, -0.05]"))))
    assert report.margin("reach") > 0 and report.margin("rigid reference") > 0
    with pytest.raises(ScenarioError) as e:
        check_feasibility(str(_arm(arms, "ur10-far", UR10_LINE.replace("END", "[0.2, 0.2, -0.1]"))))
    assert e.value.key == "path.end" and "[path] end closer to the start" in str(e.value)


@pytest.mark.slow
def test_stock_arms_refused_early_are_refused_by_the_run_at_the_same_point(arms):
    """The run's reference (sag-corrected, on the flexible model) fails where the check did."""
    for name, text in (("talos-arc", TALOS_ARC), ("ur10-far", UR10_LINE.replace("END", "[0.2, 0.2, -0.1]"))):
        path = _arm(arms, name, text)
        with pytest.raises(ScenarioError) as e:
            check_feasibility(str(path))
        t = _number(r"leaves the macro arm's reach at t = ([\d.]+) s", str(e.value))
        assert _late(path).time == pytest.approx(t, abs=5e-4)
