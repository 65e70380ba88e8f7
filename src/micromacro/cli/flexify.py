"""``micromacro flexify``: mark links of any URDF flexible.

    micromacro flexify IN.urdf --link NAME (--EI VALUE | --frequency HZ) [--EI-transverse V] [--modes K]
        [--shape clamped-free|clamped-mass] [--segments N] [--length L] [--damping Z]
        [--axis "X Y Z"] [--link NAME2 --EI ...] [--add-frame NAME PARENT "X Y Z"]
        [--lock JOINT=VALUE ...] [--base free-floating|free-flying|fixed [--base-mass KG]
        [--base-inertia "I" | "I1 I2 I3" | "IXX IXY IXZ IYY IYZ IZZ"] [--base-actuators A]]
        -o OUT.urdf [--force]

``--frequency HZ`` instead of ``--EI``: the EI that gives the link that first locked natural
frequency (the link clamped at its root, carrying what lies beyond it;
:func:`micromacro.model.sizing.ei_for_frequency`); ``--frequency-transverse`` the same for
``--EI-transverse``. Every option after a ``--link`` belongs to that link, up to the next ``--link``. ``IN`` may be
``example-robot-data:<name>`` (the package's own file; its ``package://`` mesh paths are kept,
they are resolved when the robot is loaded). ``--lock JOINT=VALUE`` writes that joint as a
``fixed`` joint at VALUE [rad or m] (Pinocchio's ``buildReducedModel``). An existing ``OUT`` is replaced only with
``--force``; the source file itself is never overwritten. ``--base`` writes the robot's base as a
``<floating_base>`` element (:mod:`micromacro.model.urdf`): the file then loads on a spacecraft
(docs/space.md); ``--base fixed`` removes one the source has.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, TypedDict

from .common import add_command, add_force, add_out, info, out_option, required_group

if TYPE_CHECKING:
    from ..model.urdf import FlexibleLink

_LINK_KEYS = ("EI", "EI_transverse", "modes", "shape", "segments", "length", "damping", "axis")
TRIAL_EI = 100.0  # [N m^2] the EI of the one eigen-analysis of --frequency (any value: f scales as sqrt(EI))


class _LinkGroup(argparse.Action):
    """``--link NAME`` opens a new group of per-link options."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        groups = list(getattr(namespace, "link_groups", None) or [])
        if any(g["link"] == values for g in groups):
            parser.error(f"--link {values} is given twice")
        groups.append({"link": values})
        namespace.link_groups = groups


class _LinkOption(argparse.Action):
    """A per-link option: stored in the group of the last ``--link``."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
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
    x, y, z = v
    return x, y, z


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "flexify",
        help="mark links of a URDF flexible (adds <flexible> elements, keeps everything else)",
        description="Mark links of any URDF flexible. Options after --link NAME belong to that link, up to the "
        "next --link; each link takes --EI or --frequency.",
        examples=[
            (
                "micromacro flexify example-robot-data:xarm7 --lock joint3=0 --link link4 --EI 100 "
                "--EI-transverse 100 -o xarm7_flex.urdf",
                "the xArm7's forearm flexible in both bending planes, joint 3 locked (docs/stock-arms.md)",
            ),
            (
                "micromacro flexify robot.urdf --link forearm --frequency 8 -o robot_flex.urdf",
                "the EI that gives the forearm a first locked natural frequency of 8 Hz",
            ),
            (
                "micromacro inspect robot.urdf",
                "first: the link lengths and joint offsets, to choose the link (then inspect the result)",
            ),
        ],
    )
    p.add_argument("urdf", help="source URDF (or example-robot-data:<name>)")
    req = required_group(p)
    add_out(req, metavar="OUT.urdf", help="where to write the flexified URDF", required=True,
            aliases=("--output",))  # fmt: skip
    req.add_argument("--link", action=_LinkGroup, metavar="NAME", help="a link to make flexible (repeatable)")
    req.add_argument(
        "--EI",
        action=_LinkOption,
        type=float,
        metavar="N_M2",
        help="bending stiffness [N m^2] of the link (this or --frequency, for each --link)",
    )
    req.add_argument(
        "--frequency",
        action=_LinkOption,
        type=float,
        metavar="HZ",
        help="instead of --EI: the link's first locked natural frequency [Hz] (clamped at its root, carrying "
        "what lies beyond it, joints at the neutral pose); its EI is computed with this model",
    )
    add_force(p, "OUT.urdf")
    p.add_argument(
        "--EI-transverse",
        dest="EI_transverse",
        action=_LinkOption,
        type=float,
        metavar="N_M2",
        help="stiffness [N m^2] of the second bending family (about beam x axis): spatial bending",
    )
    p.add_argument(
        "--frequency-transverse",
        dest="frequency_transverse",
        action=_LinkOption,
        type=float,
        metavar="HZ",
        help="instead of --EI-transverse: the second family's first locked natural frequency [Hz]",
    )
    p.add_argument("--modes", action=_LinkOption, type=int, help="assumed modes per family (default 1)")
    p.add_argument(
        "--shape",
        action=_LinkOption,
        choices=["clamped-free", "clamped-mass"],
        help="the assumed mode shapes: clamped-free (default) or clamped-mass (with the mass the link carries)",
    )
    p.add_argument(
        "--segments",
        action=_LinkOption,
        type=int,
        help="rigid segments (default: 0.5 %% accurate, 8 for one clamped-free mode)",
    )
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
    add_lock_option(p)
    p.add_argument(
        "--base",
        choices=["fixed", "free-floating", "free-flying"],
        help="the robot on a spacecraft: a <floating_base> element (fixed: remove it); docs/space.md",
    )
    p.add_argument(
        "--base-mass", type=float, metavar="KG", help="the floating base's mass [kg] (default: the root link's)"
    )
    p.add_argument(
        "--base-inertia",
        type=_numbers,
        metavar='"I ..."',
        help="its inertia about its centre of mass [kg m^2]: 1 number (planar), 3 principal or 6 "
        '"ixx ixy ixz iyy iyz izz" (default: the root link\'s)',
    )
    p.add_argument(
        "--base-actuators",
        metavar="A",
        help="a free-flying base's actuated coordinates: attitude, all, or names separated by commas",
    )
    p.set_defaults(func=run, link_groups=[])


def _numbers(text: str) -> tuple[float, ...]:
    try:
        v = tuple(float(a) for a in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not numbers") from None
    if not v:
        raise argparse.ArgumentTypeError(f"{text!r} is not numbers")
    return v


class _BaseArguments(TypedDict):
    """The base keywords of :func:`micromacro.model.urdf.flexify`."""

    base: str | None
    base_mass: float | None  # [kg]
    base_inertia: float | Sequence[float] | None  # [kg m^2]
    base_actuators: str | Sequence[str] | None


def _base_arguments(args: argparse.Namespace) -> _BaseArguments:
    """``mm.flexify``'s base arguments of ``--base``, ``--base-mass``, ``--base-inertia``, ``--base-actuators``."""
    inertia = args.base_inertia
    actuators = args.base_actuators
    if actuators is not None:
        names = [a for a in actuators.replace(",", " ").split() if a]
        actuators = names[0] if len(names) == 1 else names
    return {
        "base": args.base,
        "base_mass": args.base_mass,
        "base_inertia": inertia[0] if inertia is not None and len(inertia) == 1 else inertia,
        "base_actuators": actuators,
    }


def add_lock_option(p: argparse.ArgumentParser) -> None:
    """``--lock JOINT=VALUE`` (repeatable), collected in ``args.lock``."""
    p.add_argument(
        "--lock",
        action="append",
        default=[],
        metavar="JOINT=VALUE",
        help="lock a joint at VALUE [rad or m] (a reduced model, as Pinocchio's buildReducedModel); "
        "repeatable. Gripper joints (finger/gripper in the name) are locked at 0 by default",
    )


def parse_locks(items: list[str]) -> dict[str, float] | None:
    """``["JOINT=VALUE", ...]`` as joint -> value [rad or m]; ``None`` when empty.

    Raises:
        ParameterError: an item that is not JOINT=NUMBER, or a joint given twice.
    """
    import math

    from ..exceptions import ParameterError

    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            v = float(value)
        except ValueError:
            v = math.nan
        if not sep or not name.strip() or not math.isfinite(v):
            raise ParameterError(f"--lock {item!r}: expected JOINT=VALUE (a finite number [rad or m])", name="--lock")
        if name.strip() in out:
            raise ParameterError(f"--lock {name.strip()} is given twice", name="--lock")
        out[name.strip()] = v
    return out or None


def _link_specs(groups: list[dict[str, Any]]) -> tuple[dict[str, FlexibleLink], dict[str, dict[str, float]]]:
    """The ``FlexibleLink`` of each ``--link`` group (``--frequency``: EI at :data:`TRIAL_EI` for
    now) and the target frequencies [Hz] by link and bending family.

    Raises:
        ParameterError: a group with neither or both of --EI and --frequency (or of their transverse pair).
    """
    from ..exceptions import ParameterError
    from ..model.urdf import FlexibleLink

    links: dict[str, FlexibleLink] = {}
    targets: dict[str, dict[str, float]] = {}
    for g in groups:
        name = str(g["link"])
        fields = {k: g[k] for k in _LINK_KEYS if k in g}
        for family, ei_key, f_key in (
            ("primary", "EI", "frequency"),
            ("transverse", "EI_transverse", "frequency_transverse"),
        ):
            option, f_option = "--" + ei_key.replace("_", "-"), "--" + f_key.replace("_", "-")
            if ei_key in g and f_key in g:
                raise ParameterError(f"--link {name}: give {option} or {f_option}, not both", name=f_option)
            if f_key in g:
                fields[ei_key] = TRIAL_EI
                targets.setdefault(name, {})[family] = float(g[f_key])
        if "EI" not in fields:
            raise ParameterError(
                f"--link {name}: --EI VALUE is required (bending stiffness [N m^2]), or instead --frequency HZ "
                "(the link's first locked natural frequency)",
                name="--EI",
            )
        links[name] = FlexibleLink(**fields)
    return links, targets


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import os
    import tempfile
    from pathlib import Path

    from ..exceptions import ParameterError
    from ..files import check_output_file, write_atomic
    from ..model.frames import add_fixed_frame, lock_joints
    from ..model.inspection import mark_locked
    from ..model.robot import load_robot
    from ..model.sizing import ei_for_frequency
    from ..model.urdf import flexify, parse_urdf, tree_bytes
    from .sources import source_path

    if not args.link_groups:
        raise ParameterError("give at least one --link NAME --EI VALUE (or --frequency HZ)", name="--link")
    links, targets = _link_specs(args.link_groups)
    src = source_path(args.urdf)
    out = check_output_file(args.out, out_option(args), args.force, source=src)
    locks = parse_locks(args.lock)
    base = {k.replace("_", "-"): v for k, v in _base_arguments(args).items()}
    if args.base is None and any(v is not None for v in base.values()):
        given = ", ".join(f"--{k}" for k, v in base.items() if v is not None)
        raise ParameterError(f"{given} given without --base: add --base free-floating or free-flying", name="--base")
    with tempfile.TemporaryDirectory(prefix="micromacro-flexify-") as tmp:
        if args.add_frame or locks:
            tree = parse_urdf(src)
            for name, parent, xyz in args.add_frame:
                add_fixed_frame(tree, name, parent, _axis_or_error(xyz, name))
            if locks:
                mark_locked(tree, lock_joints(tree, locks))  # recorded in the file: inspect and run list them
            staged = Path(tmp) / Path(src).name
            write_atomic(staged, tree_bytes(tree))
            src = str(staged)
        # write beside the output, check that it loads, then move it in place
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, candidate = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".urdf")
        os.close(fd)
        try:
            flexify(src, candidate, links, **_base_arguments(args))
            robot = load_robot(candidate, gravity=False)  # it loads (a floating base refuses gravity)
            if targets:  # --frequency: EI = EI_trial (f / f_trial)^2 from this model, then the file again
                for name, t in targets.items():
                    for family, f in t.items():  # all from the one trial model
                        ei = ei_for_frequency(robot, name, f, family)
                        if family == "primary":
                            links[name] = dataclasses.replace(links[name], EI=ei)
                        else:
                            links[name] = dataclasses.replace(links[name], EI_transverse=ei)
                flexify(src, candidate, links, **_base_arguments(args))
                robot = load_robot(candidate, gravity=False)
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(candidate, 0o666 & ~mask)  # a normal file, not the 0600 of a temporary one
            os.replace(candidate, out)
        finally:
            if os.path.exists(candidate):
                os.unlink(candidate)

    def sized_note(link: str, family: str) -> str:
        f = targets.get(link, {}).get(family)
        return "" if f is None else f" for {f:g} Hz"

    names = ", ".join(
        f"{lk} (EI {s.EI:.6g}{sized_note(lk, 'primary')}"
        + (f", EI_transverse {s.EI_transverse:.6g}{sized_note(lk, 'transverse')}" if s.EI_transverse else "")
        + ")"
        for lk, s in links.items()
    )
    lines = [f"wrote {out}: flexible {names}; coordinates {', '.join(robot.coordinate_names)}"]
    if targets:
        lines.append(
            "  EI from the frequency: the link clamped at its root carrying what lies beyond it (its other bending "
            "family held), joints at the neutral pose (micromacro.model.sizing)"
        )
    if robot.base.floating:
        mass = "the root link's mass" if robot.base.mass is None else f"{robot.base.mass:g} kg"
        lines.append(
            f"floating base ({robot.base.kind}, <floating_base>): {mass}; coordinates {', '.join(robot.base_joints)}; "
            f"actuated: {', '.join(robot.actuator_names)}"
        )
    if locks:
        lines.append(f"locked (fixed in the file): {', '.join(f'{k} = {v:g}' for k, v in locks.items())}")
    if robot.locked_by_default:
        lines.append(
            f"gripper joint(s) locked by default when loaded: {', '.join(robot.locked_by_default)} "
            "(a scenario's [nominal] lock_grippers = false keeps them movable)"
        )
    info(args, *lines)
    return 0


def _axis_or_error(text: str, name: str) -> tuple[float, float, float]:
    from ..exceptions import ParameterError

    try:
        return _axis(text)
    except argparse.ArgumentTypeError as e:
        raise ParameterError(f"--add-frame {name}: position {e}", name="--add-frame", value=text) from None
