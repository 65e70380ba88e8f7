"""``micromacro flexify`` / ``inspect`` and robots of example-robot-data: round trips through
yourdfpy and Pinocchio's rigid parser, byte-identical re-runs, everything else of the URDF kept,
and bad input naming the offending item."""

from __future__ import annotations

import argparse
import copy
import importlib.metadata
import itertools
import json
import shlex
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from conftest import REPO

import micromacro as mm
from micromacro import FlexibleLink
from micromacro.cli import flexify as cli_flexify
from micromacro.cli import inspect as cli_inspect
from micromacro.exceptions import LinkNotFound, ParameterError, URDFError
from micromacro.model.example_robots import available_robots, data_dir, example_robot_urdf, source_urdf
from micromacro.model.urdf import TAG, child_joints, parse_urdf, read_flexible, tree_bytes

UR5_FLEX = REPO / "models" / "ur5_flex.urdf"
UR5_LINKS = (
    "base_link, shoulder_link, upper_arm_link, forearm_link, wrist_1_link, wrist_2_link, "
    "wrist_3_link, ee_link, base, tool0, world"
)
# the command documented in models/ur5-flex.toml that wrote models/ur5_flex.urdf
UR5_FLEX_COMMAND = (
    'flexify example-robot-data:ur5 --add-frame end_effector wrist_3_link "0 0.0823 0.15" '
    "--link upper_arm_link --EI 400 --EI-transverse 400 --damping 0.02 "
    "--link forearm_link --EI 150 --EI-transverse 150 --damping 0.02 -o {out}"
)

# a URDF with everything a flexify must keep: materials, meshes, limits, dynamics, extra tags
EXTRAS_URDF = """<?xml version="1.0"?>
<robot name="extras">
  <!-- the vendor's note: kept by flexify -->
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>
  <link name="base">
    <visual><geometry>
      <mesh filename="package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae" scale="1 1 1"/>
    </geometry></visual>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="80" velocity="3"/>
    <dynamics damping="0.1" friction="0.05"/>
    <safety_controller soft_lower_limit="-2.4" soft_upper_limit="2.4" k_position="10" k_velocity="1"/>
  </joint>
  <link name="arm">
    <inertial><origin xyz="0.3 0 0" rpy="0 0 0"/><mass value="3.0"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.09"/></inertial>
    <visual><origin xyz="0.3 0 0" rpy="0 0 0"/><geometry><box size="0.6 0.05 0.05"/></geometry>
      <material name="steel"/></visual>
    <collision><geometry><cylinder radius="0.03" length="0.6"/></geometry></collision>
  </link>
  <joint name="elbow" type="continuous">
    <parent link="arm"/><child link="hand"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <link name="hand">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="hand"/><child link="tool"/><origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"><inertial><mass value="0.2"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>
  <transmission name="shoulder_trans"><type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>EffortJointInterface</hardwareInterface></joint></transmission>
  <gazebo reference="arm"><selfCollide>true</selfCollide><mu1>0.2</mu1></gazebo>
  <my_vendor_tag answer="42">kept verbatim</my_vendor_tag>
</robot>
"""


def cli(argv: list[str] | str) -> int:
    """Run ``micromacro flexify`` / ``inspect`` through their own parsers (their add_parser)."""
    parser = argparse.ArgumentParser(prog="micromacro")
    sub = parser.add_subparsers(dest="command", required=True)
    cli_flexify.add_parser(sub)
    cli_inspect.add_parser(sub)
    args = parser.parse_args(shlex.split(argv) if isinstance(argv, str) else argv)
    return args.func(args)


def without_flexible(path: Path) -> bytes:
    tree = parse_urdf(path)
    for el in tree.getroot().findall(TAG):
        tree.getroot().remove(el)
    return tree_bytes(tree)


def trimmed_ur5(after: str) -> ET.ElementTree:
    """The UR5 of example-robot-data with every link and joint beyond ``after`` removed."""
    tree = parse_urdf(source_urdf("ur5"))
    root = tree.getroot()
    stack = list(child_joints(root, after))
    gone: set[str] = set()
    while stack:
        j = stack.pop()
        child = j.find("child").get("link")
        gone.add(child)
        stack += child_joints(root, child)
        root.remove(j)
    for lk in root.findall("link"):
        if lk.get("name") in gone:
            root.remove(lk)
    return tree


# ---------------------------------------------------------------- example-robot-data
def test_example_robot_data_located_and_named():
    d = data_dir()
    assert (d / "package.xml").is_file() and (d / "robots").is_dir()
    dist = importlib.metadata.distribution("example-robot-data")
    assert str(d).startswith(str(Path(str(dist.locate_file(""))).resolve()))
    robots = available_robots()
    assert robots["ur5"].name == "ur5_robot.urdf" and robots["panda"].name == "panda.urdf"
    with pytest.raises(URDFError, match=r"unknown example-robot-data robot 'ur6'; available: .*panda.*\bur5\b"):
        example_robot_urdf("ur6")
    with pytest.raises(URDFError, match="unknown example-robot-data robot 'nope'"):
        mm.load_robot("example-robot-data:nope")


def test_example_robot_meshes_resolve_for_the_viewer():
    path = example_robot_urdf("ur5")
    meshes = [m.get("filename") for m in parse_urdf(path).getroot().iter("mesh")]
    assert meshes and all(Path(m).is_absolute() and Path(m).is_file() for m in meshes)
    robot = mm.load_robot("example-robot-data:ur5")
    assert robot.coordinate_names[:3] == ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
    geom = pin.buildGeomFromUrdf(robot.model, str(path), pin.GeometryType.VISUAL)
    assert geom.ngeoms >= 6 and all(Path(g.meshPath).is_file() for g in geom.geometryObjects)
    # the committed flexified copy keeps package:// in the file; loading resolves it
    assert "package://example-robot-data/" in UR5_FLEX.read_text()
    flex = mm.load_robot(UR5_FLEX)
    loaded = [m.get("filename") for m in parse_urdf(flex.source_xml).getroot().iter("mesh")]
    assert len(loaded) == len(meshes) and all(Path(m).is_file() for m in loaded)


# ---------------------------------------------------------------- round trips
def test_flexify_round_trip_keeps_everything_else(tmp_path):
    src = tmp_path / "extras.urdf"
    src.write_text(EXTRAS_URDF)
    out = tmp_path / "extras_flex.urdf"
    cli(f"flexify {src} --link arm --EI 300 --EI-transverse 120 --modes 2 --segments 6 --damping 0.01 -o {out}")
    # nothing but the <flexible> element added: materials, meshes, limits, extra tags verbatim
    assert without_flexible(out) == tree_bytes(parse_urdf(src))
    assert read_flexible(parse_urdf(out)) == {
        "arm": FlexibleLink(EI=300.0, EI_transverse=120.0, modes=2, segments=6, damping=0.01)
    }
    text = out.read_text()
    for kept in (
        '<material name="steel">',
        "safety_controller",
        "my_vendor_tag",
        "kept verbatim",
        "mu1",
        "<!-- the vendor's note: kept by flexify -->",
    ):
        assert kept in text
    # yourdfpy and Pinocchio's rigid parser load it as the rigid robot
    y = yourdfpy.URDF.load(str(out), load_meshes=False, build_collision_scene_graph=False)
    assert set(y.link_map) == {"base", "arm", "hand", "tool"} and y.joint_map["shoulder"].limit.effort == 80
    assert float(y.joint_map["shoulder"].dynamics.damping) == pytest.approx(0.1)
    model = pin.buildModelFromUrdf(str(out))
    assert list(model.names)[1:] == ["shoulder", "elbow"]
    robot = mm.load_robot(out)
    assert robot.coordinate_names[2:] == ["arm:mode1", "arm:mode2", "arm:mode1b", "arm:mode2b"]


def test_flexify_ur5_loads_in_yourdfpy_and_pinocchio(tmp_path):
    out = tmp_path / "ur5_flex.urdf"
    cli(
        f"flexify example-robot-data:ur5 --link upper_arm_link --EI 400 --EI-transverse 300 "
        f"--link forearm_link --EI 150 --shape clamped-mass --segments 5 -o {out}"
    )
    assert without_flexible(out) == tree_bytes(parse_urdf(source_urdf("ur5")))
    y = yourdfpy.URDF.load(str(out), load_meshes=False, build_collision_scene_graph=False)
    src = yourdfpy.URDF.load(str(source_urdf("ur5")), load_meshes=False, build_collision_scene_graph=False)
    assert set(y.link_map) == set(src.link_map) and set(y.joint_map) == set(src.joint_map)
    rigid = pin.buildModelFromUrdf(str(out))
    assert list(rigid.names) == list(pin.buildModelFromUrdf(str(source_urdf("ur5"))).names)
    robot = mm.load_robot(out)
    assert robot.n_elastic == 3 and robot.flexible["forearm_link"].shape == "clamped-mass"


def test_flexify_twice_is_byte_identical(tmp_path):
    links = {
        "upper_arm_link": FlexibleLink(EI=400.0, EI_transverse=400.0, damping=0.02),
        "forearm_link": FlexibleLink(EI=150.0, modes=2, segments=6),
    }
    src = source_urdf("ur5")
    a, b, c = tmp_path / "a.urdf", tmp_path / "b.urdf", tmp_path / "c.urdf"
    mm.flexify(src, a, links)
    mm.flexify(src, b, dict(reversed(list(links.items()))))
    mm.flexify(a, c, links)  # re-flexifying a flexified file replaces its elements
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()
    d, e = tmp_path / "d.urdf", tmp_path / "e.urdf"
    argv = "flexify {} --add-frame tip wrist_3_link '0 0.1 0' --link forearm_link --EI 99 -o {}"
    cli(argv.format(src, d))
    cli(argv.format(src, e))
    assert d.read_bytes() == e.read_bytes()


@pytest.mark.skipif(
    importlib.metadata.version("example-robot-data") != "6.0.0",
    reason="models/ur5_flex.urdf was generated from example-robot-data 6.0.0",
)
def test_shipped_ur5_flex_is_the_output_of_its_command(tmp_path):
    out = tmp_path / "ur5_flex.urdf"
    cli(UR5_FLEX_COMMAND.format(out=out))
    assert out.read_bytes() == UR5_FLEX.read_bytes()
    robot = mm.load_robot(UR5_FLEX)
    assert robot.end_effector_frame == "end_effector" and robot.n_elastic == 4


# ---------------------------------------------------------------- inspect
def test_inspect_json_and_text(capsys):
    assert cli(["inspect", str(UR5_FLEX), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["coordinates"]) == 10 and [c["kind"] for c in d["coordinates"]].count("joint") == 6
    flex = {f["link"]: f for f in d["flexible_links"]}
    assert set(flex) == {"upper_arm_link", "forearm_link"}
    for f in flex.values():
        a, b = (np.array(x["axis"]) for x in f["families"])
        expected = [400.0, 400.0] if f["link"] == "upper_arm_link" else [150.0, 150.0]
        assert [x["EI_Nm2"] for x in f["families"]] == expected
        u = np.array(f["direction"])
        assert abs(a @ b) < 1e-12 and abs(a @ u) < 1e-12 and abs(b @ u) < 1e-12
    assert flex["forearm_link"]["length_m"] == pytest.approx(0.39225)
    fr = d["natural_frequencies_locked_hz"]
    assert len(fr) == 4 and all(0 < x < y for x, y in itertools.pairwise(fr))
    sag = d["static_sag_at_neutral"]
    assert 0.01 < sag["end_effector_sag_m"] < 0.05  # a few cm, arm stretched out horizontally
    assert sag["end_effector_displacement_m"][2] < 0  # downwards
    assert [a["name"] for a in d["actuators"]][3:] == ["wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    assert {lk["name"]: lk["mass_kg"] for lk in d["links"]}["upper_arm_link"] == pytest.approx(8.393)
    assert cli(["inspect", "ur5-flex"]) == 0  # a scenario name: its nominal robot
    text = capsys.readouterr().out
    for part in (
        "coordinates (10)",
        "flexible links:",
        "EI = 400 N m^2",
        "natural frequencies",
        "sag",
        "actuators (6)",
    ):
        assert part in text
    assert cli(["inspect", "example-robot-data:ur5"]) == 0
    assert "rigid robot" in capsys.readouterr().out


# ---------------------------------------------------------------- bad input
def test_unknown_link_lists_the_links(tmp_path):
    with pytest.raises(LinkNotFound, match=f"unknown link 'elbow_link'; the robot has: {UR5_LINKS}"):
        cli(f"flexify example-robot-data:ur5 --link elbow_link --EI 10 -o {tmp_path / 'o.urdf'}")
    assert not (tmp_path / "o.urdf").exists()


def test_link_without_child_joint_or_length(tmp_path):
    src = tmp_path / "ur5_to_forearm.urdf"
    src.write_bytes(tree_bytes(trimmed_ur5("forearm_link")))
    with pytest.raises(URDFError, match="'forearm_link' has no child joint away from its origin and no length"):
        mm.flexify(src, tmp_path / "o.urdf", {"forearm_link": FlexibleLink(EI=10.0)})
    # with a length it is accepted (the beam then runs along the link's x axis)
    mm.flexify(src, tmp_path / "o.urdf", {"forearm_link": FlexibleLink(EI=10.0, length=0.39225)})


@pytest.mark.parametrize("link", ["ee_link", "tool0"])
def test_ei_for_a_fixed_link(tmp_path, link):
    joint = {"ee_link": "ee_fixed_joint", "tool0": "wrist_3_link-tool0_fixed_joint"}[link]
    with pytest.raises(URDFError, match=f"flexible link '{link}' hangs on the fixed joint '{joint}'"):
        cli(f"flexify example-robot-data:ur5 --link {link} --EI 10 -o {tmp_path / 'o.urdf'}")


def test_cli_bad_groups(tmp_path, capsys):
    out = tmp_path / "o.urdf"
    with pytest.raises(ParameterError, match="--link forearm_link: --EI VALUE is required"):
        cli(f"flexify example-robot-data:ur5 --link forearm_link --modes 2 -o {out}")
    with pytest.raises(SystemExit):
        cli(f"flexify example-robot-data:ur5 --EI 3 --link forearm_link -o {out}")
    assert "--EI must follow a --link NAME" in capsys.readouterr().err
    with pytest.raises(LinkNotFound, match="unknown link 'flange'"):
        cli(f"flexify example-robot-data:ur5 --add-frame tip flange '0 0 0.1' --link forearm_link --EI 3 -o {out}")
    with pytest.raises(ParameterError, match="--add-frame tip: position"):
        cli(f"flexify example-robot-data:ur5 --add-frame tip wrist_3_link '0 0' --link forearm_link --EI 3 -o {out}")
    with pytest.raises(ParameterError, match="link 'forearm_link': EI_transverse must be a finite value > 0"):
        mm.flexify(source_urdf("ur5"), out, {"forearm_link": FlexibleLink(EI=3.0, EI_transverse=-1.0)})
    assert not out.exists()


def test_cli_registry_maps_both_commands():
    from micromacro.cli import COMMANDS

    assert COMMANDS["flexify"] == "micromacro.cli.flexify" and COMMANDS["inspect"] == "micromacro.cli.inspect"
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli_flexify.add_parser(sub)
    cli_inspect.add_parser(sub)
    assert set(sub.choices) == {"flexify", "inspect"}
    # copying the tree keeps it equal: a sanity check of the comparison used above
    tree = parse_urdf(source_urdf("ur5"))
    assert tree_bytes(copy.deepcopy(tree)) == tree_bytes(tree)


# ------------------------------------------------------------------ choosing a link (issue 29, item 9)
def test_inspect_a_rigid_robot_shows_link_lengths_and_joint_offsets(capsys):
    """``inspect`` of a rigid robot: each link's child-joint offsets (the origin translations of
    the file, read here with ElementTree) and its length (the farthest child joint: what flexify
    takes), and a flexify command line for one that can bend."""
    root = ET.parse(source_urdf("xarm7")).getroot()
    offsets = {
        j.get("name"): np.array([float(x) for x in j.find("origin").get("xyz").split()]) for j in root.findall("joint")
    }
    from micromacro.cli import main

    assert main(["inspect", "example-robot-data:xarm7", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    rows = {r["link"]: r for r in d["chain"]}
    assert rows["link4"]["joint"] == "joint4" and [c["joint"] for c in rows["link4"]["children"]] == ["joint5"]
    np.testing.assert_allclose(rows["link4"]["children"][0]["offset_m"], offsets["joint5"], atol=1e-12)
    assert rows["link4"]["length_m"] == pytest.approx(float(np.linalg.norm(offsets["joint5"])), rel=1e-12)
    assert rows["link4"]["length_m"] == pytest.approx(np.hypot(0.0775, 0.3425), rel=1e-9)  # the xArm7's forearm
    assert rows["link1"]["length_m"] is None and not rows["link1"]["can_bend"]  # joint 2 at its origin
    assert rows["link_eef"]["children"] == [] and not rows["link_eef"]["can_bend"]
    assert main(["inspect", "example-robot-data:xarm7"]) == 0
    text = capsys.readouterr().out
    assert "link lengths and joint offsets" in text
    assert "link4                            after joint4 (revolute), length 0.3512 m" in text
    assert "-> joint5 (revolute) at (0.0775, -0.3425, 0) m, 0.3512 m away" in text
    assert (
        "micromacro flexify example-robot-data:xarm7 --link link4 --frequency HZ -o OUT.urdf" in text
    )  # the longest that bends


def test_joints_flexify_locked_are_listed_by_inspect_and_run(tmp_path, capsys):
    """``flexify --lock joint3=0`` records the lock in the file (``<locked_joint>``, ignored by
    plain URDF tools); ``inspect`` and ``run`` list it (issue 29: "locked joints: none")."""
    from micromacro.cli import main
    from micromacro.model.inspection import locked_in_file

    out = tmp_path / "x.urdf"
    assert main(shlex.split(f"flexify example-robot-data:xarm7 --lock joint3=0.25 --link link4 --EI 100 -o {out}")) == 0
    capsys.readouterr()
    assert locked_in_file(str(out)) == {"joint3": 0.25}
    joint3 = next(j for j in ET.parse(out).getroot().findall("joint") if j.get("name") == "joint3")
    assert joint3.get("type") == "fixed"
    yourdfpy.URDF.load(str(out), load_meshes=False, build_scene_graph=False)  # still a plain URDF
    assert main(["inspect", str(out)]) == 0
    assert "locked joints: joint3 = 0.25 (fixed in the file)" in capsys.readouterr().out
    scenario = tmp_path / "x.toml"
    scenario.write_text(  # docs/stock-arms.md's xarm-tool.toml
        f'name = "x"\nrobot = "{out.as_posix()}"\n'
        + """
[nominal]
end_effector = { link = "link_eef", xyz = [0.0, 0.08, 0.05], name = "tool" }
[path]
type = "line"
relative = true
start = [0.0, 0.0, 0.0]
end = [0.1, 0.05, -0.05]
[controller]
axes = [0, 1, 2]
initial_deg = { joint2 = 20.0, joint4 = 80.0 }
reference_grid = 50
"""
    )
    import micromacro.studies.scenarios as scenarios

    original = scenarios.run
    try:
        scenarios.run = lambda sc: scenarios.Outcome(sc.name, "error", "stand-in")  # the derived lines only
        main(["run", str(scenario), "-o", str(tmp_path / "r")])
    finally:
        scenarios.run = original
    assert "locked joints: joint3 = 0.25 (fixed in the file)" in capsys.readouterr().out
