"""The scenario format as types: one frozen dataclass per TOML section, parsed and checked once.

:func:`parse` turns a scenario file's TOML content into a :class:`ScenarioSpec` (or raises one
:class:`~micromacro.exceptions.ScenarioError` naming the file, the key and what is valid); the
builders (:mod:`.build`) and the run procedure (:mod:`.procedure`) read the spec, never the dict.
Every field is ``None`` when the file does not give the key (TOML has no null), so "given" and
"default" stay apart where the builders need them (an arc without ``radius`` is derived from the
robot). Each field's metadata holds its check and its JSON Schema (:mod:`.values`): the keys'
order, the checks (:data:`CHECKS`) and the published schema (:mod:`.schema`) all come from here.

Hand-written checks, not a validation library: the ~170 bad-input cases of the hardening audit
pin each message word for word ("[plant] masses['link3'] must be a finite number > 0 [kg], got
-1 (int)"), and those words already live in :mod:`micromacro.validate` and
:func:`micromacro.control.config.check_setting`, shared with the Python API. pydantic, msgspec
or cattrs would each bring their own error texts (and pydantic a runtime dependency) that we
would have to translate back one by one, while the cross-key rules (compensation-specific keys,
the other controller kinds, the budgets) stay hand-written anyway; plain frozen dataclasses with
a check per field give the types and the schema at no such cost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path as FilePath
from typing import Any, ClassVar, TypedDict, TypeVar

from ...control.config import SENSOR_KEYS
from ...exceptions import ParameterError, ScenarioError
from ...model.base import BASES
from ...model.expand import MAX_SEGMENT_JOINTS
from ...model.measurement import KINDS as MEASUREMENT_KINDS
from ...model.modes import SHAPES
from ...results.status import Status
from ...simulation.integrate import MAX_HOLDS, METHODS, check_holds
from ..compensation import DEFAULT_MAX_SETTLE, DEFAULT_SETTLE
from ..open_scenarios import DEFAULT_OUTPUT_DT, KINDS, OPEN_KEYS, START_STATES, check_open
from . import values as vt
from .values import REFERENCE_GRID, Value

COMPENSATIONS = ("none", "delta_st", "delta_st+delta_ss", "integral", "adaptive")
EXPECTATIONS = (Status.OK, Status.INFEASIBLE)  # what a scenario file may expect (``expect = ...``)
# [nominal] / [plant] structure: the robot file's own links, or the converged structure
# (FlexibleRobot.converged: clamped-mass modes, the default segments' 0.5 % accuracy); modes /
# shape / segments override either
STRUCTURES = ("nominal", "converged")
JOINT_LIMIT_ACTIONS = ("none", "warn", "stop")  # [limits] positions / velocities
# the work budgets a scenario is checked against before any work ([budget] overrides each; docs/cli.md)
MAX_REFERENCE_GRID = 10_000  # [intervals] of the rigid reference's grid: one solve per point (~1 ms, paper arm)
MAX_OUTPUT_SAMPLES = 1_000_000  # [samples] of one run's output (~300 B each on the paper arm: ~300 MB)
BUDGETS = {  # [budget] key -> its default (holds [control samples], grid [intervals], samples, segment joints)
    "max_holds": MAX_HOLDS,
    "max_reference_grid": MAX_REFERENCE_GRID,
    "max_output_samples": MAX_OUTPUT_SAMPLES,
    "max_segment_joints": MAX_SEGMENT_JOINTS,
}
# the [controller] keys each new compensation reads: refused with the others
INTEGRAL_KEYS = ("integral_time_constant", "ki")
ADAPTIVE_KEYS = ("adaptive_parameters", "adaptive_gain", "adaptive_filter", "adaptive_min_mass")
DEFAULT_W_OVER_PI = 0.2  # [1/s] w = 0.2 pi rad/s: the paper's motion, 5 s


def key(value: Value) -> Any:
    """A section's field: ``None`` when the file does not give the key; the check and the schema
    of :mod:`.values` in its metadata."""
    check, schema = value
    return field(default=None, metadata={"check": check, "schema": schema})


S = TypeVar("S", bound="Section")


@dataclass(frozen=True)
class Section:
    """A TOML section: its keys are the fields (in the order messages list them)."""

    NAME: ClassVar[str] = ""  # the TOML section ("" is the top level)

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def parse(cls: type[S], table: Mapping[str, object], source: object) -> S:
        """The section of ``table`` (its keys known), every value checked by its field's check.

        Raises:
            ScenarioError: ``"<file>: [section] key must be ..."`` (key ``section.key``).
        """
        out: dict[str, object] = {}
        for f in fields(cls):
            if f.name not in table:
                continue
            where = f.name if not cls.NAME else f"[{cls.NAME}] {f.name}"
            try:
                out[f.name] = f.metadata["check"](table[f.name], where)
            except ParameterError as e:
                raise ScenarioError(
                    f"{source}: {e}", scenario=str(source), key=f"{cls.NAME}.{f.name}" if cls.NAME else f.name
                ) from None
        return cls(**out)

    def given(self) -> dict[str, object]:
        """The keys the file gives, with their (normalised) values."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class TopLevel(Section):
    NAME: ClassVar[str] = ""
    name: str | None = key(vt.raw({"type": "string"}, "the case's name (its results' file name; default the file's)"))
    description: str | None = key(vt.text("one line on the case"))
    robot: str | None = key(vt.text("the URDF, relative to the scenario (or example-robot-data:NAME)"))
    compensation: str | None = key(vt.choice(COMPENSATIONS, "the compensation procedure (default none)"))
    expect: str | None = key(vt.choice(EXPECTATIONS, "how the case should end (default ok)"))


_BASE = vt.choice(BASES, "the robot's base (model/base.py, docs/space.md)")
_BASE_MASS = vt.number(lo=0.0, lo_open=True, unit="[kg]", doc="[kg] a floating base's mass")
_FALLING = vt.boolean("accept gravity with a floating base whose position is not actuated")


@dataclass(frozen=True)
class Nominal(Section):
    """``[nominal]``: the controller's model."""

    NAME: ClassVar[str] = "nominal"
    gravity: bool | None = key(vt.boolean("the model includes gravity (default true)"))
    structure: str | None = key(vt.choice(STRUCTURES, "the model's links: the file's own or converged"))
    modes: int | None = key(vt.integer(lo=1, doc="modes of every flexible link"))
    shape: str | None = key(vt.choice(SHAPES, "the assumed modes' shape"))
    segments: int | None = key(vt.integer(lo=1, doc="rigid segments of every flexible link"))
    armature: Mapping[str, float] | None = key(
        vt.float_map(lo=0.0, unit="[kg m^2]", doc="[kg m^2] joint = rotor inertia")
    )
    locked_joints: Mapping[str, float] | None = key(vt.float_map(unit="[rad or m]", doc="joint = value [rad or m]"))
    lock_grippers: bool | None = key(vt.boolean("lock the gripper joints (default true)"))
    end_effector: str | Mapping[str, object] | None = key(vt.END_EFFECTOR)
    base: str | None = key(_BASE)
    base_mass: float | None = key(_BASE_MASS)
    base_inertia: float | tuple[float, ...] | None = key(vt.BASE_INERTIA)
    base_actuators: str | tuple[str, ...] | None = key(vt.BASE_ACTUATORS)
    falling: bool | None = key(_FALLING)


@dataclass(frozen=True)
class Plant(Section):
    """``[plant]``: the actual robot, as changes of the nominal model."""

    NAME: ClassVar[str] = "plant"
    base: str | None = key(_BASE)
    base_mass: float | None = key(_BASE_MASS)
    base_inertia: float | tuple[float, ...] | None = key(vt.BASE_INERTIA)
    base_actuators: str | tuple[str, ...] | None = key(vt.BASE_ACTUATORS)
    falling: bool | None = key(_FALLING)
    gravity: bool | None = key(vt.boolean("the plant includes gravity"))
    payload_mass: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[kg]", doc="[kg] of payload_link"))
    payload_link: str | None = key(vt.text("the link payload_mass sets (default payload)"))
    masses: Mapping[str, float] | None = key(vt.float_map(lo=0.0, lo_open=True, unit="[kg]", doc="link = mass [kg]"))
    lengths: Mapping[str, float] | None = key(vt.float_map(lo=0.0, lo_open=True, unit="[m]", doc="link = length [m]"))
    EI: Mapping[str, float] | None = key(vt.float_map(lo=0.0, lo_open=True, unit="[N m^2]", doc="link = EI [N m^2]"))
    damping: float | None = key(vt.number(lo=0.0, unit="[-]", doc="every flexible link's modal damping ratio"))
    armature: Mapping[str, float] | None = key(
        vt.float_map(lo=0.0, unit="[kg m^2]", doc="[kg m^2] joint = rotor inertia")
    )
    structure: str | None = key(vt.choice(STRUCTURES, "the plant's links: the nominal model's or converged"))
    modes: int | Mapping[str, int] | None = key(vt.per_link(vt.integer(lo=1)))
    shape: str | Mapping[str, str] | None = key(vt.per_link(vt.choice(SHAPES)))
    segments: int | Mapping[str, int] | None = key(vt.per_link(vt.integer(lo=1)))
    elastic_measurement: str | None = key(vt.choice(MEASUREMENT_KINDS, "how the controller measures the plant"))
    strain_stations: Mapping[str, tuple[float, ...]] | None = key(vt.STRAIN_STATIONS)


_XYZ = vt.floats(length=3, unit="[m]")


@dataclass(frozen=True)
class PathSection(Section):
    """``[path]``: the desired path, eq. (20)."""

    NAME: ClassVar[str] = "path"
    type: str | None = key(vt.choice(("arc", "line"), "the path (default arc)"))
    w_over_pi: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[1/s]", doc="w = pi w_over_pi [rad/s]"))
    radius: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[m]", doc="[m] an arc's radius"))
    theta_f_deg: float | None = key(vt.number(unit="[deg]", doc="[deg] an arc's sweep (default 45)"))
    phi0_deg: float | None = key(vt.number(unit="[deg]", doc="[deg] an arc's start angle"))
    centre: tuple[float, ...] | None = key(_XYZ)
    start: tuple[float, ...] | None = key(_XYZ)
    end: tuple[float, ...] | None = key(_XYZ)
    relative: bool | None = key(vt.boolean("start, end, centre are offsets from the start point"))


_MAP: vt.Schema = {"type": "object"}


@dataclass(frozen=True)
class Controller(Section):
    """``[controller]``: the paper's controller's settings, or another kind's (open_scenarios)."""

    NAME: ClassVar[str] = "controller"
    kp: float | None = key(vt.setting("kp"))
    kv: float | None = key(vt.setting("kv"))
    macro_kp: float | None = key(vt.setting("macro_kp"))
    macro_kd: float | None = key(vt.setting("macro_kd"))
    constraint_joints: tuple[str, ...] | None = key(vt.setting("constraint_joints"))
    micro_angles_deg: tuple[float, ...] | None = key(vt.floats(unit="[deg]", doc="[deg] the micro posture"))
    initial_deg: Mapping[str, float] | None = key(vt.float_map(unit="[deg]", doc="joint = start angle [deg]"))
    axes: tuple[int, ...] | None = key(vt.setting("axes"))
    measurement: str | None = key(vt.setting("measurement"))
    sag_correction: bool | None = key(vt.setting("sag_correction"))
    singularity_ratio: float | None = key(vt.setting("singularity_ratio"))
    reference_grid: int | None = key(vt.setting("reference_grid"))
    rate_hz: float | None = key(vt.setting("rate_hz"))
    delay_s: float | None = key(vt.setting("delay_s"))
    integral_time_constant: float | None = key(
        vt.number(lo=0.0, lo_open=True, unit="[s]", doc="[s] the triple pole of (14i)")
    )
    ki: float | None = key(vt.setting("ki"))
    adaptive_parameters: tuple[str, ...] | None = key(vt.setting("adaptive_parameters"))
    adaptive_gain: float | None = key(vt.setting("adaptive_gain"))
    adaptive_filter: float | None = key(vt.setting("adaptive_filter"))
    adaptive_min_mass: float | None = key(vt.setting("adaptive_min_mass"))
    kind: str | None = key(vt.choice(KINDS, "the controller (default constraint: the paper's)"))
    # the other kinds' keys (checked when their controller is built: open_scenarios)
    joint_kp: object = key(vt.raw({"anyOf": [{"type": "number"}, _MAP]}, '[N m/rad] kind = "pd"'))
    joint_kd: object = key(vt.raw({"anyOf": [{"type": "number"}, _MAP]}, '[N m s/rad] kind = "pd"'))
    setpoint_deg: object = key(vt.raw(_MAP, '[deg] kind = "pd"'))
    times: object = key(vt.raw({"type": "array", "items": {"type": "number"}}, '[s] kind = "open-loop"'))
    torques: object = key(vt.raw(_MAP, '[N m] joint = [...], kind = "open-loop"'))
    motion: object = key(vt.raw(_MAP, 'joint = {...}, kind = "prescribed"'))


class IntegratorOptions(TypedDict, total=False):
    """The simulator's integrator options a scenario gives (:func:`micromacro.simulate`)."""

    method: str
    rtol: float
    atol: float | tuple[float, float]


@dataclass(frozen=True)
class Integrator(Section):
    NAME: ClassVar[str] = "integrator"
    method: str | None = key(vt.choice(METHODS, "the integrator"))
    rtol: float | None = key(vt.number(lo=0.0, lo_open=True))
    atol: float | tuple[float, float] | None = key(vt.ATOL)

    def options(self) -> IntegratorOptions:
        """The keys given, as the simulator's keyword arguments."""
        out = IntegratorOptions()
        if self.method is not None:
            out["method"] = self.method
        if self.rtol is not None:
            out["rtol"] = self.rtol
        if self.atol is not None:
            out["atol"] = self.atol
        return out


@dataclass(frozen=True)
class Rest(Section):
    NAME: ClassVar[str] = "rest"
    settle: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[s]", doc="[s] after the motion"))
    velocity: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[rad/s, m/s]", doc="at rest: rates below"))
    max_settle: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[s]", doc="[s] the longest settling"))


@dataclass(frozen=True)
class Limits(Section):
    NAME: ClassVar[str] = "limits"
    torque: str | Mapping[str, float] | None = key(vt.TORQUE)
    torque_scale: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[-]", doc="multiplies the limits"))
    positions: str | None = key(vt.choice(JOINT_LIMIT_ACTIONS, "the joints' URDF position limits"))
    velocities: str | None = key(vt.choice(JOINT_LIMIT_ACTIONS, "the joints' URDF velocity limits"))


@dataclass(frozen=True)
class Sensors(Section):
    """``[sensors]``: the measurement model of a sampled-data controller (SensorConfig)."""

    NAME: ClassVar[str] = "sensors"
    encoder_noise: float | None = key(vt.sensor("encoder_noise"))
    rate_noise: float | None = key(vt.sensor("rate_noise"))
    elastic_noise: float | None = key(vt.sensor("elastic_noise"))
    elastic_rate_noise: float | None = key(vt.sensor("elastic_rate_noise"))
    endpoint_noise: float | None = key(vt.sensor("endpoint_noise"))
    endpoint_rate_noise: float | None = key(vt.sensor("endpoint_rate_noise"))
    seed: int | None = key(vt.sensor("seed"))
    encoder_counts: int | None = key(vt.sensor("encoder_counts"))
    endpoint_rate_hz: float | None = key(vt.sensor("endpoint_rate_hz"))
    endpoint_latency_s: float | None = key(vt.sensor("endpoint_latency_s"))


@dataclass(frozen=True)
class Start(Section):
    """``[start]`` (the other kinds; checked when the start state is built: open_scenarios)."""

    NAME: ClassVar[str] = "start"
    state: object = key(vt.raw({"enum": list(START_STATES)}))
    gravity: object = key(vt.raw({"type": "boolean"}))
    initial_deg: object = key(vt.raw({"type": "object", "additionalProperties": {"type": "number"}}))


@dataclass(frozen=True)
class Run(Section):
    NAME: ClassVar[str] = "run"
    t_final: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[s]", doc="[s] the end of the run"))
    output_dt: float | None = key(vt.number(lo=0.0, lo_open=True, unit="[s]", doc="[s] the output step"))


@dataclass(frozen=True)
class Output(Section):
    NAME: ClassVar[str] = "output"
    frames: tuple[str, ...] | None = key(vt.FRAMES)


@dataclass(frozen=True)
class Budget(Section):
    NAME: ClassVar[str] = "budget"
    max_holds: int | None = key(vt.integer(lo=1, doc="[control samples]"))
    max_reference_grid: int | None = key(vt.integer(lo=1, doc="[intervals]"))
    max_output_samples: int | None = key(vt.integer(lo=1, doc="[samples]"))
    max_segment_joints: int | None = key(vt.integer(lo=1, doc="[segment joints]"))


SECTIONS: tuple[type[Section], ...] = (
    TopLevel, Nominal, Plant, PathSection, Controller, Integrator, Rest, Limits, Sensors, Start, Run, Output, Budget,
)  # fmt: skip
# every key a scenario file may have, by section ("" is the top level)
KEYS: dict[str, tuple[str, ...]] = {s.NAME: s.keys() for s in SECTIONS}
# the check of every value a scenario file may hold (section, key) -> check (each returns the
# value normalised or raises ParameterError naming "[section] key")
CHECKS: dict[tuple[str, str], vt.Check] = {
    (s.NAME, f.name): f.metadata["check"] for s in SECTIONS for f in fields(s) if (s.NAME, f.name) != ("", "name")
}
assert KEYS["controller"][-len(OPEN_KEYS) :] == OPEN_KEYS and KEYS["sensors"] == SENSOR_KEYS


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario file, parsed and checked: one section object per TOML section."""

    source: FilePath
    top: TopLevel
    nominal: Nominal
    plant: Plant
    path: PathSection
    controller: Controller
    integrator: Integrator
    rest: Rest
    limits: Limits
    sensors: Sensors
    start: Start
    run: Run
    output: Output
    budget: Budget

    def section(self, name: str) -> Section:
        """The section ``name`` ("" the top level)."""
        out = self.top if name == "" else getattr(self, name)
        if not isinstance(out, Section):
            raise KeyError(name)
        return out

    def value(self, section: str, key: str, default: object = None) -> object:
        """``[section] key`` as checked, ``default`` when the file does not give it."""
        v = getattr(self.section(section), key)
        return default if v is None else v

    @property
    def kind(self) -> str:
        """``[controller] kind`` (default "constraint": the paper's controller)."""
        return self.controller.kind or "constraint"

    @property
    def compensation(self) -> str:
        return self.top.compensation or "none"

    @property
    def expect(self) -> str:
        return self.top.expect or Status.OK

    def budget_of(self, name: str) -> int:
        """The work budget ``name`` of :data:`BUDGETS`: ``[budget] name``, else its default."""
        v = getattr(self.budget, name)
        return int(BUDGETS[name] if v is None else v)

    @property
    def w(self) -> float:
        """w [rad/s] of the path: pi times ``[path] w_over_pi`` (default 0.2)."""
        return math.pi * (DEFAULT_W_OVER_PI if self.path.w_over_pi is None else self.path.w_over_pi)

    def motion_time(self) -> float:
        """The path's motion time [s]: pi / w (as :attr:`ArcPath.motion_time`)."""
        return math.pi / self.w

    def run_duration(self) -> float:
        """How long one run simulates [s]: the motion and ``[rest] settle`` (the paper's
        controller's first run to rest), or ``[run] t_final`` (another kind)."""
        if self.kind != "constraint":
            return float(self.run.t_final or 0.0)
        return self.motion_time() + (DEFAULT_SETTLE if self.rest.settle is None else self.rest.settle)

    def output_dt(self) -> float:
        """The output step [s]: ``[run] output_dt`` (other kinds), else :data:`DEFAULT_OUTPUT_DT`."""
        return DEFAULT_OUTPUT_DT if self.run.output_dt is None else self.run.output_dt

    def output_samples(self) -> int:
        """The output samples of one run (:meth:`run_duration` over :meth:`output_dt`, plus one)."""
        return round(self.run_duration() / self.output_dt()) + 1

    def error(self, message: str, key: str) -> ScenarioError:
        """``message`` as this file's error about ``key``."""
        return ScenarioError(f"{self.source}: {message}", scenario=str(self.source), key=key)


def table(data: Mapping[str, object], name: str) -> dict[str, object]:
    """The section ``name`` of a file's content as a dict (empty when absent)."""
    value = data.get(name)
    return {str(k): v for k, v in value.items()} if isinstance(value, Mapping) else {}


def _check_layout(data: Mapping[str, object], source: FilePath) -> None:
    """The file's keys and sections, the kind's keys and the keys each compensation reads."""
    src = str(source)
    for name, value in data.items():
        if name not in KEYS or name == "":
            if name not in KEYS[""]:
                valid = ", ".join([*KEYS[""], *(f"[{s}]" for s in KEYS if s)])
                raise ScenarioError(f"{source}: unknown key {name!r}; valid: {valid}", scenario=src, key=name)
        elif not isinstance(value, dict):
            raise ScenarioError(f"{source}: {name!r} must be a [{name}] section", scenario=src, key=name)
        else:
            unknown = [k for k in value if k not in KEYS[name]]
            if unknown:
                raise ScenarioError(
                    f"{source}: unknown key(s) {', '.join(map(repr, unknown))} in [{name}]; "
                    f"valid: {', '.join(KEYS[name])}",
                    scenario=src,
                    key=f"{name}.{unknown[0]}",
                )
    ctrl = table(data, "controller")
    if Controller.parse({k: v for k, v in ctrl.items() if k == "kind"}, source).kind not in (None, "constraint"):
        check_open(data, source)  # another controller: its own checks
    elif any(k in ctrl for k in OPEN_KEYS) or any(k in data for k in ("start", "run")):
        open_key = next((k for k in OPEN_KEYS if k in ctrl), None)
        where = f"[controller] {open_key}" if open_key else ("[start]" if "start" in data else "[run]")
        raise ScenarioError(
            f'{source}: {where} is for the other controller kinds ("none", "pd", "open-loop", '
            '"prescribed"); set [controller] kind, or drop it for the paper\'s controller',
            scenario=src,
            key=f"controller.{open_key}" if open_key else ("start" if "start" in data else "run"),
        )
    comp = data.get("compensation", "none")
    if comp not in COMPENSATIONS:
        raise ScenarioError(
            f"{source}: compensation must be one of {', '.join(COMPENSATIONS)}", scenario=src, key="compensation"
        )
    for keys, kind in ((INTEGRAL_KEYS, "integral"), (ADAPTIVE_KEYS, "adaptive")):
        given = [k for k in keys if k in ctrl]
        if given and comp != kind:
            raise ScenarioError(
                f'{source}: [controller] {given[0]} needs compensation = "{kind}", got {comp!r}',
                scenario=src,
                key=f"controller.{given[0]}",
            )
    if "integral_time_constant" in ctrl and any(k in ctrl for k in ("kp", "kv", "ki")):
        raise ScenarioError(
            f"{source}: [controller] integral_time_constant sets kp, kv and ki (a triple pole); "
            "give either it or the gains",
            scenario=src,
            key="controller.integral_time_constant",
        )
    if data.get("expect", Status.OK) not in EXPECTATIONS:
        raise ScenarioError(f"{source}: expect must be one of {', '.join(EXPECTATIONS)}", scenario=src, key="expect")
    if "robot" not in data:
        raise ScenarioError(
            f"{source}: no 'robot' (the URDF file, relative to the scenario)", scenario=src, key="robot"
        )


def parse(data: Mapping[str, object], source: FilePath, *, sampled: bool = True) -> ScenarioSpec:
    """The spec of a scenario file's TOML content ``data`` (``source``: the file, for the messages).

    Args:
        sampled: refuse ``[sensors]`` without ``[controller] rate_hz`` (a sweep checks each
            range alone without it, then all of them together).

    Raises:
        ScenarioError: one line naming the file, the key (``key``: ``section.key``) and what is
            valid: an unknown key or section, a value of the wrong type or range, keys that do
            not go together.
    """
    _check_layout(data, source)
    spec = ScenarioSpec(
        source=source,
        top=TopLevel.parse(data, source),
        nominal=Nominal.parse(table(data, "nominal"), source),
        plant=Plant.parse(table(data, "plant"), source),
        path=PathSection.parse(table(data, "path"), source),
        controller=Controller.parse(table(data, "controller"), source),
        integrator=Integrator.parse(table(data, "integrator"), source),
        rest=Rest.parse(table(data, "rest"), source),
        limits=Limits.parse(table(data, "limits"), source),
        sensors=Sensors.parse(table(data, "sensors"), source),
        start=Start.parse(table(data, "start"), source),
        run=Run.parse(table(data, "run"), source),
        output=Output.parse(table(data, "output"), source),
        budget=Budget.parse(table(data, "budget"), source),
    )
    if sampled and spec.sensors.given() and spec.controller.rate_hz is None:
        raise spec.error(
            "[sensors] needs [controller] rate_hz: the measurement model (noise, quantisation, "
            "the endpoint sensor's rate and latency) acts at the samples of a sampled-data controller",
            "sensors",
        )
    settle = DEFAULT_SETTLE if spec.rest.settle is None else spec.rest.settle
    if (DEFAULT_MAX_SETTLE if spec.rest.max_settle is None else spec.rest.max_settle) < settle:
        raw = table(data, "rest")
        raise spec.error(
            f"[rest] max_settle = {raw.get('max_settle', DEFAULT_MAX_SETTLE)!r} is shorter than "
            f"[rest] settle = {settle!r}; it must be >= settle [s]",
            "rest.max_settle",
        )
    return spec


def _in_budget(message: str, key: str) -> str:
    """A budget's message as a scenario gives it: "raise KEY" -> "raise [budget] KEY"."""
    return message.replace(f"raise {key}", f"raise [budget] {key}")


def check_budgets(spec: ScenarioSpec) -> None:
    """The run's work against the budgets (:data:`BUDGETS`, ``[budget]``) before any work: the
    sampled-data controller's control samples (hold intervals), the reference grid's points and
    the output samples (the segment joints are checked when the robots are built). Each refusal
    is one line naming the key, the estimated work and the budget."""
    duration = spec.run_duration()
    if spec.kind == "constraint":
        rate = spec.controller.rate_hz
        if rate is not None:
            try:
                check_holds(float(rate), duration, spec.budget_of("max_holds"))
            except ParameterError as e:
                text = str(e).replace("controller setting rate_hz", "[controller] rate_hz", 1)
                raise spec.error(_in_budget(text, "max_holds"), "controller.rate_hz") from None
        grid = REFERENCE_GRID if spec.controller.reference_grid is None else spec.controller.reference_grid
        if grid > spec.budget_of("max_reference_grid"):
            raise spec.error(
                f"[controller] reference_grid = {grid} intervals is {grid + 1} solves of the rigid reference "
                f"(about 1 ms each on the paper arm), more than the budget of {spec.budget_of('max_reference_grid')} "
                "intervals: use fewer, or raise [budget] max_reference_grid",
                "controller.reference_grid",
            )
    samples, budget = spec.output_samples(), spec.budget_of("max_output_samples")
    if samples > budget:
        if spec.kind == "constraint":
            what = (
                f"the motion ({spec.motion_time():.4g} s, [path] w_over_pi) and [rest] settle "
                f"({duration - spec.motion_time():.4g} s) at the output step {spec.output_dt():g} s"
            )
            where, fix = "path.w_over_pi", "shorten the motion or the settling"
        else:
            what = f"[run] t_final = {duration:g} s and output_dt = {spec.output_dt():g} s"
            where, fix = "run.t_final", f"shorten t_final or raise output_dt (>= {duration / (budget - 1):.3g} s)"
        raise spec.error(
            f"{what} give {samples:.3g} output samples, more than the budget of {budget:.3g}: {fix}, or raise "
            "[budget] max_output_samples",
            where,
        )
