"""Building a scenario's robots, path and controller: plain functions of its :class:`ScenarioSpec`.

Each function reads the spec (parsed and checked once, :mod:`.spec`) and raises one-line
:class:`~micromacro.exceptions.ScenarioError` naming the file and the key for what only the robot
can tell (a link or joint the robot does not have, a start pose outside the limits, a path out of
reach).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path as FilePath

import numpy as np

from ...control import law
from ...control.config import SensorConfig
from ...control.controller import ConstraintController, ControllerConfig, ErrorGains
from ...control.macro import MacroGains
from ...control.paths import ArcPath, LinePath, Path
from ...exceptions import ControlError, LinkNotFound, ParameterError
from ...model.robot import CONVERGED_STRUCTURE, FlexibleRobot, load_robot
from ...model.urdf import parse_urdf
from .spec import Nominal, Plant, ScenarioSpec, _in_budget, check_budgets, parse

DEFAULT_INTEGRAL_TIME_CONSTANT = 0.1  # [s] the triple pole of (14i) when a scenario gives no gains
DEFAULT_ADAPTIVE_GAIN = 20.0  # gamma of (A3) when a scenario gives none (docs/compensation.md)
DEFAULT_ADAPTIVE_PARAMETERS = ("payload_mass", "payload_com")
DEFAULT_PAYLOAD_LINK = "payload"
# the floating base (issue 27, model/base.py, docs/space.md): [nominal] and [plant] keys
BASE_KEYS = ("base", "base_mass", "base_inertia", "base_actuators", "falling")
# the [controller] settings passed to ControllerConfig as they are
_PLAIN_SETTINGS = (
    "constraint_joints", "axes", "measurement", "sag_correction", "singularity_ratio", "reference_grid", "rate_hz",
    "delay_s",
)  # fmt: skip


def checked(data: Mapping[str, object], source: FilePath, *, sampled: bool = True) -> ScenarioSpec:
    """:func:`~.spec.parse` and the checks of the whole: the paper's controller's settings
    together (``sampled``: with ``[sensors]``, :func:`check_controller`) and the work budgets."""
    spec = parse(data, source, sampled=sampled)
    if sampled:
        check_controller(spec)
    check_budgets(spec)
    return spec


def check_controller(spec: ScenarioSpec) -> None:
    """The paper's controller's settings together (ControllerConfig's own checks, no robot needed:
    the endpoint sensor's rate within rate_hz, sampled-data control of the augmented loop, ...)."""
    if spec.kind != "constraint":
        return
    try:
        controller_config(spec)
    except ControlError as e:
        setting = e.setting or "controller"
        raise spec.error(str(e), setting if setting.startswith("sensors") else f"controller.{setting}") from None


def robot_path(spec: ScenarioSpec) -> FilePath:
    """The robot file: ``robot`` relative to the scenario file (or ``example-robot-data:NAME``)."""
    r = str(spec.top.robot)
    if r.startswith("example-robot-data:"):
        return FilePath(r)
    return (spec.source.parent / r).resolve()


def payload_link(spec: ScenarioSpec) -> str:
    """The link ``payload_mass`` sets: ``[plant] payload_link`` (default ``payload``)."""
    return spec.plant.payload_link or DEFAULT_PAYLOAD_LINK


def base_args(section: Nominal | Plant) -> dict[str, object]:
    """The ``load_robot`` base arguments of ``[nominal]`` or ``[plant]`` (only the keys it gives)."""
    return {k: getattr(section, k) for k in BASE_KEYS if getattr(section, k) is not None}


def _structure(section: Nominal | Plant) -> dict[str, object]:
    """modes / shape / segments of ``section``, on :data:`CONVERGED_STRUCTURE` with ``structure =
    "converged"`` (the keys given win); ``None`` for what the section leaves as it is."""
    given: dict[str, object] = {"modes": section.modes, "shape": section.shape, "segments": section.segments}
    if section.structure == "converged":
        return {**CONVERGED_STRUCTURE, **{k: v for k, v in given.items() if v is not None}}
    return given


def nominal_robot(spec: ScenarioSpec) -> FlexibleRobot:
    """The controller's model: ``robot`` with ``[nominal]`` (gravity, modes, shape, segments,
    armature, locked_joints [rad or m], lock_grippers, end_effector, the base); with ``structure =
    "converged"`` every flexible link on the converged structure as ``[plant]``'s (2 clamped-mass
    modes, the default segments: :meth:`FlexibleRobot.converged`), ``modes`` / ``shape`` /
    ``segments`` overriding it."""
    n = spec.nominal
    converged = n.structure == "converged"
    budget = spec.budget.max_segment_joints
    robot = load_robot(
        str(robot_path(spec)),
        gravity=True if n.gravity is None else n.gravity,
        modes=None if converged else n.modes,
        shape=None if converged else n.shape,
        segments=None if converged else n.segments,
        armature=None if n.armature is None else dict(n.armature),
        locked_joints=None if n.locked_joints is None else dict(n.locked_joints),
        lock_grippers=True if n.lock_grippers is None else n.lock_grippers,
        end_effector=n.end_effector,
        max_segment_joints=budget,
        base=n.base,
        base_mass=n.base_mass,
        base_inertia=n.base_inertia,
        base_actuators=n.base_actuators,
        falling=bool(n.falling),
    )
    if not converged:
        return robot
    s = _structure(n)
    return robot.with_structure(
        modes=_modes(s["modes"]), shape=_str_or_table(s["shape"]), segments=_segments(s["segments"])
    )


def _modes(value: object) -> int | dict[str, int] | None:
    if isinstance(value, Mapping):
        return {str(k): int(v) for k, v in value.items()}
    return value if isinstance(value, int) else None


def _segments(value: object) -> int | dict[str, int | None] | None:
    if isinstance(value, Mapping):
        return {str(k): int(v) if v is not None else None for k, v in value.items()}
    return value if isinstance(value, int) else None


def _str_or_table(value: object) -> str | dict[str, str] | None:
    if isinstance(value, Mapping):
        return {str(k): str(v) for k, v in value.items()}
    return None if value is None else str(value)


def _stations(value: Mapping[str, tuple[float, ...]] | None) -> dict[str, list[float]] | None:
    return None if value is None else {k: list(v) for k, v in value.items()}


def plant_robot(spec: ScenarioSpec, nominal: FlexibleRobot) -> FlexibleRobot:
    """The actual robot: the nominal model with ``[plant]``'s parameters and, with ``structure =
    "converged"`` or ``modes`` / ``shape`` / ``segments``, its own structure (the controller then
    measures its elastic coordinates: ``elastic_measurement``, :mod:`micromacro.model.measurement`)."""
    p, link = spec.plant, payload_link(spec)
    if p.payload_mass is not None and link not in nominal.link_names():
        raise spec.error(
            f"[plant] payload_mass sets the mass of the link {link!r}, which the robot does not have: set "
            f"[plant] payload_link (links: {', '.join(nominal.link_names())})",
            "plant.payload_link",
        )
    base = nominal
    plant_base = base_args(p)
    if p.base is not None and p.base != nominal.base.kind:
        raise spec.error(
            f"[plant] base = {p.base!r} differs from the controller's model's {nominal.base.kind!r} ([nominal] "
            "base): the controller measures the plant's coordinates, so both need the same base; change "
            "base_mass / base_inertia in [plant] for a model error",
            "plant.base",
        )
    if plant_base:
        base = nominal.with_base(
            base=p.base, base_mass=p.base_mass, base_inertia=p.base_inertia, base_actuators=p.base_actuators,
            falling=p.falling,
        )  # fmt: skip
    structure = _structure(p)
    if (
        any(v is not None for v in structure.values())
        or p.elastic_measurement is not None
        or p.strain_stations is not None
    ):
        try:
            base = nominal.with_structure(
                modes=_modes(structure["modes"]),
                shape=_str_or_table(structure["shape"]),
                segments=_segments(structure["segments"]),
                elastic_measurement=p.elastic_measurement,
                strain_stations=_stations(p.strain_stations),
            )
        except (ParameterError, LinkNotFound) as e:
            raise spec.error(f"[plant]: {_in_budget(str(e), 'max_segment_joints')}", "plant") from None
    return base.with_parameters(
        payload_mass=p.payload_mass,
        payload_link=link,
        masses=None if p.masses is None else dict(p.masses),
        lengths=None if p.lengths is None else dict(p.lengths),
        EI=None if p.EI is None else dict(p.EI),
        damping=None if p.damping is None else dict.fromkeys(nominal.flexible, float(p.damping)),
        gravity=p.gravity,
        armature=None if p.armature is None else dict(p.armature),
    )


def check_plant_names(spec: ScenarioSpec, nominal: FlexibleRobot) -> None:
    """The links and joints of ``[plant]`` masses, lengths, EI and armature: the nominal robot's."""
    valid = {
        "masses": ("a link", nominal.link_names()),
        "lengths": ("a link", nominal.link_names()),
        "EI": ("a flexible link", list(nominal.flexible)),
        "armature": ("an actuated joint", nominal.rigid_joints),
    }
    for k, (what, names) in valid.items():
        table: Mapping[str, float] = getattr(spec.plant, k) or {}
        for name in table:
            if name not in names:
                raise spec.error(
                    f"[plant] {k} names {name!r}, not {what} of the robot; valid: {', '.join(names) or 'none'}",
                    f"plant.{k}",
                )


def nominal_key(spec: ScenarioSpec, error: Exception) -> str:
    """The ``[nominal]`` key an error building the nominal robot is about ("robot" when none)."""
    name = getattr(error, "name", None)
    n = spec.nominal
    for k, table in (("locked_joints", n.locked_joints), ("armature", n.armature)):
        if name is not None and name in (table or {}):
            return f"nominal.{k}"
    ee = n.end_effector
    if name is not None and name in (ee, ee.get("link") if isinstance(ee, Mapping) else None):
        return "nominal.end_effector"
    if isinstance(error, ParameterError) and n.given():
        return "nominal"
    return "robot"


def urdf_efforts(robot: FlexibleRobot) -> dict[str, float]:
    """The ``<limit effort>`` [N m] of the robot's actuated joints (its actuators), from its URDF.

    Raises:
        ParameterError: one line naming the first actuated joint with no, a zero or a bad effort.
    """
    joints = {j.get("name"): j for j in parse_urdf(robot.source_xml).getroot().findall("joint")}
    out: dict[str, float] = {}
    for name in robot.actuator_names:
        joint = joints.get(name)
        limit = joint.find("limit") if joint is not None else None
        text = limit.get("effort") if limit is not None else None
        try:
            effort = float(text) if text is not None else 0.0
        except ValueError:
            effort = math.nan
        if not (effort > 0 and math.isfinite(effort)):
            raise ParameterError(
                f'[limits] torque = "urdf": actuated joint {name!r} has no positive finite <limit effort> in '
                f"the URDF (got {text!r}); give the limits as a table joint = limit [N m]",
                name="[limits] torque",
                value=text,
            )
        out[name] = effort
    return out


def torque_limits(spec: ScenarioSpec, nominal: FlexibleRobot) -> tuple[float, ...] | None:
    """The actuators' torque limits [N m] of ``[limits]`` in actuator order (inf: unlimited; a
    table's missing actuators are unlimited), times ``torque_scale``; ``None`` without limits
    (``torque = "none"``, the default).

    Raises:
        ScenarioError: one line naming ``[limits] torque``: a joint of the table that is no
            actuator, or (``"urdf"``) an actuated joint without a positive effort.
    """
    torque = spec.limits.torque or "none"
    scale = 1.0 if spec.limits.torque_scale is None else spec.limits.torque_scale
    if torque == "none":
        return None
    names = nominal.actuator_names
    if isinstance(torque, str):  # "urdf"
        try:
            table = urdf_efforts(nominal)
        except ParameterError as e:
            raise spec.error(str(e), "limits.torque") from None
    else:
        table = dict(torque)
        unknown = [j for j in table if j not in names]
        if unknown:
            raise spec.error(
                f"[limits] torque names {unknown[0]!r}, not an actuated joint; valid: {', '.join(names)}",
                "limits.torque",
            )
    return tuple(scale * table[j] if j in table else math.inf for j in names)


def controller_config(spec: ScenarioSpec, nominal: FlexibleRobot | None = None) -> ControllerConfig:
    """The controller's settings of ``[controller]``, with the torque limits of ``[limits]`` and
    the settings derived from the robot (:func:`derived`) when ``nominal`` is given."""
    c = spec.controller
    kp = 100.0 if c.kp is None else c.kp
    kv = 20.0 if c.kv is None else c.kv
    ki = None
    if spec.compensation == "integral":  # (14i): a triple pole at -1/tau unless the gains are given
        tau = c.integral_time_constant
        if tau is None and c.ki is None:
            tau = DEFAULT_INTEGRAL_TIME_CONSTANT
        if tau is not None:
            kp, kv, ki = law.triple_pole_gains(float(tau))
        else:
            ki = c.ki
    cfg = ControllerConfig(
        error_gains=ErrorGains(kp=kp, kv=kv),
        macro_gains=MacroGains(
            kp=25.0 if c.macro_kp is None else c.macro_kp, kd=10.0 if c.macro_kd is None else c.macro_kd
        ),
    )
    if c.micro_angles_deg is not None:
        cfg = cfg.replace(micro_angles=[math.radians(a) for a in c.micro_angles_deg])
    cfg = cfg.replace(**{k: getattr(c, k) for k in _PLAIN_SETTINGS if getattr(c, k) is not None})
    if ki is not None:
        cfg = cfg.replace(integral_gain=ki)
    if spec.compensation == "adaptive":
        cfg = cfg.replace(
            adaptive_parameters=c.adaptive_parameters or DEFAULT_ADAPTIVE_PARAMETERS,
            adaptive_gain=DEFAULT_ADAPTIVE_GAIN if c.adaptive_gain is None else c.adaptive_gain,
            adaptive_filter=c.adaptive_filter,
            adaptive_min_mass=0.1 if c.adaptive_min_mass is None else c.adaptive_min_mass,
        )
    sensors = spec.sensors.given()
    if sensors:
        try:
            cfg = cfg.replace(sensors=SensorConfig.from_value(sensors, "[sensors]"))
        except (ControlError, ParameterError) as e:
            raise spec.error(str(e), "sensors") from None
    if nominal is None:
        return cfg
    cfg = derived(spec, nominal, cfg)
    limits = torque_limits(spec, nominal)
    return cfg if limits is None else cfg.replace(torque_limits=limits)


def derived(spec: ScenarioSpec, nominal: FlexibleRobot, cfg: ControllerConfig) -> ControllerConfig:
    """``cfg`` with the settings the file does not give derived from the robot: the constraint
    joints (the last p actuated joints: the last links as the micro arm) and the micro arm's
    reference posture (``initial_deg`` of the micro joints, else the best reach margin of a scan,
    :func:`~micromacro.control.reference.scan_micro_angles`)."""
    from ...control.controller import macro_count_message
    from ...control.reference import scan_micro_angles

    c = spec.controller
    joints = nominal.arm_joints  # a floating base's coordinates are neither macro nor micro joints
    p = len(cfg.axes)
    if c.constraint_joints is None:
        if len(joints) < p:
            raise spec.error(
                f"the robot has {len(joints)} actuated joints ({', '.join(joints)}), fewer than the {p} "
                f"constraint joints for [controller] axes = {list(cfg.axes)}: unlock joints or use fewer axes",
                "controller.axes",
            )
        cfg = cfg.replace(constraint_joints=joints[-p:])
    constraint = list(cfg.constraint_joints)
    unknown = [j for j in constraint if j not in joints]
    if unknown:
        raise spec.error(
            f"[controller] constraint_joints names {unknown[0]!r}, not an actuated joint; "
            f"candidates: {', '.join(joints)}",
            "controller.constraint_joints",
        )
    if len(constraint) == p and len(joints) - p != p:
        raise spec.error(
            macro_count_message(joints, constraint, p).replace("locked_joints", "[nominal] locked_joints", 1),
            "nominal.locked_joints",
        )
    if c.micro_angles_deg is None:
        initial = dict(c.initial_deg or {})
        if all(j in initial for j in constraint):
            angles = [math.radians(initial[j]) for j in constraint]
        else:
            rigid = nominal.rigid_joints  # the indices among the rigid joints: a floating base's come first
            macro_start = nominal.default_pose()
            for name, deg in initial.items():
                if name in joints:
                    macro_start[rigid.index(name)] = math.radians(deg)
            micro = [rigid.index(j) for j in constraint]
            try:
                angles = scan_micro_angles(nominal, micro, macro_start, cfg.axes)[0].tolist()
            except ControlError as e:
                raise spec.error(
                    f"{str(e).replace('set end_effector', 'set [nominal] end_effector')} "
                    "(or [controller] micro_angles_deg)",
                    "nominal.end_effector",
                ) from None
        cfg = cfg.replace(micro_angles=angles)
    return cfg


def start_pose(spec: ScenarioSpec, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
    """The rigid joint angles [rad] the motion starts from: ``[controller] initial_deg`` for the
    joints it names, the micro joints at the reference posture, the other joints at
    :meth:`FlexibleRobot.default_pose` (within the limits), shape (n_rigid,).

    Raises:
        ScenarioError: a joint of ``initial_deg`` that is no actuated joint (the message lists
            them), or a start outside the joint limits (joint, value, limits).
    """
    config = config or controller_config(spec, nominal)
    joints = nominal.rigid_joints
    q = nominal.default_pose()[: nominal.n_rigid]
    for name, deg in (spec.controller.initial_deg or {}).items():
        if name not in joints:
            raise spec.error(
                f"[controller] initial_deg names {name!r}, not an actuated joint; valid: {', '.join(joints)}",
                "controller.initial_deg",
            )
        q[joints.index(name)] = math.radians(deg)
    for name, angle in zip(config.constraint_joints, config.micro_angles, strict=True):
        q[joints.index(name)] = angle
    bad = nominal.outside_limits(np.concatenate([q, np.zeros(nominal.n_elastic)]))
    if bad:
        raise spec.error(
            f"the start pose is outside the joint limits: {bad[0]} rad; set [controller] initial_deg "
            "(macro joints) or micro_angles_deg (micro joints) within them",
            "controller.initial_deg",
        )
    return q


def start_position(spec: ScenarioSpec, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
    """The end-effector's position [m] at :func:`start_pose` (at the nominal static sag when the
    reference is sag-corrected, as the reference's first point is), shape (3,)."""
    config = config or controller_config(spec, nominal)
    q = np.concatenate([start_pose(spec, nominal, config), np.zeros(nominal.n_elastic)])
    sag = config.sag_correction
    if (nominal.gravity_enabled and nominal.n_elastic > 0) if sag is None else sag:
        q = nominal.static_equilibrium(q)
    return nominal.end_effector_position(q)


def path(spec: ScenarioSpec, nominal: FlexibleRobot | None = None) -> Path:
    """The desired path of ``[path]`` (eq. 20). With ``relative = true`` its ``start``, ``end``
    (line) and ``centre`` (arc) are offsets [m] from the end-effector at the start pose; an arc
    without ``radius`` is derived from the robot: about the world z axis, through the end-effector
    at the start pose. Both need ``nominal``; an arc without ``radius`` and without ``nominal``
    keeps the paper's 2.25 m."""
    sec = spec.path
    kind = sec.type or "arc"
    relative = bool(sec.relative)
    derived_arc = kind == "arc" and sec.radius is None and nominal is not None
    origin = np.zeros(3)
    if relative or derived_arc:
        if nominal is None:
            raise spec.error("[path] relative = true needs the robot: call path(nominal)", "path.relative")
        origin = start_position(spec, nominal)
    if kind == "arc":
        centre = np.asarray(sec.centre or (0.0, 0.0, 0.0), dtype=float)
        if relative:
            centre = centre + origin
        radius = 2.25 if sec.radius is None else sec.radius
        phi0 = math.radians(sec.phi0_deg or 0.0)
        if derived_arc:
            if sec.centre is None:
                centre = np.array([0.0, 0.0, origin[2]])
            radius = float(np.hypot(*(origin - centre)[:2]))
            if radius < 1e-6:
                raise spec.error(
                    "cannot derive the arc: the end-effector starts on the vertical axis of its centre; "
                    "set [path] radius and centre",
                    "path.radius",
                )
            if sec.phi0_deg is None:
                phi0 = math.atan2(origin[1] - centre[1], origin[0] - centre[0])
        return ArcPath(
            radius=radius,
            theta_f=math.radians(45.0 if sec.theta_f_deg is None else sec.theta_f_deg),
            w=spec.w,
            phi0=phi0,
            centre=(float(centre[0]), float(centre[1]), float(centre[2])),
        )
    for k, given in (("start", sec.start), ("end", sec.end)):
        if given is None:
            raise spec.error(f"a line path needs [path] {k} (3 numbers [m])", f"path.{k}")
    start = np.asarray(sec.start, dtype=float) + origin
    end = np.asarray(sec.end, dtype=float) + origin
    return LinePath(
        start=(float(start[0]), float(start[1]), float(start[2])),
        end=(float(end[0]), float(end[1]), float(end[2])),
        w=spec.w,
    )


def controller(spec: ScenarioSpec, nominal: FlexibleRobot) -> ConstraintController:
    """The controller of ``[controller]`` and ``[path]`` on the nominal model; its reference's
    first solve starts from :func:`start_pose` when the file gives ``initial_deg``."""
    cfg = controller_config(spec, nominal)
    guess = None
    if spec.controller.initial_deg is not None:
        q = start_pose(spec, nominal, cfg)
        guess = np.array([a for j, a in zip(nominal.rigid_joints, q, strict=True) if j not in cfg.constraint_joints])
    return ConstraintController(nominal, path(spec, nominal), cfg, initial_guess=guess)
