"""Stock arms without hand edits (issue 14): locked joints checked against Pinocchio's
buildReducedModel, the scenario keys for what differs between robots and their derived
defaults, the errors that name what to set, ``micromacro robots`` / ``run``, a sweep whose every
point fails, and the two shipped stock-arm scenarios rebuilt from the package's robot data (their
flexify command is run) and run on the exact model."""

from __future__ import annotations

import json
import logging
import math
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import REPO

import micromacro as mm
from micromacro.cli import main
from micromacro.control.paths import ArcPath
from micromacro.exceptions import ControlError, LinkNotFound, PathError, ScenarioError, URDFError
from micromacro.model.example_robots import source_urdf
from micromacro.studies.scenarios import Scenario, run

MODELS = REPO / "models"
DOCS = REPO / "docs" / "stock-arms.md"
SHIPPED = {"panda-flex": "panda_flex.urdf", "z1-flex": "z1_flex.urdf"}


# ---------------------------------------------------------------- locked joints
def _reduced(path, locks: dict[str, float]):
    """Pinocchio's own reduced model of the stock URDF: buildReducedModel at ``locks``."""
    full = pin.buildModelFromUrdf(str(path))
    q_ref = pin.neutral(full)
    ids = []
    for name, value in locks.items():
        jid = full.getJointId(name)
        q_ref[full.joints[jid].idx_q] = value
        ids.append(jid)
    return pin.buildReducedModel(full, ids, q_ref)


@pytest.mark.parametrize(
    "locks",
    [
        {"panda_joint3": 0.4, "panda_joint6": 1.9},  # revolute joints in the middle of the chain
        {"panda_joint3": -0.7, "panda_finger_joint1": 0.02},  # a prismatic joint, its mimic follows
    ],
    ids=["revolute", "prismatic+mimic"],
)
def test_locked_joints_are_pinocchios_reduced_model(locks):
    """M(q), h(q, v) and the placement of every link frame of load_robot(locked_joints=...)
    equal those of pinocchio.buildReducedModel of the stock Panda, at random states."""
    robot = mm.load_robot("example-robot-data:panda", rigid=True, locked_joints=locks)
    expected = dict(locks)
    expected.setdefault("panda_finger_joint1", 0.0)  # a gripper joint: locked by default at 0
    expected["panda_finger_joint2"] = expected["panda_finger_joint1"]  # it mimics finger 1
    assert dict(robot.locked_joints) == expected
    model = _reduced(source_urdf("panda"), expected)
    data = model.createData()
    assert robot.rigid_joints == list(model.names)[1:]
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, v = rng.uniform(-1.0, 1.0, model.nq), rng.uniform(-1.0, 1.0, model.nv)
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        np.testing.assert_allclose(robot.mass_matrix(q), m, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(robot.nonlinear_effects(q, v), pin.rnea(model, data, q, v, 0 * v), atol=1e-10)
        pin.framesForwardKinematics(model, data, q)
        for link in ("panda_hand_tcp", "panda_leftfinger", "panda_rightfinger", "panda_link5"):
            ref = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
            got = robot.frame_placement(q, link)
            np.testing.assert_allclose(got.homogeneous, ref.homogeneous, atol=1e-12)


def test_grippers_are_locked_by_default_and_said_so(caplog):
    with caplog.at_level(logging.INFO, logger="micromacro"):
        panda = mm.load_robot("example-robot-data:panda")
    assert panda.locked_by_default == ["panda_finger_joint1", "panda_finger_joint2"]
    assert panda.n_rigid == 7 and "panda_finger_joint1" not in panda.rigid_joints
    assert "gripper joint(s) locked by default: panda_finger_joint1 = 0" in caplog.text
    assert panda.end_effector_frame == "panda_hand_tcp"  # not a finger tip
    free = mm.load_robot("example-robot-data:panda", lock_grippers=False)
    assert free.n_rigid == 9 and not free.locked_joints
    # a robot made of fingers is not a gripper at the end of an arm: nothing is locked
    assert mm.load_robot("example-robot-data:finger_edu").n_rigid == 3


def test_lock_errors_name_the_joint_value_and_limits():
    with pytest.raises(URDFError, match=r"'panda_joint4': value 0.5 is outside its limits \[-3.0718, -0.0698\] rad"):
        mm.load_robot("example-robot-data:panda", locked_joints={"panda_joint4": 0.5})
    with pytest.raises(LinkNotFound, match=r"unknown joint to lock .*'panda_joint9'.*panda_joint1, panda_joint2"):
        mm.load_robot("example-robot-data:panda", locked_joints={"panda_joint9": 0.0})


def test_lock_option_on_the_commands(tmp_path, capsys):
    out = tmp_path / "panda_flex.urdf"
    args = ["flexify", "example-robot-data:panda", "--lock", "panda_joint3=0.3", "--link", "panda_link4"]
    assert main([*args, "--EI", "80", "-o", str(out)]) == 0
    assert "locked (fixed in the file): panda_joint3 = 0.3" in capsys.readouterr().out
    robot = mm.load_robot(out, rigid=True)
    stock = mm.load_robot("example-robot-data:panda", rigid=True, locked_joints={"panda_joint3": 0.3})
    q = np.linspace(-0.5, 0.5, 6)
    np.testing.assert_allclose(robot.mass_matrix(q), stock.mass_matrix(q), atol=1e-12)
    assert main(["expand", "example-robot-data:z1", "--lock", "joint6=0.1", "-o", str(tmp_path / "z1.urdf")]) == 0
    assert "locked joints: joint6 = 0.1, jointGripper = 0" in capsys.readouterr().out
    assert main(["inspect", "example-robot-data:z1", "--lock", "joint5=0.2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["configuration"]["locked_joints"] == {"joint5": 0.2, "jointGripper": 0.0}
    assert main(["inspect", "example-robot-data:z1", "--lock", "joint5"]) == 2
    assert "--lock 'joint5': expected JOINT=VALUE" in capsys.readouterr().err


def test_inspect_warns_outside_the_limits_and_reports_within_them(capsys):
    """Kinova's zero angles are outside three joints' limits: inspect says so and reports at a
    pose within them (its frequencies and sag are those of that pose)."""
    assert main(["inspect", "example-robot-data:kinova", "--json"]) == 0
    captured = capsys.readouterr()
    assert re.search(
        r"warning: the neutral configuration .* is outside the joint limits \(j2s6s200_joint_2 = 0", captured.err
    )
    d = json.loads(captured.out)
    robot = mm.load_robot("example-robot-data:kinova")
    q = np.array(list(d["configuration"]["joints"].values()))
    assert len(d["configuration"]["neutral_outside_limits"]) == 3
    assert robot.outside_limits(robot.neutral()) and not robot.outside_limits(q)
    np.testing.assert_allclose(d["end_effector"]["position_at_neutral_m"], robot.end_effector_position(q))
    assert d["end_effector"]["frame"] == "j2s6s200_end_effector"


def test_flexify_takes_example_robot_data(tmp_path):
    out = tmp_path / "ur10_flex.urdf"
    mm.flexify("example-robot-data:ur10", out, {"forearm_link": mm.FlexibleLink(EI=500.0)})
    assert mm.load_robot(out).coordinate_names[-1] == "forearm_link:mode1"


# ---------------------------------------------------------------- controller and scenario errors
def test_paper_defaults_on_another_robot_say_what_to_set():
    z1 = mm.load_robot("example-robot-data:z1")  # has joint3 and joint4, and two more macro joints
    with pytest.raises(
        ControlError, match=r"macro joints are joint1, joint2, joint5, joint6 \(4\).*locked_joints"
    ) as e:
        mm.ConstraintController(z1, ArcPath())
    assert "lock 2 of them with locked_joints" in str(e.value)
    assert "set constraint_joints (candidates: joint5, joint6" in str(e.value)
    panda = mm.load_robot("example-robot-data:panda")
    with pytest.raises(ControlError, match=r"set constraint_joints \(candidates: panda_joint6, panda_joint7"):
        mm.ConstraintController(panda, ArcPath())
    locked = mm.load_robot(
        "example-robot-data:z1", locked_joints={"joint1": 0.0, "joint3": -1.0, "joint5": 0.0, "joint6": 0.0}
    )  # joint2 and joint4 left: the default (0, 1) axes' two macro and two micro joints do not exist
    cfg = mm.ControllerConfig(constraint_joints=("joint4",), axes=(0,), micro_angles=(0.3,))
    with pytest.raises(PathError, match=r"the default ArcPath \(radius 2.25 m about the origin\) is the paper"):
        mm.ConstraintController(locked, ArcPath(), cfg)


def _scenario(tmp_path, text: str, name: str = "s.toml") -> Scenario:
    path = tmp_path / name
    path.write_text(text)
    return Scenario.load(str(path))


PANDA_HEAD = f'robot = "{MODELS / "panda_flex.urdf"}"\n'


def test_scenario_errors_name_the_key(tmp_path):
    # too many macro joints: stock Panda, three axes, joint 3 not locked
    sc = _scenario(tmp_path, 'robot = "example-robot-data:panda"\n[controller]\naxes = [0, 1, 2]\n')
    with pytest.raises(
        ScenarioError,
        match=r"macro joints are panda_joint1, panda_joint2, panda_joint3, panda_joint4 \(4\).*"
        r"\[nominal\] locked_joints",
    ):
        sc.build()
    # too few: Z1 with joint 1 locked leaves 5 joints for 3 + 3
    sc = _scenario(
        tmp_path,
        'robot = "example-robot-data:z1"\n[nominal]\nlocked_joints = {joint1 = 0.0}\n[controller]\naxes = [0, 1, 2]\n',
    )
    with pytest.raises(ScenarioError, match=r"the macro joints are joint2, joint3 \(2\).*use fewer constrained axes"):
        sc.build()
    # a payload link that does not exist: the links are listed
    sc = _scenario(tmp_path, PANDA_HEAD + "[plant]\npayload_mass = 2.0\n[controller]\naxes = [0, 1, 2]\n")
    with pytest.raises(ScenarioError, match=r"set \[plant\] payload_link \(links: panda_link0, panda_link1"):
        sc.build()
    with pytest.raises(
        ScenarioError, match=r"unknown parameter 'payload_mass' \(the robot has no link 'payload'.*panda_hand_mass"
    ):
        sc.with_values({"payload_mass": 1.0})
    # a start outside the joint limits: joint, value, limits
    tool = '[nominal]\nend_effector = {link = "panda_link8", xyz = [0.0, 0.08, 0.1]}\n'
    sc = _scenario(
        tmp_path, PANDA_HEAD + tool + "[controller]\naxes = [0, 1, 2]\ninitial_deg = {panda_joint4 = 10.0}\n"
    )
    with pytest.raises(
        ScenarioError, match=r"outside the joint limits: panda_joint4 = 0.174533 outside \[-3.0718, -0.0698\]"
    ):
        sc.build()
    # no derivable micro posture: the stock tool frame lies on joint 7's axis
    sc = _scenario(tmp_path, PANDA_HEAD + "[controller]\naxes = [0, 1, 2]\n")
    with pytest.raises(
        ScenarioError, match=r"'panda_hand_tcp' in every constrained direction.*set \[nominal\] end_effector"
    ):
        sc.build()
    # an end-effector on a link that does not exist: the links are listed
    sc = _scenario(tmp_path, PANDA_HEAD + '[nominal]\nend_effector = {link = "hand", xyz = [0, 0, 0.1]}\n')
    with pytest.raises(LinkNotFound, match=r"unknown link 'hand'; the robot has: panda_link0"):
        sc.nominal_robot()


def test_link_masses_and_payload_link(tmp_path):
    text = PANDA_HEAD + '[plant]\npayload_link = "panda_hand"\npayload_mass = 2.5\n[controller]\naxes = [0, 1, 2]\n'
    sc = _scenario(tmp_path, text)
    nominal = sc.nominal_robot()
    assert sc.plant_robot(nominal).link_mass("panda_hand") == 2.5
    assert "payload_mass" in sc.parameter_names and "panda_link7_mass" in sc.parameter_names
    plant = sc.with_values({"panda_link7_mass": 1.5, "payload_mass": 3.0}).plant_robot(nominal)
    assert plant.link_mass("panda_link7") == 1.5 and plant.link_mass("panda_hand") == 3.0
    assert plant.link_mass("panda_link6") == nominal.link_mass("panda_link6")
    # the paper robot keeps its payload_mass, its links get <link>_mass too
    fig = Scenario.load("fig6a")
    assert fig.parameter_names[0] == "payload_mass" and "link3_mass" in fig.parameter_names
    assert fig.with_values({"link3_mass": 7.0}).data["plant"]["masses"]["link3"] == 7.0


def test_derived_defaults_come_from_the_robot(tmp_path):
    """No constraint joints, micro angles or path radius in the file: the last p joints, the
    posture of best reach margin on a scan, an arc through the start pose about the base."""
    from micromacro.control.reference import micro_reach

    text = (
        f'robot = "{MODELS / "z1_flex.urdf"}"\n'
        '[nominal]\nend_effector = {link = "gripperStator", xyz = [0.0, 0.0, 0.1]}\n'
        "[controller]\naxes = [0, 1, 2]\ninitial_deg = {joint2 = 60.0, joint3 = -70.0}\n"
    )
    sc = _scenario(tmp_path, text)
    nominal = sc.nominal_robot()
    cfg = sc.controller_config(nominal)
    assert cfg.constraint_joints == ("joint4", "joint5", "joint6")
    # the scan's posture is within the limits and no grid posture beats its margin
    q = sc.start_pose(nominal, cfg)
    assert not nominal.outside_limits(np.concatenate([q, np.zeros(nominal.n_elastic)]))
    rigid, reach = nominal.rigid(), micro_reach(nominal, [3, 4, 5])

    def margin(angles):
        x = q.copy()
        x[3:6] = angles
        d = np.linalg.norm(rigid.end_effector_position(x) - rigid.end_effector_position(x, frame="joint4"))
        s = np.linalg.svd(rigid.end_effector_jacobian(x)[:, 3:6], compute_uv=False)[-1]
        return min(1 - d / reach, s / reach)

    best = margin(cfg.micro_angles)
    assert best > 0.05
    rng = np.random.default_rng(0)
    lims = np.array([nominal.joint_limits()[j] for j in cfg.constraint_joints])
    others = [margin(rng.uniform(lims[:, 0], lims[:, 1])) for _ in range(200)]
    assert best >= np.quantile(others, 0.9)  # a scan optimum, not an arbitrary posture
    path = sc.path(nominal)  # an arc about the vertical axis through the start point
    p0 = sc.start_position(nominal, cfg)
    np.testing.assert_allclose(path.position(0.0), p0, atol=1e-12)
    assert path.radius == pytest.approx(math.hypot(p0[0], p0[1])) and path.centre == (0.0, 0.0, p0[2])


# ---------------------------------------------------------------- shipped scenarios
def _flexify_command(case: str) -> list[str]:
    """The flexify command written in the scenario file's header (``#   micromacro flexify ...``)."""
    lines = (MODELS / f"{case}.toml").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("#   micromacro flexify"))
    text = ""
    for line in lines[start:]:
        text += line.lstrip("#").strip().rstrip("\\") + " "
        if not line.rstrip().endswith("\\"):
            break
    return shlex.split(text)


@pytest.mark.parametrize("case", sorted(SHIPPED))
def test_shipped_stock_scenario_is_built_from_the_robot_data_and_runs(case, tmp_path):
    """The scenario's flexify command, run on the package's robot data, writes the shipped URDF
    byte for byte; the scenario runs on it (plant = nominal model) to ``ok`` with the path error
    of the designed error dynamics from a zero start: below 1e-6 m."""
    cmd = _flexify_command(case)
    assert cmd[:2] == ["micromacro", "flexify"] and cmd[2].startswith("example-robot-data:")
    out = tmp_path / SHIPPED[case]
    cmd[cmd.index("-o") + 1] = str(out)
    assert main(cmd[1:]) == 0
    assert out.read_bytes() == (MODELS / SHIPPED[case]).read_bytes()
    shutil.copy(MODELS / f"{case}.toml", tmp_path / f"{case}.toml")
    o = run(str(tmp_path / f"{case}.toml"), check_static=False)
    assert o.status == "ok", o.message
    assert o.summary["peak_error_m"] < 1e-6 and o.summary["final_error_m"] < 1e-8
    assert o.summary["peak_macro_deviation_m"] > 5e-3  # the flexible link did bend: the micro arm had work


# ---------------------------------------------------------------- commands
def test_robots_command_lists_and_caches(tmp_path, monkeypatch, capsys):
    import micromacro.model.example_robots as er

    monkeypatch.setenv("MICROMACRO_CACHE", str(tmp_path))
    few = {k: v for k, v in er.available_robots().items() if k in ("panda", "z1", "ur5", "double_pendulum")}
    monkeypatch.setattr(er, "available_robots", lambda: few)
    assert main(["robots", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in first["robots"]}
    assert first["cached"] is False and sorted(rows) == sorted(few)
    assert rows["panda"]["joints"] == 9 and rows["panda"]["actuated"] == 7 and rows["panda"]["loads"]
    assert rows["panda"]["locked_by_default"] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert rows["z1"]["end_effector"] == "gripperStator"
    assert main(["robots"]) == 0
    text = capsys.readouterr().out
    assert "read from the cache" in text and re.search(r"^panda\s+9 yes\s+panda_hand_tcp", text, re.M)


def _fig3a(tmp_path, settle: str = "2.0") -> Path:
    """fig3a with the robot file's absolute path, a short settling time and a loose rest test."""
    text = (MODELS / "fig3a.toml").read_text()
    text = text.replace('robot = "micro_macro_4link.urdf"', f'robot = "{MODELS / "micro_macro_4link.urdf"}"')
    text = text.replace("settle = 15.0", f"settle = {settle}").replace("velocity = 1e-6", "velocity = 1e-2")
    path = tmp_path / "cheap.toml"
    path.write_text(text)
    return path


def test_run_command(tmp_path, capsys):
    """``micromacro run FILE.toml`` runs the file (status, table, results) and first prints what
    it derived or read: the robot, end-effector, locked joints, constraint joints and posture."""
    case = _fig3a(tmp_path)
    assert main(["run", str(case), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "fig3a: robot micro_macro_4link, end-effector end_effector, locked joints: none" in out
    assert "constraint joints joint3, joint4 at -70.0, 110.0 deg" in out
    assert re.search(r"^fig3a\s+ok\s", out, re.M) and (tmp_path / "fig3a.npz").is_file()
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert f"scenario file {tmp_path / 'none.toml'} not found" in capsys.readouterr().err  # a file, not a case


def test_sweep_whose_every_point_fails_exits_nonzero(tmp_path, capsys):
    """fig3a at motion times of 0.5 and 0.8 s: the macro arm deviates farther than the micro arm
    reaches, every point is out-of-reach, and the command exits 1."""
    case = _fig3a(tmp_path, settle="1.0")
    args = ["sweep", str(case), "--vary", "motion_time=0.5:0.8:2", "--workers", "1", "--json"]
    assert main([*args, "--out", str(tmp_path / "s")]) == 1
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["all_failed"] and summary["failed"] == summary["points"] == 2
    assert "every point failed" in captured.err


# ---------------------------------------------------------------- the docs walkthrough
def _bash_blocks(path) -> list[str]:
    text = path.read_text()
    return re.findall(r"<!-- tested-by: tests/test_stock_arms.py -->\n```bash\n(.*?)```", text, re.S)


@pytest.mark.slow
def test_docs_walkthrough_runs_as_written(tmp_path):
    """Every bash block of docs/stock-arms.md marked as tested here runs, as written, in a fresh
    directory (the TOML block written there as the file it names first)."""
    blocks = _bash_blocks(DOCS)
    assert len(blocks) >= 3
    toml = re.search(r"```toml\n# (\S+\.toml)\n(.*?)```", DOCS.read_text(), re.S)
    assert toml is not None
    (tmp_path / toml.group(1)).write_text(f"# {toml.group(1)}\n{toml.group(2)}")
    exe = shutil.which("micromacro", path=str(Path(sys.executable).parent)) or shutil.which("micromacro")
    outputs = []
    for block in blocks:
        for line in [ln for ln in block.splitlines() if ln.strip() and not ln.startswith("#")]:
            argv = shlex.split(line)
            assert argv[0] == "micromacro", line
            done = subprocess.run([exe, *argv[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, f"{line}: {done.stderr[-2000:]}"
            outputs.append(done.stdout)
    name = Scenario.load(str(tmp_path / toml.group(1))).name
    assert (tmp_path / "results" / f"{name}.npz").is_file()
    assert re.search(rf"^{re.escape(name)}\s+ok\s", outputs[-1], re.M), outputs[-1]
