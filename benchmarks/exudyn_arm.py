"""The locked paper arm's free response on Exudyn (geometrically exact ANCF cables), built from the URDF.

The arm of ``models/micro_macro_4link.urdf`` with every joint locked (joint1..joint4 = 0.3, 0.9,
0.2, 0.3 rad, each relative to its parent link's tangent at the parent's end):

- link1 and link2: :class:`ObjectANCFCable2D` elements (Euler-Bernoulli bending, EI from the
  ``<flexible>`` tags, mass per length = link mass / length, no damping) on
  :class:`NodePoint2DSlope1` nodes, straight and stress-free in the reference configuration;
- the clamps: an :class:`ObjectJointGeneric` with ``constrainedAxes = [1, 1, 0, 0, 0, 1]`` (x, y
  and the rotation about z) between two :class:`MarkerBodyRigid`; on a cable such a marker's
  orientation is its slope's direction, so the joint ties positions and slope angles:
  the base to link1's root (0.3 rad), link1's tip to link2's root (0.9 rad), link2's tip to the
  micro arm (0.2 rad), the locked angle in the first marker's ``localHT``;
- motor2 and motor3: :class:`ObjectMassPoint2D` on the cables' tip nodes;
- the micro arm (link3, motor4, link4 at joint4 = 0.3 rad, payload): ONE
  :class:`ObjectRigidBody2D` with their total mass, centre of mass and inertia about it
  (:func:`rigid_part`, from the URDF's numbers).

The axial stiffness is not in the URDF (the library's beams are inextensible):
EA = :data:`AXIAL_FACTOR` x EI / L^2 = 1.12e8 N (link1), 5.6e7 N (link2). The payload's path
moves by 1.0e-4 m RMS from 1e4 to 1e5 and by 1.05e-5 m from 1e5 to 1e6 (16 elements; 1e6 vs 32
elements: 1.0e-5), as 1 / EA: at 1e5 the stretch puts the path about 1.1e-5 m RMS from the
inextensible limit, 3 % of the model difference with the library (3.6e-4 m). A stiffer EA costs
elements: the cubic cable locks (8 elements: 2.5e-5 m from 16 at 1e5, 2.2e-4 m at 1e6, 9e-4 m
at 1e7; ``useReducedOrderIntegration`` does not help). benchmarks/free_response.py re-measures
the 1e4 / 1e6 neighbours.

The explicit solvers (RK44, DOPRI5, ...) refuse the model ("explicit integrator detected object
... which contains constraints that cannot be solved": only coordinate constraints are
eliminated, and a clamp at a locked angle is not one); their stable step would be about 8e-6 s
anyway (the highest eigenfrequency, axial, 55 kHz with 16 elements).

Run: static equilibrium under gravity (``SolveStatic``), then gravity off and the free vibration
from that state at rest (``SolveDynamic``, generalized-alpha by default), the payload's world
position recorded by a :class:`SensorBody`.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import exudyn as exu

Array = NDArray[np.float64]

URDF = Path(__file__).resolve().parents[1] / "models" / "micro_macro_4link.urdf"
LOCKED = {"joint1": 0.3, "joint2": 0.9, "joint3": 0.2, "joint4": 0.3}  # [rad] the free-response case
FLEXIBLE = ("link1", "link2")  # the macro arm's beams, base to tip
MICRO_JOINT = "joint3"  # the joint at link2's tip that carries the rigid micro arm
PAYLOAD = "payload"
AXIAL_FACTOR = 1e5  # EA = AXIAL_FACTOR x EI / L^2 [N]: 1.12e8 N on link1, 5.6e7 N on link2
T_FINAL = 2.0  # [s] of free vibration
OUTPUT_DT = 1e-3  # [s] spacing of the recorded payload samples
SPECTRAL_RADIUS = 0.9  # generalized-alpha's rho_infinity [-] (Exudyn's default)
NEWTON_RTOL = 1e-5  # generalized-alpha's Newton tolerance [-] (see settings)
STATIC_LOAD_STEPS = 5  # the static solver's load steps: the sag is large (0.9 m at the payload)


@dataclass(frozen=True)
class Beam:
    """A uniform flexible link clamped at its root.

    Attributes:
        name: the URDF link.
        length: [m] root to tip (the child joint's x offset).
        mass_per_length: [kg/m].
        EI: bending stiffness [N m^2].
        tip_mass: [kg] the point masses on fixed joints at the tip (the motor).
        child_angle: [rad] the locked angle of the joint at the tip (relative to the tip tangent).
    """

    name: str
    length: float
    mass_per_length: float
    EI: float
    tip_mass: float
    child_angle: float


@dataclass(frozen=True)
class RigidPart:
    """The rigid micro arm as one body, in the frame of the joint that carries it (x along its
    link, the joint's locked angle already applied).

    Attributes:
        mass: [kg] total.
        com: [m] centre of mass, shape (2,).
        inertia: [kg m^2] about the centre of mass, about z.
        payload: [m] the payload's position, shape (2,).
    """

    mass: float
    com: Array
    inertia: float
    payload: Array


@dataclass(frozen=True)
class Arm:
    """The locked arm: base angle [rad], the beams base to tip, the micro arm, gravity [m/s^2]."""

    base_angle: float
    beams: tuple[Beam, ...]
    micro: RigidPart
    gravity: Array


def rotation(angle: float) -> Array:
    """The planar rotation by ``angle`` [rad], shape (2, 2)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Joint:
    """A URDF joint in the plane: name, type, parent and child links, origin [m] (2,), yaw [rad]."""

    name: str
    kind: str
    parent: str
    child: str
    xy: Array
    yaw: float


@dataclass(frozen=True)
class Inertial:
    """A URDF link's inertia in the plane: mass [kg], COM [m] (2,) in the link's frame, Izz [kg m^2]."""

    mass: float
    com: Array
    izz: float


@dataclass(frozen=True)
class Urdf:
    """What the Exudyn model reads from the URDF: joints by name, inertias by link (links without
    one absent), the ``<flexible>`` links' EI [N m^2], gravity [m/s^2] (3,)."""

    joints: dict[str, Joint]
    inertials: dict[str, Inertial]
    EI: dict[str, float]
    gravity: Array


def _attr(element: ET.Element, name: str) -> str:
    value = element.get(name)
    if value is None:
        raise ValueError(f"<{element.tag}> without the attribute {name!r}")
    return value


def _child(element: ET.Element, path: str) -> ET.Element:
    found = element.find(path)
    if found is None:
        raise ValueError(f"<{element.tag} name={element.get('name')!r}> without <{path}>")
    return found


def _origin(element: ET.Element) -> tuple[Array, float]:
    """(x, y) [m] and yaw [rad] of an element's ``<origin>`` (zero without one)."""
    origin = element.find("origin")
    if origin is None:
        return np.zeros(2), 0.0
    xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    return np.array(xyz[:2]), float(origin.get("rpy", "0 0 0").split()[2])


def read_urdf(path: Path = URDF) -> Urdf:
    """The planar arm's joints, inertias, EI and gravity from ``path``."""
    root = ET.parse(path).getroot()
    joints = {}
    for j in root.findall("joint"):
        xy, yaw = _origin(j)
        name = _attr(j, "name")
        parent, child = _attr(_child(j, "parent"), "link"), _attr(_child(j, "child"), "link")
        joints[name] = Joint(name, _attr(j, "type"), parent, child, xy, yaw)
    inertials = {}
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is not None:
            mass = float(_attr(_child(inertial, "mass"), "value"))
            izz = float(_attr(_child(inertial, "inertia"), "izz"))
            inertials[_attr(link, "name")] = Inertial(mass, _origin(inertial)[0], izz)
    EI = {_attr(f, "link"): float(_attr(f, "EI")) for f in root.findall("flexible")}
    tag = root.find("gravity")
    gravity = np.array([float(v) for v in _attr(tag, "xyz").split()]) if tag is not None else np.zeros(3)
    return Urdf(joints, inertials, EI, gravity)


def subtree(urdf: Urdf, link: str, locked: dict[str, float]) -> list[tuple[str, float, Array, float, Array]]:
    """Every link at and below ``link``: (name, mass [kg], COM [m] (2,), Izz [kg m^2], origin [m]
    (2,)) in ``link``'s frame, the movable joints at their ``locked`` angles [rad]."""
    out = []
    stack: list[tuple[str, Array, float]] = [(link, np.zeros(2), 0.0)]
    while stack:
        name, origin, angle = stack.pop()
        inertial = urdf.inertials.get(name, Inertial(0.0, np.zeros(2), 0.0))
        out.append((name, inertial.mass, origin + rotation(angle) @ inertial.com, inertial.izz, origin))
        for j in urdf.joints.values():
            if j.parent == name:
                turn = j.yaw + (locked[j.name] if j.kind != "fixed" else 0.0)
                stack.append((j.child, origin + rotation(angle) @ j.xy, angle + turn))
    return out


def arm_from_urdf(path: Path = URDF, locked: dict[str, float] | None = None) -> Arm:
    """The locked arm's beams and rigid micro arm from the URDF's numbers.

    Args:
        path: the URDF (with the micromacro ``<flexible>`` and ``<gravity>`` tags).
        locked: joint -> locked angle [rad] (default :data:`LOCKED`).
    """
    locked = dict(LOCKED if locked is None else locked)
    urdf = read_urdf(path)
    beams = []
    for name in FLEXIBLE:
        tip = next(j for j in urdf.joints.values() if j.parent == name and j.kind != "fixed")
        length = float(tip.xy[0])
        tip_mass = sum(
            urdf.inertials[j.child].mass
            for j in urdf.joints.values()
            if j.parent == name and j.kind == "fixed" and np.allclose(j.xy, tip.xy) and j.child in urdf.inertials
        )
        mass = urdf.inertials[name].mass
        beams.append(Beam(name, length, mass / length, urdf.EI[name], tip_mass, locked[tip.name]))
    base = next(j for j in urdf.joints.values() if j.child == FLEXIBLE[0])
    micro = rigid_part(subtree(urdf, urdf.joints[MICRO_JOINT].child, locked))
    return Arm(locked[base.name], tuple(beams), micro, urdf.gravity)


def rigid_part(parts: list[tuple[str, float, Array, float, Array]]) -> RigidPart:
    """One rigid body of ``parts`` (name, mass [kg], COM [m], Izz about its COM [kg m^2], origin [m]):
    total mass, centre of mass and, by the parallel-axis theorem, the inertia about it."""
    mass = sum(p[1] for p in parts)
    com = sum((p[1] * p[2] for p in parts), np.zeros(2)) / mass
    inertia = sum(p[3] + p[1] * float(np.sum((p[2] - com) ** 2)) for p in parts)
    payload = next(p[4] for p in parts if p[0] == PAYLOAD)
    return RigidPart(float(mass), com, float(inertia), payload)


@dataclass
class ExudynArm:
    """A built Exudyn model of the arm (mutable: Exudyn's system container and its state).

    Attributes:
        container: the ``exu.SystemContainer``.
        mbs: its system.
        gravity_loads: the mass-proportional loads (switched off after the static solve).
        payload_sensor: the sensor of the payload's world position.
        elements: ANCF elements per beam.
        coordinates: ODE2 coordinates (second-order), and algebraic ones in ``constraints``.
        constraints: algebraic coordinates (Lagrange multipliers; the generic joints carry 6 each,
            3 of them inactive in the plane).
        static_cpu_s: [s] CPU time of the static solve (0 before it).
    """

    container: exu.SystemContainer
    mbs: exu.MainSystem
    gravity_loads: list[int]
    payload_sensor: int
    elements: int
    coordinates: int = 0
    constraints: int = 0
    static_cpu_s: float = 0.0


def _rz(angle: float) -> list[list[float]]:
    r = np.eye(3)
    r[:2, :2] = rotation(angle)
    return r.tolist()


def build(
    elements: int, arm: Arm | None = None, axial_factor: float = AXIAL_FACTOR, output_dt: float = OUTPUT_DT
) -> ExudynArm:
    """The Exudyn model of ``arm`` (default :func:`arm_from_urdf`) with ``elements`` ANCF cable
    elements per beam, gravity on, assembled (reference configuration: straight beams at the
    locked angles). ``axial_factor``: EA = axial_factor x EI / L^2 [N]; ``output_dt`` [s]: the
    payload sensor's sampling period."""
    import exudyn as exu
    from exudyn.itemInterface import (
        LoadMassProportional,
        MarkerBodyMass,
        MarkerBodyRigid,
        NodePoint2DSlope1,
        NodeRigidBody2D,
        ObjectANCFCable2D,
        ObjectGround,
        ObjectJointGeneric,
        ObjectMassPoint2D,
        ObjectRigidBody2D,
        SensorBody,
    )

    arm = arm_from_urdf() if arm is None else arm
    container = exu.SystemContainer()
    mbs = container.AddSystem()
    g = [float(v) for v in arm.gravity]
    loads: list[int] = []
    planar = [1, 1, 0, 0, 0, 1]  # x, y and the rotation about z: a clamp in the plane

    def weigh(body: int) -> None:
        loads.append(
            mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=body)), loadVector=g))
        )

    ground = mbs.AddObject(ObjectGround())
    parent = mbs.AddMarker(
        MarkerBodyRigid(bodyNumber=ground, localHT=exu.HT(rotation=_rz(arm.base_angle), translation=[0, 0, 0]))
    )
    angle, root = arm.base_angle, np.zeros(2)
    for beam in arm.beams:
        h = beam.length / elements
        d = np.array([math.cos(angle), math.sin(angle)])
        nodes = [
            mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[*(root + i * h * d), *d])) for i in range(elements + 1)
        ]
        cables = []
        for i in range(elements):
            cable = mbs.AddObject(
                ObjectANCFCable2D(
                    length=h,
                    massPerLength=beam.mass_per_length,
                    bendingStiffness=beam.EI,
                    axialStiffness=axial_factor * beam.EI / beam.length**2,
                    nodeNumbers=[nodes[i], nodes[i + 1]],
                )
            )
            weigh(cable)
            cables.append(cable)
        root_marker = mbs.AddMarker(MarkerBodyRigid(bodyNumber=cables[0], localPosition=[0.0, 0.0, 0.0]))
        mbs.AddObject(ObjectJointGeneric(markerNumbers=[parent, root_marker], constrainedAxes=planar))
        if beam.tip_mass > 0:
            weigh(mbs.AddObject(ObjectMassPoint2D(mass=beam.tip_mass, nodeNumber=nodes[-1])))
        parent = mbs.AddMarker(
            MarkerBodyRigid(
                bodyNumber=cables[-1], localHT=exu.HT(rotation=_rz(beam.child_angle), translation=[h, 0, 0])
            )
        )
        root = root + beam.length * d
        angle += beam.child_angle
    micro = arm.micro
    com = root + rotation(angle) @ micro.com
    body_node = mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[*com, angle]))
    body = mbs.AddObject(ObjectRigidBody2D(mass=micro.mass, inertia=micro.inertia, nodeNumber=body_node))
    weigh(body)
    joint_marker = mbs.AddMarker(MarkerBodyRigid(bodyNumber=body, localPosition=[*(-micro.com), 0.0]))
    mbs.AddObject(ObjectJointGeneric(markerNumbers=[parent, joint_marker], constrainedAxes=planar))
    sensor = mbs.AddSensor(
        SensorBody(
            bodyNumber=body,
            localPosition=[*(micro.payload - micro.com), 0.0],
            outputVariableType=exu.OutputVariableType.Position,
            storeInternal=True,
            writeToFile=False,
        )
    )
    mbs.Assemble()
    model = ExudynArm(container, mbs, loads, sensor, elements)
    model.coordinates = len(mbs.systemData.GetODE2Coordinates())
    model.constraints = len(mbs.systemData.GetAECoordinates())
    return model


def settings(
    step: float, t_final: float = T_FINAL, output_dt: float = OUTPUT_DT, spectral_radius: float = SPECTRAL_RADIUS
) -> exu.SimulationSettings:
    """Exudyn's simulation settings for a run of ``t_final`` [s] at fixed ``step`` [s]: no files,
    no console output, Eigen's sparse LU, modified Newton, the sensor sampled every ``output_dt``
    [s], generalized-alpha's rho_inf ``spectral_radius`` [-]."""
    import exudyn as exu

    s = exu.SimulationSettings()
    s.solution.file.write = False
    s.solution.sensors.writePeriod = output_dt
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse  # 10-20 % faster than EXUdense here
    s.show.computationTime = False
    s.staticSolver.verboseMode = 0
    s.staticSolver.numberOfLoadSteps = STATIC_LOAD_STEPS
    s.staticSolver.newton.relativeTolerance = 1e-10  # [-] the sag to well below 1e-7 m
    s.timeIntegration.verboseMode = 0
    s.timeIntegration.endTime = t_final
    s.timeIntegration.numberOfSteps = round(t_final / step)
    s.timeIntegration.newton.useModifiedNewton = True  # 2.5x faster than full Newton, the same path
    # [-] on the residual relative to the step's first: 1e-8 (the default) costs 30 % more for a path
    # within 2e-8 m; 1e-4 moves the path at small steps (3.4e-6 instead of 1.0e-6 m at 2.5e-4 s)
    s.timeIntegration.newton.relativeTolerance = NEWTON_RTOL
    s.timeIntegration.generalizedAlpha.spectralRadius = spectral_radius
    return s


def static_equilibrium(model: ExudynArm) -> Array:
    """Solve the static sag under gravity, make it the initial state (at rest), switch gravity
    off; returns the payload's position [m] at the sag, shape (2,)."""
    import exudyn as exu

    mbs = model.mbs
    start = time.process_time()
    if not mbs.SolveStatic(settings(1e-3)):
        raise RuntimeError(f"Exudyn's static solve failed ({model.elements} elements per beam)")
    model.static_cpu_s = time.process_time() - start
    state = mbs.systemData.GetSystemState()
    mbs.systemData.SetSystemState(state, configuration=exu.ConfigurationType.Initial)
    for load in model.gravity_loads:
        mbs.SetLoadParameter(load, "loadVector", [0.0, 0.0, 0.0])
    return np.array(mbs.GetSensorValues(model.payload_sensor)[:2])


def solve(
    model: ExudynArm,
    step: float,
    *,
    t_final: float = T_FINAL,
    output_dt: float = OUTPUT_DT,
    solver: str = "GeneralizedAlpha",
    spectral_radius: float = SPECTRAL_RADIUS,
) -> tuple[Array, Array, float]:
    """The free vibration of a model after :func:`static_equilibrium`: ``t_final`` [s] at fixed
    ``step`` [s] with ``solver`` (an ``exu.DynamicSolverType`` name).

    Returns:
        t [s] (N,) on the grid of ``output_dt``; the payload's world position [m] (N, 2), cubic
        spline of the sensor's samples where the steps are longer than ``output_dt``; the CPU
        time [s] of ``SolveDynamic`` alone.
    """
    import exudyn as exu
    from scipy.interpolate import CubicSpline

    s = settings(step, t_final, output_dt, spectral_radius)
    mbs = model.mbs
    start = time.process_time()
    mbs.SolveDynamic(s, solverType=getattr(exu.DynamicSolverType, solver))
    cpu = time.process_time() - start
    data = np.asarray(mbs.GetSensorStoredData(model.payload_sensor))
    t = np.linspace(0.0, t_final, round(t_final / output_dt) + 1)
    ts, keep = np.unique(data[:, 0], return_index=True)
    xy = CubicSpline(ts, data[keep, 1:3])(t)
    return t, xy, cpu


def exudyn_free_response(
    elements: int,
    step: float,
    *,
    axial_factor: float = AXIAL_FACTOR,
    solver: str = "GeneralizedAlpha",
    spectral_radius: float = SPECTRAL_RADIUS,
    t_final: float = T_FINAL,
    output_dt: float = OUTPUT_DT,
) -> tuple[Array, Array]:
    """The payload's free response on Exudyn: ``elements`` ANCF elements per beam, fixed ``step``
    [s] (the other arguments: :func:`build`, :func:`solve`).

    Returns:
        t [s] (N,), every ``output_dt`` over ``t_final``; the payload's world (x, y) [m] (N, 2).
    """
    model = build(elements, axial_factor=axial_factor, output_dt=output_dt)
    static_equilibrium(model)
    t, xy, _ = solve(model, step, t_final=t_final, output_dt=output_dt, solver=solver, spectral_radius=spectral_radius)
    return t, xy


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("elements", type=int)
    p.add_argument("step", type=float, help="[s]")
    p.add_argument("--solver", default="GeneralizedAlpha")
    p.add_argument("--spectral-radius", type=float, default=SPECTRAL_RADIUS)
    p.add_argument("--axial-factor", type=float, default=AXIAL_FACTOR)
    p.add_argument("--save", help="write t, x, y to this .npy")
    a = p.parse_args()
    m = build(a.elements, axial_factor=a.axial_factor)
    sag = static_equilibrium(m)
    t, xy, cpu = solve(m, a.step, solver=a.solver, spectral_radius=a.spectral_radius)
    print(f"{a.elements} elements, step {a.step:g} s: sag {sag} m, end {xy[-1]} m")
    print(f"CPU {cpu:.3f} s (static solve {m.static_cpu_s:.3f} s)")
    if a.save:
        np.save(a.save, np.column_stack([t, xy]))
