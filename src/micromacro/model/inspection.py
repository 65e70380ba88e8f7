"""What a flexible robot is made of, as a JSON-ready dict (what ``micromacro inspect`` prints):
its coordinates, links and masses, flexible links (modes, segments, stiffness), natural
frequencies, gravity sag at the neutral configuration, actuators (with their rotor inertia) and
end-effector; and, per flexible link, how far the model is from converged (:func:`convergence`):
its frequencies' estimated discretisation error, and its first frequencies and static tip sag
beside a converged reference (clamped-mass, 3 modes, 32+ segments) and the converged plant
(:meth:`FlexibleRobot.converged`, the recommended "actual robot").

For choosing which link to make flexible, :func:`chain` gives every link's joint offsets and
length as ``flexify`` would take them; :func:`mark_locked` and :func:`locked_in_file` record and
read the joints ``flexify --lock`` fixed in a file (``<locked_joint joint= value=/>`` elements,
direct children of ``<robot>``, ignored by plain URDF tools like ``<flexible>``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .urdf import parse_urdf

REFERENCE_MODES = 3  # the converged reference: clamped-mass modes per link
REFERENCE_MIN_SEGMENTS = 32  # and at least this many segments (more when 0.5 % needs them)

LOCKED_TAG = "locked_joint"

if TYPE_CHECKING:
    import xml.etree.ElementTree as ET

    from .robot import FlexibleRobot


def mark_locked(tree: ET.ElementTree[ET.Element], values: dict[str, float]) -> None:
    """Record in ``tree`` (in place) that the joints ``values`` (joint -> value [rad or m]) were
    locked into ``fixed`` joints: one ``<locked_joint joint="NAME" value="V"/>`` each, replacing
    an older record of the same joint."""
    import xml.etree.ElementTree as ET

    root = tree.getroot()
    for el in list(root.findall(LOCKED_TAG)):
        if el.get("joint") in values:
            root.remove(el)
    for name, value in values.items():
        ET.SubElement(root, LOCKED_TAG, {"joint": name, "value": repr(float(value))})


def locked_in_file(urdf: str | ET.ElementTree[ET.Element]) -> dict[str, float]:
    """The joints a file records as locked (:func:`mark_locked`): joint -> value [rad or m]."""
    tree = parse_urdf(urdf) if isinstance(urdf, str) else urdf
    out: dict[str, float] = {}
    for el in tree.getroot().findall(LOCKED_TAG):
        try:
            out[el.get("joint", "")] = float(el.get("value", "nan"))
        except ValueError:
            continue  # a damaged record is not a lock
    return {k: v for k, v in out.items() if k}


def chain(urdf: str | ET.ElementTree[ET.Element]) -> list[dict[str, Any]]:
    """Every link after a joint, in file order, with what ``flexify --link`` would take for it
    (JSON-ready; lengths in [m], masses in [kg]):

    ``link``; ``joint`` and ``joint_type``: its parent joint (the beam's clamped root);
    ``children``: each child joint's ``joint``, ``type`` and ``offset_m``, the translation of its
    origin in this link's frame (the joint offset along the chain), with ``distance_m`` its norm;
    ``length_m``: the distance from the link's joint to its farthest child joint (``flexify``'s
    default beam length; ``None`` without a child joint away from the origin); ``mass_kg``;
    ``can_bend``: a mass, a length and a revolute, continuous or prismatic parent joint (a fixed
    one needs ``--axis``)."""
    from .geometry import LENGTH_TOL, child_joints, inertia_of, origin_of

    tree = parse_urdf(urdf) if isinstance(urdf, str) else urdf
    root = tree.getroot()
    parents = {c.get("link"): j for j in root.findall("joint") if (c := j.find("child")) is not None}
    rows = []
    for lk in root.findall("link"):
        name = lk.get("name", "")
        pj = parents.get(name)
        if pj is None:
            continue  # the root link
        children = []
        for c in child_joints(root, name):
            offset = np.asarray(origin_of(c).translation, dtype=float)
            children.append(
                {
                    "joint": c.get("name"),
                    "type": c.get("type"),
                    "offset_m": np.round(offset, 12).tolist(),
                    "distance_m": float(np.linalg.norm(offset)),
                }
            )
        far = max((c["distance_m"] for c in children), default=0.0)
        length = far if far > LENGTH_TOL else None
        mass = float(inertia_of(lk).mass)
        rows.append(
            {
                "link": name,
                "joint": pj.get("name"),
                "joint_type": pj.get("type"),
                "children": children,
                "length_m": length,
                "mass_kg": mass,
                "can_bend": bool(
                    length is not None and mass > 0.0 and pj.get("type") in ("revolute", "continuous", "prismatic")
                ),
            }
        )
    return rows


def describe(robot: FlexibleRobot) -> dict[str, Any]:
    """What ``micromacro inspect`` prints, as a JSON-ready dict: lengths in [m], masses in [kg],
    EI in [N m^2], frequencies in [Hz] (joints locked at the neutral configuration), the static
    gravity sag there in [m] (coordinates in their units: [rad] or [m] for joints, [m] of tip
    deflection for modal amplitudes)."""
    tree = parse_urdf(robot.source_xml)
    root = tree.getroot()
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
                    "axis": [float(v) for v in (axis.get("xyz", "1 0 0") if axis is not None else "1 0 0").split()],
                    "unit": "m" if (j is not None and j.get("type") == "prismatic") else "rad",
                    "limits": None
                    if lim is None or lim.get("lower") is None
                    else [float(lim.get("lower", "nan")), float(lim.get("upper", "0"))],  # lower: given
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
                "segments": info.segments,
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
    out = {
        "robot": robot.name,
        "source": robot.source_path,
        "configuration": {
            "joints": dict(zip(robot.rigid_joints, q0[: robot.n_rigid].tolist(), strict=True)),
            "neutral_outside_limits": outside,
            "locked_joints": dict(robot.locked_joints),
            "locked_by_default": robot.locked_by_default,
            "locked_in_file": locked_in_file(tree),
        },
        "chain": chain(tree),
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
    if robot.n_elastic:
        out["convergence"] = convergence(robot)
    return out


def _link_frequencies(robot: FlexibleRobot) -> dict[str, np.ndarray]:
    """Each flexible link's natural frequencies [Hz] with the joints and the other links locked
    (its own block of M and K at the neutral configuration), ascending."""
    import scipy.linalg

    m = robot.mass_matrix(robot.neutral())
    out = {}
    for name, s in robot.elastic_slices.items():
        w2 = scipy.linalg.eigh(robot.stiffness_matrix[s, s], m[s, s], eigvals_only=True)
        out[name] = np.sqrt(np.maximum(w2, 0.0)) / (2.0 * np.pi)
    return out


def _tip_sag(robot: FlexibleRobot) -> dict[str, float]:
    """Each flexible link's static tip deflection [m] relative to its root (first bending family:
    sum_i phi_i(L) a_i) at the static equilibrium under gravity, joints at the neutral angles;
    zeros with gravity off."""
    q0 = robot.neutral()
    qs = robot.static_equilibrium(q0) if robot.gravity_enabled else q0
    out = {}
    for info in robot.links:
        ms = info.modes[0]
        a = qs[robot.elastic_slices[info.name]][: ms.count]
        out[info.name] = float(ms.evaluate(ms.length, 0)[0] @ a)
    return out


def convergence(robot: FlexibleRobot) -> dict[str, Any]:
    """How far the model's flexible links are from converged, per link (JSON-ready): the link's
    own first frequencies [Hz] (joints and other links locked, neutral configuration), their
    estimated discretisation error (Richardson: the model on twice the segments, the chain's
    error O(1/N^2): (f_N - f_2N) / (1 - 1/4) / f_2N) and its static tip sag [m], beside a
    converged reference (clamped-mass, :data:`REFERENCE_MODES` modes, at least
    :data:`REFERENCE_MIN_SEGMENTS` segments and the 0.5 % default) and the converged plant
    (:meth:`FlexibleRobot.converged`), with the relative differences [-]. When twice the
    segments would exceed the robot's budget of segment joints
    (:data:`~micromacro.model.expand.MAX_SEGMENT_JOINTS`) the discretisation error is not
    estimated (``null``, and ``discretisation_note`` says why)."""
    from ..exceptions import ParameterError

    segs = {info.name: info.segments for info in robot.links}
    note = None
    try:
        fine = robot.with_structure(segments={k: 2 * v for k, v in segs.items()})
    except ParameterError as e:
        if e.name != "max_segment_joints":
            raise
        fine, note = None, f"not estimated: twice the segments would be {e}"
    reference = robot.with_structure(modes=REFERENCE_MODES, shape="clamped-mass")
    ref_segs = {info.name: max(REFERENCE_MIN_SEGMENTS, info.segments) for info in reference.links}
    reference = reference.with_structure(segments=ref_segs)
    converged = robot.converged()
    f_model, f_fine = _link_frequencies(robot), None if fine is None else _link_frequencies(fine)
    f_ref, f_conv = _link_frequencies(reference), _link_frequencies(converged)
    sag_model, sag_ref, sag_conv = _tip_sag(robot), _tip_sag(reference), _tip_sag(converged)
    links = []
    for info in robot.links:
        name = info.name
        err = None if f_fine is None else (f_model[name] - f_fine[name]) / 0.75 / f_fine[name]
        # the reference has REFERENCE_MODES modes per family: the model's lowest frequencies
        # against as many of the reference's (a model with more modes: its higher ones have none)
        k = min(len(f_model[name]), len(f_ref[name]))
        ref = f_ref[name][:k]
        sag_r = sag_ref[name]
        links.append(
            {
                "link": name,
                "shape": info.spec.shape,
                "modes": info.spec.modes,
                "segments": info.segments,
                "frequencies_hz": f_model[name].tolist(),
                "discretisation_error": None if err is None else err.tolist(),
                **({"discretisation_note": note} if note else {}),
                "tip_sag_m": sag_model[name],
                "reference": {
                    "shape": "clamped-mass",
                    "modes": REFERENCE_MODES,
                    "segments": ref_segs[name],
                    "frequencies_hz": f_ref[name].tolist(),
                    "tip_sag_m": sag_r,
                },
                "converged_plant": {
                    "shape": converged.flexible[name].shape,
                    "modes": converged.flexible[name].modes,
                    "segments": next(i.segments for i in converged.links if i.name == name),
                    "frequencies_hz": f_conv[name].tolist(),
                    "tip_sag_m": sag_conv[name],
                },
                "frequency_difference_to_reference": (f_model[name][:k] / ref - 1.0).tolist(),
                "tip_sag_difference_to_reference": (sag_model[name] / sag_r - 1.0) if sag_r else 0.0,
                "converged_plant_tip_sag_difference_to_reference": (sag_conv[name] / sag_r - 1.0) if sag_r else 0.0,
            }
        )
    return {
        "links": links,
        "recommended_actual_robot": "the converged plant: FlexibleRobot.converged(), or [plant] structure = "
        '"converged" in a scenario (clamped-mass modes, segments within 0.5 % per mode)',
    }
