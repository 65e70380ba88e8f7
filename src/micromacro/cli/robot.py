"""``micromacro flexify`` (mark links of any URDF flexible) and ``micromacro inspect`` (what a
flexible robot is made of).

    micromacro flexify IN.urdf --link NAME --EI VALUE [--EI-transverse V] [--modes K]
        [--shape clamped-free|clamped-mass] [--segments N] [--length L] [--damping Z]
        [--axis "X Y Z"] [--link NAME2 --EI ...] [--add-frame NAME PARENT "X Y Z"] -o OUT.urdf
    micromacro inspect MODEL [--json]

Every option after a ``--link`` belongs to that link, up to the next ``--link``. ``IN`` may be
``example-robot-data:<name>`` (the package's own file; its ``package://`` mesh paths are kept,
they are resolved when the robot is loaded). ``MODEL`` is a URDF, ``example-robot-data:<name>``,
or a scenario (a shipped case name or a ``.toml`` file: its nominal robot).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

_LINK_KEYS = ("EI", "EI_transverse", "modes", "shape", "segments", "length", "damping", "axis")


class _LinkGroup(argparse.Action):
    """``--link NAME`` opens a new group of per-link options."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        groups = list(getattr(namespace, "link_groups", None) or [])
        if any(g["link"] == values for g in groups):
            parser.error(f"--link {values} is given twice")
        groups.append({"link": values})
        namespace.link_groups = groups


class _LinkOption(argparse.Action):
    """A per-link option: stored in the group of the last ``--link``."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        groups = getattr(namespace, "link_groups", None) or []
        if not groups:
            parser.error(f"{option_string} must follow a --link NAME")
        if self.dest in groups[-1]:
            parser.error(f"{option_string} is given twice for --link {groups[-1]['link']}")
        groups[-1][self.dest] = values


def _axis(text: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(a) for a in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not three numbers") from None
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not three numbers")
    return v  # type: ignore[return-value]


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "flexify",
        help="mark links of a URDF flexible (adds <flexible> elements, keeps everything else)",
        description="Mark links of any URDF flexible. Options after --link NAME belong to that link.",
    )
    p.add_argument("urdf", help="source URDF (or example-robot-data:<name>)")
    p.add_argument("-o", "--output", required=True, help="where to write the flexified URDF")
    p.add_argument("--link", action=_LinkGroup, metavar="NAME", help="a link to make flexible (repeatable)")
    p.add_argument("--EI", action=_LinkOption, type=float, help="bending stiffness [N m^2] (required)")
    p.add_argument(
        "--EI-transverse",
        dest="EI_transverse",
        action=_LinkOption,
        type=float,
        help="stiffness [N m^2] of the second bending family (about beam x axis): spatial bending",
    )
    p.add_argument("--modes", action=_LinkOption, type=int, help="assumed modes per family (default 1)")
    p.add_argument("--shape", action=_LinkOption, choices=["clamped-free", "clamped-mass"])
    p.add_argument("--segments", action=_LinkOption, type=int, help="rigid segments (default 8)")
    p.add_argument("--length", action=_LinkOption, type=float, help="beam length [m] (default: to the child joint)")
    p.add_argument("--damping", action=_LinkOption, type=float, help="modal damping ratio [-] (default 0)")
    p.add_argument(
        "--axis",
        action=_LinkOption,
        type=_axis,
        help='bending axis "X Y Z" in the link frame (default: the joint axis)',
    )
    p.add_argument(
        "--add-frame",
        nargs=3,
        action="append",
        default=[],
        metavar=("NAME", "PARENT", "XYZ"),
        help='add a massless link NAME on a fixed joint at "X Y Z" [m] of link PARENT (e.g. a tool '
        "offset end_effector frame); repeatable",
    )
    p.set_defaults(func=run_flexify, link_groups=[])

    q = sub.add_parser(
        "inspect",
        help="print a robot's coordinates, masses, flexible links, frequencies, gravity sag and actuators",
    )
    q.add_argument("model", help="URDF file, example-robot-data:<name>, or a scenario (case name or .toml)")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    q.set_defaults(func=run_inspect)


# --------------------------------------------------------------------------------- flexify
def run_flexify(args: argparse.Namespace) -> int:
    import os
    import tempfile
    from pathlib import Path

    from ..exceptions import ParameterError
    from ..files import write_atomic
    from ..model.robot import load_robot
    from ..model.urdf import FlexibleLink, flexify, parse_urdf, tree_bytes

    if not args.link_groups:
        raise ParameterError("give at least one --link NAME --EI VALUE")
    links: dict[str, FlexibleLink] = {}
    for g in args.link_groups:
        if "EI" not in g:
            raise ParameterError(f"--link {g['link']}: --EI VALUE is required (bending stiffness [N m^2])")
        links[g["link"]] = FlexibleLink(**{k: g[k] for k in _LINK_KEYS if k in g})
    src = _source_path(args.urdf)
    out = Path(args.output)
    with tempfile.TemporaryDirectory(prefix="micromacro-flexify-") as tmp:
        if args.add_frame:
            tree = parse_urdf(src)
            for name, parent, xyz in args.add_frame:
                add_fixed_frame(tree, name, parent, _axis_or_error(xyz, name))
            staged = Path(tmp) / Path(src).name
            write_atomic(staged, tree_bytes(tree))
            src = str(staged)
        # write beside the output, check that it loads, then move it in place
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, candidate = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".urdf")
        os.close(fd)
        try:
            flexify(src, candidate, links)
            robot = load_robot(candidate)
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(candidate, 0o666 & ~mask)  # a normal file, not the 0600 of a temporary one
            os.replace(candidate, out)
        finally:
            if os.path.exists(candidate):
                os.unlink(candidate)
    names = ", ".join(
        f"{lk} (EI {s.EI:g}" + (f", EI_transverse {s.EI_transverse:g}" if s.EI_transverse else "") + ")"
        for lk, s in links.items()
    )
    print(f"wrote {out}: flexible {names}; coordinates {', '.join(robot.coordinate_names)}")
    return 0


def _axis_or_error(text: str, name: str) -> tuple[float, float, float]:
    from ..exceptions import ParameterError

    try:
        return _axis(text)
    except argparse.ArgumentTypeError as e:
        raise ParameterError(f"--add-frame {name}: position {e}") from None


def _source_path(text: str) -> str:
    if text.startswith("example-robot-data:"):
        from ..model.example_robots import source_urdf

        return str(source_urdf(text.split(":", 1)[1]))
    return text


def add_fixed_frame(tree: Any, name: str, parent: str, xyz: tuple[float, float, float]) -> None:
    """Add a massless link ``name`` on a fixed joint ``<name>_joint`` at ``xyz`` [m] of ``parent``
    (in place). Raises :class:`LinkNotFound` for an unknown parent, :class:`URDFError` when the
    name is taken."""
    import xml.etree.ElementTree as ET

    from ..exceptions import LinkNotFound, URDFError

    root = tree.getroot()
    links = [lk.get("name", "") for lk in root.findall("link")]
    if parent not in links:
        raise LinkNotFound(parent, links)
    joints = {j.get("name") for j in root.findall("joint")}
    if name in links or f"{name}_joint" in joints:
        raise URDFError(f"cannot add frame {name!r}: a link or joint of that name exists")
    ET.SubElement(root, "link", name=name)
    joint = ET.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=name)
    ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in xyz), rpy="0 0 0")


# --------------------------------------------------------------------------------- inspect
def _load_model(text: str):  # type: ignore[no-untyped-def]
    from pathlib import Path

    from ..model.robot import load_robot
    from ..studies.scenarios import Scenario, available_cases

    if text.endswith(".toml") or (not Path(text).exists() and text in available_cases()):
        return Scenario.load(text).nominal_robot()
    return load_robot(text)


def describe(robot: Any) -> dict[str, Any]:
    """What ``micromacro inspect`` prints, as a JSON-ready dict."""
    import numpy as np

    from ..model.urdf import parse_urdf

    root = parse_urdf(robot.source_xml).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    q0 = robot.neutral()
    coords: list[dict[str, Any]] = []
    for i, name in enumerate(robot.coordinate_names):
        if i < robot.n_rigid:
            j = joints.get(name)
            axis = j.find("axis") if j is not None else None
            lim = j.find("limit") if j is not None else None
            coords.append(
                {
                    "name": name,
                    "kind": "joint",
                    "type": j.get("type") if j is not None else "revolute",
                    "axis": [float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()],
                    "unit": "m" if (j is not None and j.get("type") == "prismatic") else "rad",
                    "limits": None
                    if lim is None or lim.get("lower") is None
                    else [float(lim.get("lower")), float(lim.get("upper", "0"))],
                }
            )
        else:
            link, mode = name.split(":", 1)
            coords.append(
                {
                    "name": name,
                    "kind": "modal amplitude",
                    "link": link,
                    "family": "transverse" if mode.endswith("b") else "primary",
                    "unit": "m (tip deflection of the mode)",
                }
            )
    flexible = []
    for info in robot.links:
        s, g = info.spec, info.geometry
        flexible.append(
            {
                "link": info.name,
                "shape": s.shape,
                "modes_per_family": s.modes,
                "segments": s.segment_count,
                "length_m": g.length,
                "direction": np.round(g.direction, 12).tolist(),
                "families": [
                    {
                        "axis": np.round(a, 12).tolist(),
                        "EI_Nm2": ei,
                        "coordinates": info.coordinates[f * s.modes : (f + 1) * s.modes],
                    }
                    for f, (a, ei) in enumerate(g.families)
                ],
                "mass_kg": robot.link_mass(info.name),
                "rhoA_kg_per_m": robot.link_mass(info.name) / g.length,
                "damping_ratio": s.damping,
            }
        )
    freqs = robot.natural_frequencies(q0, locked=True).tolist() if robot.n_elastic else []
    sag: dict[str, Any] = {
        "gravity_m_s2": robot.model.gravity.linear.tolist(),
        "enabled": robot.gravity_enabled,
    }
    if robot.n_elastic and robot.gravity_enabled:
        qs = robot.static_equilibrium(q0)
        ee0 = robot.end_effector_position(q0)
        ee = robot.end_effector_position(qs)
        sag.update(
            {
                "elastic_coordinates": {
                    n: float(v)
                    for n, v in zip(robot.coordinate_names[robot.n_rigid :], qs[robot.n_rigid :], strict=True)
                },
                "end_effector_displacement_m": (ee - ee0).tolist(),
                "end_effector_sag_m": float(np.linalg.norm(ee - ee0)),
            }
        )
    actuators = []
    for k, name in enumerate(robot.actuator_names):
        j = joints.get(name)
        lim = j.find("limit") if j is not None else None
        drives = [robot.coordinate_names[i] for i in np.flatnonzero(robot.actuation_matrix[:, k])]
        effort = lim.get("effort") if lim is not None else None
        actuators.append({"name": name, "drives": drives, "effort_limit": None if effort is None else float(effort)})
    return {
        "robot": robot.name,
        "source": robot.source_path,
        "coordinates": coords,
        "links": [
            {"name": n, "mass_kg": robot.link_mass(n), "flexible": n in robot.flexible} for n in robot.link_names()
        ],
        "total_mass_kg": float(sum(robot.link_mass(n) for n in robot.link_names())),
        "flexible_links": flexible,
        "natural_frequencies_locked_hz": freqs,
        "static_sag_at_neutral": sag,
        "actuators": actuators,
        "end_effector": {
            "frame": robot.end_effector_frame,
            "position_at_neutral_m": robot.end_effector_position(q0).tolist(),
        },
    }


def run_inspect(args: argparse.Namespace) -> int:
    robot = _load_model(args.model)
    d = describe(robot)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    _print(d)
    return 0


def _print(d: dict[str, Any]) -> None:
    def vec(v: list[float], fmt: str = ".4g") -> str:
        return "(" + ", ".join(format(x, fmt) for x in v) + ")"

    print(f"robot {d['robot']}  ({d['source']})")
    print(f"\ncoordinates ({len(d['coordinates'])}):")
    for c in d["coordinates"]:
        if c["kind"] == "joint":
            lim = "" if c["limits"] is None else f"  limits [{c['limits'][0]:.4g}, {c['limits'][1]:.4g}] {c['unit']}"
            print(f"  {c['name']:32s} {c['type']} joint, axis {vec(c['axis'])}{lim}")
        else:
            print(f"  {c['name']:32s} modal amplitude of {c['link']} ({c['family']} bending) [m]")
    print(f"\nlinks (total mass {d['total_mass_kg']:.4g} kg):")
    for lk in d["links"]:
        print(f"  {lk['name']:32s} {lk['mass_kg']:10.4g} kg" + ("  flexible" if lk["flexible"] else ""))
    if d["flexible_links"]:
        print("\nflexible links:")
        for f in d["flexible_links"]:
            print(
                f"  {f['link']}: {f['shape']}, {f['modes_per_family']} mode(s) per family, {f['segments']} segments, "
                f"L = {f['length_m']:.4g} m along {vec(f['direction'])}, rho A = {f['rhoA_kg_per_m']:.4g} kg/m, "
                f"damping ratio {f['damping_ratio']:g}"
            )
            for fam in f["families"]:
                print(
                    f"    bending about {vec(fam['axis'])}: EI = {fam['EI_Nm2']:g} N m^2  "
                    f"({', '.join(fam['coordinates'])})"
                )
    else:
        print("\nflexible links: none (rigid robot)")
    fr = d["natural_frequencies_locked_hz"]
    if fr:
        print("\nnatural frequencies, joints locked at the neutral configuration [Hz]:")
        print("  " + ", ".join(f"{x:.4g}" for x in fr))
    s = d["static_sag_at_neutral"]
    if "end_effector_sag_m" in s:
        print(f"\nstatic gravity sag at the neutral configuration (g = {vec(s['gravity_m_s2'])} m/s^2):")
        for n, v in s["elastic_coordinates"].items():
            print(f"  {n:32s} {v * 1e3:9.3f} mm")
        print(
            f"  end-effector {d['end_effector']['frame']} moves {s['end_effector_sag_m'] * 1e3:.3f} mm "
            f"by {vec([x * 1e3 for x in s['end_effector_displacement_m']], '.3f')} mm"
        )
    elif d["flexible_links"]:
        print("\nstatic gravity sag: gravity is off")
    print(f"\nactuators ({len(d['actuators'])}):")
    for a in d["actuators"]:
        eff = (
            ""
            if a["effort_limit"] is None or not math.isfinite(a["effort_limit"])
            else f"  effort limit {a['effort_limit']:g}"
        )
        print(f"  {a['name']:32s} drives {', '.join(a['drives'])}{eff}")
    e = d["end_effector"]
    print(f"\nend-effector frame {e['frame']} at {vec(e['position_at_neutral_m'])} m (neutral)")
