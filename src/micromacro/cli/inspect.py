"""``micromacro inspect MODEL [--json]``: what a flexible robot is made of (coordinates, masses,
link lengths and joint offsets, flexible links, frequencies, gravity sag, actuators;
:func:`micromacro.model.inspection.describe`).

``MODEL`` is a URDF, ``example-robot-data:<name>``, or a scenario (a shipped case name or a
``.toml`` file: its nominal robot).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING, Any

from .common import add_command

if TYPE_CHECKING:
    from ..model.robot import FlexibleRobot


def add_parser(sub: argparse._SubParsersAction) -> None:
    q = add_command(
        sub,
        "inspect",
        help="print a robot's coordinates, link lengths, masses, flexible links, frequencies, sag and actuators",
        examples=[
            ("micromacro inspect example-robot-data:xarm7", "a rigid robot: its link lengths and joint offsets, "
             "to choose the link to make flexible"),
            ("micromacro inspect xarm7_flex.urdf", "after flexify: the locked frequencies, the sag, the convergence"),
            ("micromacro inspect fig3a --json", "a scenario's nominal robot, as one JSON object"),
        ],
    )  # fmt: skip
    q.add_argument("model", help="URDF file, example-robot-data:<name>, or a scenario (case name or .toml)")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    from .flexify import add_lock_option

    add_lock_option(q)
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..model.inspection import describe
    from .flexify import parse_locks

    d = describe(_load_model(args.model, parse_locks(args.lock)))
    c = d["configuration"]
    if c["neutral_outside_limits"]:
        print(
            "micromacro inspect: warning: the neutral configuration (zero angles) is outside the joint limits ("
            + "; ".join(c["neutral_outside_limits"])
            + "): reporting at a pose within them instead, "
            + ", ".join(f"{k} = {v:.4g}" for k, v in c["joints"].items()),
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    _print(d, args.model)
    return 0


def _load_model(text: str, locks: dict[str, float] | None = None) -> FlexibleRobot:
    """The robot of ``text``: a scenario file or shipped case (its nominal robot) or a URDF."""
    from pathlib import Path

    from ..exceptions import ParameterError
    from ..model.robot import load_robot
    from ..studies.scenarios import available_cases

    if text.endswith(".toml") or (not Path(text).exists() and text in available_cases()):
        from .common import load_scenario

        if locks:
            raise ParameterError("--lock is for a URDF: a scenario locks joints with [nominal] locked_joints")
        return load_scenario(text).nominal_robot()
    return load_robot(text, locked_joints=locks)


def _print_chain(d: dict[str, Any], vec: Any, model: str) -> None:
    """The link lengths and joint offsets (the file's links after a joint), and on a rigid robot
    how to make one flexible."""
    rows = d["chain"]
    if not rows:
        return
    print("\nlink lengths and joint offsets (in the file; offset: the child joint's origin in the link's frame):")
    for r in rows:
        length = "length -" if r["length_m"] is None else f"length {r['length_m']:.4g} m"
        print(f"  {r['link']:32s} after {r['joint']} ({r['joint_type']}), {length}, {r['mass_kg']:.4g} kg")
        for c in r["children"]:
            print(f"    -> {c['joint']} ({c['type']}) at {vec(c['offset_m'])} m, {c['distance_m']:.4g} m away")
    if not d["flexible_links"]:
        bend = [r["link"] for r in rows if r["can_bend"]]
        if bend:
            longest = max((r for r in rows if r["can_bend"]), key=lambda r: r["length_m"])
            print(
                f"  links that can bend (a movable joint, a length, a mass): {', '.join(bend)}; e.g. "
                f"micromacro flexify {model} --link {longest['link']} --frequency HZ -o OUT.urdf"
            )


def _print(d: dict[str, Any], model: str = "MODEL") -> None:
    def vec(v: list[float], fmt: str = ".4g") -> str:
        return "(" + ", ".join(format(x, fmt) for x in v) + ")"

    print(f"robot {d['robot']}  ({d['source']})")
    cfg = d["configuration"]
    locks = [
        f"{k} = {v:.4g}" + (" (gripper, locked by default)" if k in cfg["locked_by_default"] else "")
        for k, v in cfg["locked_joints"].items()
    ]
    locks += [
        f"{k} = {v:.4g} (fixed in the file)" for k, v in cfg["locked_in_file"].items() if k not in cfg["locked_joints"]
    ]
    if locks:
        print("locked joints: " + ", ".join(locks))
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
    _print_chain(d, vec, model)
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
        where = "a pose within the joint limits" if cfg["neutral_outside_limits"] else "the neutral configuration"
        print(f"\nnatural frequencies, joints locked at {where} [Hz]:")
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
    at = "a pose within the joint limits" if cfg["neutral_outside_limits"] else "neutral"
    print(f"\nend-effector frame {e['frame']} at {vec(e['position_at_neutral_m'])} m ({at})")
    conv = d.get("convergence")
    if conv:
        print("\nconvergence per flexible link (joints and other links locked, neutral configuration):")
        for lk in conv["links"]:
            r, c = lk["reference"], lk["converged_plant"]
            print(f"  {lk['link']}: {lk['shape']}, {lk['modes']} mode(s), {lk['segments']} segments")
            print(f"    frequencies [Hz]     {', '.join(f'{x:.4g}' for x in lk['frequencies_hz'])}")
            if lk["discretisation_error"] is None:
                print(f"    discretisation error {lk.get('discretisation_note', 'not estimated')}")
            else:
                pct = ", ".join(f"{100 * x:+.2f}" for x in lk["discretisation_error"])
                print(f"    discretisation error {pct} % (estimated from twice the segments)")
            diff = ", ".join(f"{100 * x:+.2f}" for x in lk["frequency_difference_to_reference"])
            print(
                f"    vs reference          {diff}"
                f" % ({r['shape']}, {r['modes']} modes, {r['segments']} segments: "
                f"{', '.join(f'{x:.4g}' for x in r['frequencies_hz'])} Hz)"
            )
            print(
                f"    static tip sag       {lk['tip_sag_m'] * 1e3:.3f} mm, reference {r['tip_sag_m'] * 1e3:.3f} mm "
                f"({100 * lk['tip_sag_difference_to_reference']:+.1f} %); converged plant ({c['modes']} {c['shape']} "
                f"modes, {c['segments']} segments) {c['tip_sag_m'] * 1e3:.3f} mm "
                f"({100 * lk['converged_plant_tip_sag_difference_to_reference']:+.2f} %)"
            )
        print(f"  recommended actual robot: {conv['recommended_actual_robot']}")
