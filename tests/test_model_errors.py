"""Bad inputs raise the library's own exceptions, with a message naming the offending item."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import PAPER_URDF, cantilever_urdf

import micromacro as mm
from micromacro import FlexibleLink
from micromacro.exceptions import FrameNotFound, LinkNotFound, MicromacroError, ParameterError, StateError, URDFError

PAPER_LINKS = "base, link1, motor2, link2, motor3, link3, motor4, link4, payload, end_effector"


@pytest.fixture(scope="module")
def robot():
    return mm.load_robot(PAPER_URDF)


# ---------------------------------------------------------------- unknown names
@pytest.mark.parametrize(
    ("call", "exc", "match"),
    [
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"nope": FlexibleLink(EI=1.0)}),
            LinkNotFound,
            f"unknown link 'nope'; the robot has: {PAPER_LINKS}",
        ),
        (
            lambda r, d: r.with_parameters(EI={"link3": 1.0}),
            LinkNotFound,
            "unknown flexible link 'link3'; the robot has: link1, link2",
        ),
        (
            lambda r, d: r.with_parameters(damping={"nope": 0.1}),
            LinkNotFound,
            "unknown flexible link 'nope'; the robot has: link1, link2",
        ),
        (
            lambda r, d: r.with_parameters(masses={"nope": 1.0}),
            LinkNotFound,
            f"unknown link 'nope'; the robot has: {PAPER_LINKS}",
        ),
        (
            lambda r, d: r.with_parameters(lengths={"nope": 1.0}),
            LinkNotFound,
            f"unknown link 'nope'; the robot has: {PAPER_LINKS}",
        ),
        (lambda r, d: r.link_mass("nope"), LinkNotFound, "unknown link 'nope'"),
        (
            lambda r, d: r.end_effector_position(r.neutral(), "nope"),
            FrameNotFound,
            "unknown frame 'nope'; the robot has: .*end_effector",
        ),
        (lambda r, d: r.end_effector_jacobian(r.neutral(), "nope"), FrameNotFound, "unknown frame 'nope'"),
        (
            lambda r, d: r.end_effector_bias_acceleration(r.neutral(), r.neutral(), "nope"),
            FrameNotFound,
            "unknown frame 'nope'",
        ),
        (lambda r, d: r.frame_placement(r.neutral(), "nope"), FrameNotFound, "unknown frame 'nope'"),
        (lambda r, d: mm.load_robot(PAPER_URDF, end_effector="nope"), FrameNotFound, "unknown frame 'nope'"),
    ],
    ids=[
        "flexify-link",
        "with_parameters-EI-rigid-link",
        "with_parameters-damping",
        "with_parameters-mass",
        "with_parameters-length",
        "link_mass",
        "frame-position",
        "frame-jacobian",
        "frame-bias",
        "frame-placement",
        "frame-load",
    ],
)
def test_unknown_names(robot, tmp_path, call, exc, match):
    with pytest.raises(exc, match=match) as info:
        call(robot, tmp_path)
    assert info.value.name in ("nope", "link3")
    assert info.value.available  # the valid names travel with the exception


def test_frame_not_found_is_a_link_not_found():
    assert issubclass(FrameNotFound, LinkNotFound) and issubclass(LinkNotFound, MicromacroError)


# ---------------------------------------------------------------- bad <flexible> values in a URDF
def _with_attribute(text: str, attribute: str, value: str) -> str:
    """The cantilever URDF with one attribute of its <flexible> element set (or added)."""
    head, flex = text.split("<flexible ", 1)
    if re.search(rf'\b{attribute}="', flex):
        flex = re.sub(rf'\b{attribute}="[^"]*"', f'{attribute}="{value}"', flex, count=1)
    else:
        flex = f'{attribute}="{value}" ' + flex
    return head + "<flexible " + flex


@pytest.mark.parametrize(
    ("attribute", "value", "exc", "match"),
    [
        ("EI", "0", ParameterError, r"link 'beam': EI must be a finite value > 0 \[N m\^2\], got 0"),
        ("EI", "-5", ParameterError, r"link 'beam': EI must be .* got -5"),
        ("EI", "nan", ParameterError, r"link 'beam': EI must be a finite value"),
        ("EI", "inf", ParameterError, r"link 'beam': EI must be a finite value"),
        ("EI", "stiff", URDFError, r"<flexible link='beam'>: EI='stiff' is not a valid float"),
        ("EI_transverse", "-1", ParameterError, r"link 'beam': EI_transverse must be"),
        ("length", "0", ParameterError, r"link 'beam': length must be > 0 \[m\], got 0"),
        ("length", "-1", ParameterError, r"link 'beam': length must be > 0"),
        (
            "length",
            "0.8",
            URDFError,
            r"flexible link 'beam': length 0.8 m is inconsistent with its child joint at 1 m",
        ),
        ("modes", "0", ParameterError, r"link 'beam': modes must be an integer >= 1, got 0"),
        ("modes", "-1", ParameterError, r"link 'beam': modes must be an integer >= 1, got -1"),
        ("modes", "1.5", URDFError, r"<flexible link='beam'>: modes='1.5' is not a valid int"),
        ("segments", "0", ParameterError, r"link 'beam': segments must be an integer >= 1, got 0"),
        ("segments", "-3", ParameterError, r"link 'beam': segments must be an integer >= 1"),
        ("segments", "1", ParameterError, r"link 'beam': 1 mode\(s\) need at least 2 segments, got 1"),
        (
            "shape",
            "pinned-free",
            ParameterError,
            r"link 'beam': unknown mode shape 'pinned-free'; valid shapes: ",
        ),
        ("damping", "-0.1", ParameterError, r"link 'beam': damping ratio must be >= 0"),
        ("axis", "1 0 0", URDFError, r"flexible link 'beam': the bending axis is parallel to the beam"),
        ("axis", "0 0", ParameterError, r"link 'beam': axis must be a non-zero 3-vector"),
        ("stiffness", "3", URDFError, r"<flexible link='beam'>: unknown attribute\(s\) stiffness; valid: EI"),
        ("link", "bam", LinkNotFound, r"unknown link 'bam'; the robot has: base, beam, tip_frame"),
    ],
)
def test_bad_flexible_element(write_urdf, attribute, value, exc, match):
    path = write_urdf(_with_attribute(cantilever_urdf(), attribute, value))
    with pytest.raises(exc, match=match):
        mm.load_robot(path)


def test_ei_transverse_of_a_one_plane_link(robot):
    with pytest.raises(ParameterError, match=r"flexible link 'link1' bends in one plane only: EI_transverse"):
        robot.with_parameters(EI_transverse={"link1": 100.0})


@pytest.mark.parametrize(("segments", "modes"), [(3, 3), (4, 5)])
def test_no_more_modes_than_segments_allow(segments, modes):
    """With segments <= modes the mass matrix is singular (measured: min/max eigenvalue ~1e-17);
    the model refuses it at load time, naming the link and the segment count that would do."""
    with pytest.raises(ParameterError, match=rf"link 'link1': {modes} mode\(s\) need at least {modes + 1} segments"):
        mm.load_robot(PAPER_URDF, segments=segments, modes=modes)
    robot = mm.load_robot(PAPER_URDF, segments=modes + 1, modes=modes)
    q = robot.static_equilibrium(robot.neutral())
    assert np.linalg.eigvalsh(robot.mass_matrix(q)).min() > 0.0


def test_flexible_element_without_ei(write_urdf):
    path = write_urdf(re.sub(r' EI="[^"]*"', "", cantilever_urdf()))
    with pytest.raises(URDFError, match=r"<flexible link='beam'> has no EI attribute"):
        mm.load_robot(path)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda t: t.replace('<mass value="2.0"/>', '<mass value="0.0"/>'),
            "flexible link 'beam' has no mass",
        ),
        (
            lambda t: re.sub(r"(<link name=\"beam\">)\s*<inertial>.*?</inertial>", r"\1", t, flags=re.S),
            "'beam' has no mass",
        ),
    ],
    ids=["zero-mass", "no-inertial"],
)
def test_flexible_link_without_mass(write_urdf, edit, match):
    path = write_urdf(edit(cantilever_urdf()))
    with pytest.raises(ParameterError, match=match):
        mm.load_robot(path)
    rigid = write_urdf(edit(cantilever_urdf(flexible=False)), "rigid.urdf")
    with pytest.raises(ParameterError, match=match):
        mm.flexify(rigid, rigid.with_name("out.urdf"), {"beam": FlexibleLink(EI=10.0)})


def test_flexible_link_on_a_fixed_joint(tmp_path):
    with pytest.raises(URDFError, match="flexible link 'payload' hangs on the fixed joint 'payload_mount'"):
        mm.flexify(PAPER_URDF, tmp_path / "o.urdf", {"payload": FlexibleLink(EI=10.0)})


# ---------------------------------------------------------------- bad values through the API
@pytest.mark.parametrize(
    ("call", "exc", "match"),
    [
        (
            lambda r, d: r.with_parameters(EI={"link1": 0.0}),
            ParameterError,
            r"EI of 'link1' must be a finite value > 0",
        ),
        (
            lambda r, d: r.with_parameters(EI={"link2": -3.0}),
            ParameterError,
            r"EI of 'link2' must be .* got -3",
        ),
        (lambda r, d: r.with_parameters(EI={"link1": float("nan")}), ParameterError, r"EI of 'link1'"),
        (
            lambda r, d: r.with_parameters(lengths={"link1": 0.0}),
            ParameterError,
            r"length of 'link1' must be",
        ),
        (
            lambda r, d: r.with_parameters(lengths={"link2": -1.0}),
            ParameterError,
            r"length of 'link2' must be",
        ),
        (lambda r, d: r.with_parameters(masses={"link3": 0.0}), ParameterError, r"mass of 'link3' must be"),
        (
            lambda r, d: r.with_parameters(damping={"link1": -0.5}),
            ParameterError,
            r"damping ratio of 'link1'",
        ),
        (
            lambda r, d: mm.load_robot(PAPER_URDF, modes=0),
            ParameterError,
            r"modes must be an integer >= 1, got 0",
        ),
        (
            lambda r, d: mm.load_robot(PAPER_URDF, segments=0),
            ParameterError,
            r"segments must be an integer >= 1",
        ),
        (lambda r, d: mm.load_robot(PAPER_URDF, shape="free"), ParameterError, r"unknown mode shape 'free'"),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=0.0)}),
            ParameterError,
            r"link 'link3': EI must be a finite value > 0",
        ),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=1.0, modes=0)}),
            ParameterError,
            r"link 'link3': modes must be an integer >= 1",
        ),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=1.0, segments=0)}),
            ParameterError,
            r"link 'link3': segments must be an integer >= 1",
        ),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=1.0, shape="x")}),
            ParameterError,
            r"link 'link3': unknown mode shape 'x'",
        ),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=1.0, length=-0.25)}),
            ParameterError,
            r"link 'link3': length must be > 0",
        ),
        (
            lambda r, d: mm.flexify(PAPER_URDF, d / "o.urdf", {"link3": FlexibleLink(EI=1.0, length=0.3)}),
            URDFError,
            r"flexible link 'link3': length 0.3 m is inconsistent with its child joint at 0.25 m",
        ),
    ],
)
def test_bad_parameters(robot, tmp_path, call, exc, match):
    with pytest.raises(exc, match=match):
        call(robot, tmp_path)


# ---------------------------------------------------------------- malformed files
@pytest.mark.parametrize(
    ("text", "match"),
    [
        (cantilever_urdf()[:-40], r"malformed URDF XML in .*robot.urdf"),
        ("<robot name='x'><link name='a'></robot>", r"malformed URDF XML"),
        ("<robo name='x'/>", r"URDF root element must be <robot>, got <robo>"),
        (
            cantilever_urdf(gravity=(0.0, -9.81, 0.0)).replace("-9.81 0.0", "down"),
            r"<gravity xyz='0.0 down'>",
        ),
    ],
    ids=["truncated", "unclosed-tag", "not-a-robot", "bad-gravity"],
)
def test_malformed_urdf(write_urdf, text, match):
    path = write_urdf(text)
    with pytest.raises(URDFError, match=match):
        mm.load_robot(path)


def test_missing_file(tmp_path):
    with pytest.raises(URDFError, match=r"URDF file not found: .*missing\.urdf"):
        mm.load_robot(tmp_path / "missing.urdf")


# ---------------------------------------------------------------- the URDF graph
_BODY = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
_CHAIN_LINKS = ("a", "b", "c")
_CHAIN_JOINTS = (("j1", "a", "b"), ("j2", "b", "c"))


def graph_urdf(links=_CHAIN_LINKS, joints=_CHAIN_JOINTS) -> str:
    """A URDF of ``links`` (1 kg each) joined by revolute ``joints`` (name, parent, child); a
    parent or child of None leaves that element out."""
    parts = [f'<link name="{lk}">{_BODY}</link>' for lk in links]
    for name, parent, child in joints:
        ends = "".join(f'<{end} link="{lk}"/>' for end, lk in (("parent", parent), ("child", child)) if lk)
        parts.append(
            f'<joint name="{name}" type="revolute">{ends}<origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        )
    return '<?xml version="1.0"?>\n<robot name="graph">\n  ' + "\n  ".join(parts) + "\n</robot>\n"


GRAPH_CASES = {
    # a link with two parent joints: Pinocchio built it silently, coordinates ['j1', 'j3', 'j3']
    "two-parents": (
        graph_urdf(joints=(*_CHAIN_JOINTS, ("j3", "a", "c"))),
        "link 'c' is the child of two joints, 'j2' and 'j3'; a link has at most one parent joint (a URDF is a tree)",
        ("c", "j3"),
    ),
    "missing-parent": (
        graph_urdf(joints=(("j1", "a", "b"), ("j2", "bb", "c"))),
        "joint 'j2' names the parent link 'bb', which does not exist; the links are: a, b, c",
        ("bb", "j2"),
    ),
    "missing-child": (
        graph_urdf(joints=(("j1", "a", "b"), ("j2", "b", "d"))),
        "joint 'j2' names the child link 'd', which does not exist; the links are: a, b, c",
        ("d", "j2"),
    ),
    "no-child-element": (
        graph_urdf(joints=(("j1", "a", "b"), ("j2", "b", None))),
        "joint 'j2' has no <child link=...>; a joint joins a parent link to a child link",
        (None, "j2"),
    ),
    "joint-name-twice": (
        graph_urdf(joints=(("j1", "a", "b"), ("j1", "b", "c"))),
        "joint name 'j1' is used twice; every joint needs its own name",
        (None, "j1"),
    ),
    "link-name-twice": (
        graph_urdf(links=("a", "b", "b"), joints=(("j1", "a", "b"),)),
        "link name 'b' is used twice; every link needs its own name",
        ("b", None),
    ),
    "cycle": (
        graph_urdf(links=("a", "b", "c", "d"), joints=(("j1", "a", "b"), ("j2", "c", "d"), ("j3", "d", "c"))),
        "the joints 'j2', 'j3' form a cycle (c -> d -> c); a URDF is a tree: following parent links must end "
        "at the root link",
        ("c", "j2"),
    ),
    "self-loop": (
        graph_urdf(joints=(*_CHAIN_JOINTS, ("j3", "a", "a"))),
        "the joints 'j3' form a cycle (a -> a); a URDF is a tree: following parent links must end at the root link",
        ("a", "j3"),
    ),
    "two-roots": (
        graph_urdf(links=("a", "b", "c", "x"), joints=_CHAIN_JOINTS),
        "more than one root link (a link that is no joint's child): 'a', 'x'; a URDF has one root: attach the "
        "others to the tree by a joint each",
        ("x", None),
    ),
    "no-link": (graph_urdf(links=(), joints=()), "no <link>; a URDF needs at least one link (its root)", (None, None)),
}


@pytest.mark.parametrize(("text", "message", "where"), GRAPH_CASES.values(), ids=GRAPH_CASES.keys())
def test_a_urdf_that_is_not_one_tree_is_refused(write_urdf, text, message, where):
    """Each bad graph is refused when the URDF is read, in one line naming the link or joint."""
    path = write_urdf(text)
    with pytest.raises(URDFError) as e:
        mm.load_robot(path)
    assert str(e.value) == f"URDF {path}: {message}"  # one line
    assert (e.value.path, e.value.link, e.value.joint) == (str(path), *where)


def test_the_graph_check_guards_every_way_in(write_urdf, tmp_path):
    """parse_urdf (file or text), FlexibleRobot built from a tree in memory and flexify all refuse
    the link with two parent joints; the same chain without the extra joint loads as j1, j2."""
    import xml.etree.ElementTree as ET

    from micromacro.model.robot import FlexibleRobot
    from micromacro.model.urdf import parse_urdf

    text = GRAPH_CASES["two-parents"][0]
    path = write_urdf(text)
    two_parents = "link 'c' is the child of two joints, 'j2' and 'j3'"
    with pytest.raises(URDFError, match=f"^URDF {re.escape(str(path))}: {two_parents}"):
        parse_urdf(path)
    with pytest.raises(URDFError, match=f"^the URDF: {two_parents}"):
        parse_urdf(text)
    with pytest.raises(URDFError, match=f"^the URDF: {two_parents}"):
        FlexibleRobot(ET.ElementTree(ET.fromstring(text)))
    with pytest.raises(URDFError, match=two_parents):
        mm.flexify(path, tmp_path / "out.urdf", {"b": FlexibleLink(EI=10.0)})
    assert not (tmp_path / "out.urdf").exists()
    assert mm.load_robot(write_urdf(graph_urdf(), "chain.urdf")).coordinate_names == ["j1", "j2"]


# ---------------------------------------------------------------- bad states
COORDS = r"\['joint1', 'joint2', 'joint3', 'joint4', 'link1:mode1', 'link2:mode1'\]"
Q0 = np.zeros(6)
STATE_CALLS = {
    "mass_matrix": lambda r, q, v: r.mass_matrix(q),
    "nonlinear_effects": lambda r, q, v: r.nonlinear_effects(q, v),
    "gravity_vector": lambda r, q, v: r.gravity_vector(q),
    "energy": lambda r, q, v: r.energy(q, v),
    "end_effector_position": lambda r, q, v: r.end_effector_position(q),
    "end_effector_jacobian": lambda r, q, v: r.end_effector_jacobian(q),
    "end_effector_bias_acceleration": lambda r, q, v: r.end_effector_bias_acceleration(q, v),
    "natural_frequencies": lambda r, q, v: r.natural_frequencies(q),
    "static_equilibrium": lambda r, q, v: r.static_equilibrium(q),
    "full_configuration": lambda r, q, v: r.full_configuration(q),
}
BAD_Q = [
    (np.zeros(5), rf"q must have shape \(6,\) for coordinates {COORDS}, got \(5,\)"),
    (np.zeros(7), r"q must have shape \(6,\) .* got \(7,\)"),
    (np.zeros((1, 6)), r"q must have shape \(6,\) .* got \(1, 6\)"),
    (np.array([0, 0, 0, 0, 0, np.nan]), r"q is not finite at link2:mode1"),
    (np.array([np.inf, 0, 0, 0, -np.inf, 0]), r"q is not finite at joint1, link1:mode1"),
    (["a"] * 6, r"q must be a numeric array of shape \(6,\)"),
]


@pytest.mark.parametrize("method", sorted(STATE_CALLS))
@pytest.mark.parametrize(("q", "match"), BAD_Q, ids=["short", "long", "2d", "nan", "inf", "text"])
def test_bad_configuration(robot, method, q, match):
    with pytest.raises(StateError, match=match):
        STATE_CALLS[method](robot, q, Q0)


@pytest.mark.parametrize("method", ["nonlinear_effects", "energy", "end_effector_bias_acceleration"])
@pytest.mark.parametrize(
    ("v", "match"),
    [
        (np.zeros(3), r"v must have shape \(6,\) .* got \(3,\)"),
        (np.array([0, 0, np.nan, 0, 0, 0]), r"v is not finite at joint3"),
        (None, r"v must (be a numeric array|have shape)"),
    ],
    ids=["short", "nan", "none"],
)
def test_bad_velocity(robot, method, v, match):
    with pytest.raises(StateError, match=match):
        STATE_CALLS[method](robot, Q0, v)


# ---------------------------------------------------------------- the built robot is immutable
HOW_TO_CHANGE = (
    r"immutable after construction; build a changed copy with "
    r"robot\.with_parameters\(\.\.\.\), robot\.with_actuation\(B\) or robot\.rigid\(\)"
)
ASSIGNMENTS = {
    "model": None,
    "projection": np.zeros((1, 1)),
    "stiffness_matrix": np.zeros((6, 6)),
    "damping_matrix": np.zeros((6, 6)),
    "actuation_matrix": np.eye(6),
    "nq": 7,
    "n_rigid": 3,
    "rigid_joints": ["a"],
    "coordinate_names": ["a"],
    "end_effector_frame": "payload",
    "gravity_enabled": False,
    "flexible": {},
    "links": (),
    "elastic_slices": {},
    "data": None,
    "a_new_attribute": 1,
    "_frame_id": 0,
}


@pytest.mark.parametrize("name", sorted(ASSIGNMENTS))
def test_assigning_an_attribute_of_a_built_robot_raises(robot, name):
    before = repr(getattr(robot, name, None)) if name not in ("data", "model") else None
    with pytest.raises(AttributeError, match=rf"cannot set '{name}': a FlexibleRobot is {HOW_TO_CHANGE}"):
        setattr(robot, name, ASSIGNMENTS[name])
    with pytest.raises(AttributeError, match=rf"cannot delete '{name}': a FlexibleRobot is {HOW_TO_CHANGE}"):
        delattr(robot, name)
    if before is not None:
        assert repr(getattr(robot, name, None)) == before
    assert robot.nq == 6 and robot.end_effector_frame == "end_effector"


@pytest.mark.parametrize("name", ["projection", "stiffness_matrix", "damping_matrix", "actuation_matrix"])
def test_the_robots_arrays_are_read_only(robot, name):
    a = getattr(robot, name)
    before = a.copy()
    assert a.any()
    with pytest.raises(ValueError, match="read-only"):
        a[np.unravel_index(np.argmax(np.abs(a)), a.shape)] = 123.0
    with pytest.raises(ValueError, match="read-only"):
        a *= 2.0
    np.testing.assert_array_equal(getattr(robot, name), before)


def test_the_robots_mappings_lists_and_links_cannot_change_it(robot):
    """flexible and elastic_slices are read-only mappings, links a tuple of immutable links with
    read-only arrays; the name lists and options are copies: editing them leaves the robot as it
    was (and its M unchanged)."""
    m = robot.mass_matrix(robot.neutral())
    with pytest.raises(TypeError, match="does not support item assignment"):
        robot.flexible["link1"] = FlexibleLink(EI=1.0)  # type: ignore[index]
    with pytest.raises(TypeError, match="does not support item assignment"):
        robot.elastic_slices["link1"] = slice(0, 1)  # type: ignore[index]
    assert isinstance(robot.links, tuple) and [info.name for info in robot.links] == ["link1", "link2"]
    info = robot.links[0]
    with pytest.raises(AttributeError, match="cannot set 'projection': an ExpandedLink is immutable"):
        info.projection = np.zeros((1, 1))  # type: ignore[misc]
    for a in (info.projection, info.stiffness, info.geometry.direction, info.modes[0].beta, info.modes[0].weights):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0
    info.joints.append("x")
    info.coordinates.clear()
    assert info.coordinates == ["link1:mode1"] and "x" not in info.joints
    robot.rigid_joints.clear()
    robot.coordinate_names.append("x")
    robot.actuator_names.pop()
    robot.options["gravity"] = False
    assert robot.rigid_joints == ["joint1", "joint2", "joint3", "joint4"] == robot.actuator_names
    assert robot.coordinate_names[-1] == "link2:mode1" and robot.options["gravity"] is True
    np.testing.assert_array_equal(robot.mass_matrix(robot.neutral()), m)


def test_a_changed_robot_is_a_new_robot(robot):
    """with_parameters, with_actuation and rigid() build new robots and leave this one as it was;
    rigid() is built once and shared."""
    k, b = robot.stiffness_matrix.copy(), robot.actuation_matrix.copy()
    stiffer = robot.with_parameters(EI={"link1": 2240.0})
    coupled = robot.with_actuation(np.vstack([np.eye(4), np.ones((2, 4))]))
    assert stiffer.stiffness_matrix[4, 4] == pytest.approx(2.0 * k[4, 4], rel=1e-12)
    assert coupled.actuation_matrix[5, 0] == 1.0 and not coupled.actuation_matrix.flags.writeable
    np.testing.assert_array_equal(robot.stiffness_matrix, k)
    np.testing.assert_array_equal(robot.actuation_matrix, b)
    assert robot.rigid() is robot.rigid() and robot.rigid().n_elastic == 0


def test_a_pickled_or_copied_robot_is_the_same_frozen_robot(robot):
    import copy
    import pickle

    q = np.array([0.3, -0.2, 0.5, 0.1, 0.01, -0.02])
    for other in (pickle.loads(pickle.dumps(robot)), copy.deepcopy(robot)):
        np.testing.assert_array_equal(other.mass_matrix(q), robot.mass_matrix(q))
        assert other.coordinate_names == robot.coordinate_names
        assert not other.projection.flags.writeable and not other.damping_matrix.flags.writeable
        with pytest.raises(AttributeError, match="cannot set 'nq'"):
            other.nq = 3


def test_flexible_link_is_frozen_and_checks_its_types():
    spec = FlexibleLink(EI=10, axis=[0, 0, 1])  # type: ignore[arg-type]
    assert spec.axis == (0.0, 0.0, 1.0) and hash(spec) == hash(FlexibleLink(EI=10.0, axis=(0.0, 0.0, 1.0)))
    with pytest.raises(AttributeError, match="cannot assign to field 'EI'"):
        spec.EI = 3.0  # type: ignore[misc]
    with pytest.raises(ParameterError, match=r"FlexibleLink: EI must be a real number, got '10'"):
        FlexibleLink(EI="10")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"FlexibleLink: axis must be three numbers, got 'z'"):
        FlexibleLink(EI=1.0, axis="z")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"FlexibleLink: axis must be three numbers, got '001'"):
        FlexibleLink(EI=1.0, axis="001")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"FlexibleLink: modes must be an integer, got '2'"):
        FlexibleLink(EI=1.0, modes="2")  # type: ignore[arg-type]
