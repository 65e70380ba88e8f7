"""What a flexible robot is made of, as a JSON-ready dict (what ``micromacro inspect`` prints):
its coordinates, links and masses, flexible links (modes, segments, stiffness), natural
frequencies, gravity sag at the neutral configuration, actuators (with their rotor inertia) and
end-effector."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .urdf import parse_urdf

if TYPE_CHECKING:
    from .robot import FlexibleRobot


def describe(robot: FlexibleRobot) -> dict[str, Any]:
    """What ``micromacro inspect`` prints, as a JSON-ready dict: lengths in [m], masses in [kg],
    EI in [N m^2], frequencies in [Hz] (joints locked at the neutral configuration), the static
    gravity sag there in [m] (coordinates in their units: [rad] or [m] for joints, [m] of tip
    deflection for modal amplitudes)."""
    root = parse_urdf(robot.source_xml).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    q0 = robot.neutral()
    outside = robot.outside_limits(q0)
    if outside:  # the neutral pose is outside the joint limits (Kinova): report within them
        q0 = robot.default_pose()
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
        actuators.append(
            {
                "name": name,
                "drives": drives,
                "effort_limit": None if effort is None else float(effort),
                "rotor_inertia_kg_m2": float(robot.armature.get(name, 0.0)),  # reflected to the joint side
            }
        )
    return {
        "robot": robot.name,
        "source": robot.source_path,
        "configuration": {
            "joints": dict(zip(robot.rigid_joints, q0[: robot.n_rigid].tolist(), strict=True)),
            "neutral_outside_limits": outside,
            "locked_joints": dict(robot.locked_joints),
            "locked_by_default": robot.locked_by_default,
        },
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
