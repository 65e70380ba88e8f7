"""The value types of the scenario format: each a check and the JSON Schema it publishes.

A :data:`Value` is a pair (check, schema): ``check(value, where)`` returns the value normalised
(floats as Python floats, lists as tuples, tables as read-only mappings) or raises
:class:`~micromacro.exceptions.ParameterError` whose message names ``where`` (``"[plant]
masses"``), the expected type and the valid values (the words of :mod:`micromacro.validate`);
``schema`` is the JSON Schema fragment of the same values (:mod:`.schema`). A schema can say less
than its check (finiteness, a joint that the robot must have); it never refuses a value the check
accepts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from ...control.config import MEASUREMENTS, SENSOR_NOISE, ControllerConfig, SensorConfig, check_setting
from ...exceptions import ControlError, ParameterError
from ...validate import as_bool, as_choice, as_float, as_float_map, as_floats, as_int, as_names, is_number, shown

Check = Callable[[object, str], object]
Schema = dict[str, object]
Value = tuple[Check, Schema]

TORQUE_SOURCES = ("none", "urdf")  # [limits] torque: no limits, the URDF's efforts, or a table [N m]
# the settings of [controller] that are ControllerConfig's own (checked there): scenario key -> setting
CONTROLLER_SETTINGS = {
    "kp": "error_gains.kp",
    "kv": "error_gains.kv",
    "macro_kp": "macro_gains.kp",
    "macro_kd": "macro_gains.kd",
    "constraint_joints": "constraint_joints",
    "axes": "axes",
    "measurement": "measurement",
    "sag_correction": "sag_correction",
    "singularity_ratio": "singularity_ratio",
    "reference_grid": "reference_grid",
    "rate_hz": "rate_hz",
    "delay_s": "delay_s",
    "ki": "integral_gain",
    "adaptive_parameters": "adaptive_parameters",
    "adaptive_gain": "adaptive_gain",
    "adaptive_filter": "adaptive_filter",
    "adaptive_min_mass": "adaptive_min_mass",
}
REFERENCE_GRID: int = ControllerConfig().reference_grid  # [intervals] the default


def frozen(value: object) -> object:
    """``value`` read-only all the way down: dicts as mappings that refuse writes, lists as tuples."""
    if isinstance(value, Mapping):
        return MappingProxyType({str(k): frozen(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(frozen(v) for v in value)
    return value


def _number_schema(lo: float | None, lo_open: bool, hi: float | None = None, hi_open: bool = False) -> Schema:
    out: Schema = {"type": "number"}
    if lo is not None:
        out["exclusiveMinimum" if lo_open else "minimum"] = lo
    if hi is not None:
        out["exclusiveMaximum" if hi_open else "maximum"] = hi
    return out


def _with(schema: Schema, doc: str) -> Schema:
    return {**schema, "description": doc} if doc else schema


def number(*, lo: float | None = None, lo_open: bool = False, unit: str = "", doc: str = "") -> Value:
    """A finite number (``>= lo``, ``> lo`` with ``lo_open``) [unit]."""

    def check(v: object, w: str) -> object:
        return as_float(v, w, lo=lo, lo_open=lo_open, unit=unit)

    return check, _with(_number_schema(lo, lo_open), doc)


def integer(*, lo: int | None = None, doc: str = "") -> Value:
    """An integer (``>= lo``)."""

    def check(v: object, w: str) -> object:
        return as_int(v, w, lo=lo)

    return check, _with({"type": "integer", **({"minimum": lo} if lo is not None else {})}, doc)


def choice(choices: tuple[str, ...], doc: str = "") -> Value:
    """One of ``choices`` (case matters)."""

    def check(v: object, w: str) -> object:
        return as_choice(v, w, choices)

    return check, _with({"enum": list(choices)}, doc)


def boolean(doc: str = "") -> Value:
    return as_bool, _with({"type": "boolean"}, doc)


def _text(value: object, where: str) -> str:
    if isinstance(value, str):
        return value
    raise ParameterError(f"{where} must be a string, got {shown(value)}", name=where, value=value)


def text(doc: str = "") -> Value:
    return _text, _with({"type": "string"}, doc)


def raw(schema: Schema, doc: str = "") -> Value:
    """A value checked where it is used (the other controller kinds' keys, when the robot is built)."""
    return (lambda v, w: v), _with(schema, doc)


def float_map(*, lo: float | None = None, lo_open: bool = False, unit: str = "", doc: str = "") -> Value:
    """A table name = number (each ``>= lo``, ``> lo`` with ``lo_open``) [unit]."""

    def check(v: object, w: str) -> object:
        return frozen(as_float_map(v, w, lo=lo, lo_open=lo_open, unit=unit))

    schema: Schema = {"type": "object", "additionalProperties": _number_schema(lo, lo_open)}
    return check, _with(schema, doc)


def floats(*, length: int | None = None, lo: float | None = None, unit: str = "", doc: str = "") -> Value:
    """A list of finite numbers (``length`` of them)."""

    def check(v: object, w: str) -> object:
        return as_floats(v, w, length=length, lo=lo, unit=unit)

    schema: Schema = {"type": "array", "items": _number_schema(lo, False)}
    if length is not None:
        schema.update(minItems=length, maxItems=length)
    return check, _with(schema, doc)


def per_link(value: Value, doc: str = "", *, table_only: bool = False) -> Value:
    """One value for every flexible link, or a table link = value, each checked by ``value``."""
    inner, inner_schema = value

    def check(v: object, w: str) -> object:
        if isinstance(v, dict):
            return MappingProxyType({str(k): inner(x, f"{w}.{k}") for k, x in v.items()})
        if table_only:
            raise ParameterError(f"{w} must be a table link = value, got {shown(v)}", name=w, value=v)
        return inner(v, w)

    table: Schema = {"type": "object", "additionalProperties": inner_schema}
    return check, _with(table if table_only else {"anyOf": [inner_schema, table]}, doc)


def _atol(value: object, where: str) -> float | tuple[float, float]:
    if isinstance(value, list | tuple):
        pair = as_floats(value, where, length=2, lo=0.0, lo_open=True, unit="[positions, rates]")
        return (pair[0], pair[1])
    try:
        return as_float(value, where, lo=0.0, lo_open=True)
    except ParameterError:
        raise ParameterError(
            f"{where} must be a number > 0 or a list of two (positions [rad, m], rates [rad/s, m/s]), "
            f"got {shown(value)}",
            name=where,
            value=value,
        ) from None


_POSITIVE = _number_schema(0.0, True)
ATOL: Value = (
    _atol,
    {"anyOf": [_POSITIVE, {"type": "array", "items": _POSITIVE, "minItems": 2, "maxItems": 2}]},
)


def _torque_limits(value: object, where: str) -> object:
    """``[limits] torque``: "none", "urdf" or a table joint = limit (each a finite number > 0 [N m])."""
    if isinstance(value, str):
        return as_choice(value, where, TORQUE_SOURCES)
    if isinstance(value, dict):
        return frozen(as_float_map(value, where, lo=0.0, lo_open=True, unit="[N m]"))
    raise ParameterError(
        f'{where} must be "none", "urdf" or a table joint = limit [N m] (each > 0), got {shown(value)}',
        name=where,
        value=value,
    )


TORQUE: Value = (
    _torque_limits,
    {"anyOf": [{"enum": list(TORQUE_SOURCES)}, {"type": "object", "additionalProperties": _POSITIVE}]},
)


def _frames(value: object, where: str) -> tuple[str, ...]:
    """A list of frame names (each checked against the robot when the run starts)."""
    if isinstance(value, list) and all(isinstance(v, str) and v for v in value):
        return tuple(value)
    raise ParameterError(f"{where} must be a list of frame names, got {shown(value)}", name=where, value=value)


FRAMES: Value = (_frames, {"type": "array", "items": {"type": "string", "minLength": 1}})


def _end_effector(value: object, where: str) -> object:
    """``[nominal] end_effector``: a frame's name, or a table {link, xyz, name} (a new frame)."""
    if isinstance(value, str) and value:
        return value
    if isinstance(value, dict) and set(value) <= {"link", "xyz", "name"} and isinstance(value.get("link"), str):
        out: dict[str, object] = {"link": value["link"]}
        if "xyz" in value:
            out["xyz"] = as_floats(value["xyz"], f"{where} xyz", length=3, unit="[m]")
        if "name" in value:
            out["name"] = _text(value["name"], f"{where} name")
        return MappingProxyType(out)
    raise ParameterError(
        f'{where} must be a frame name or a table {{link = "LINK", xyz = [x, y, z], name = "NAME"}} '
        f"(a new frame at xyz [m] of LINK; name optional, default end_effector), got {shown(value)}",
        name=where,
        value=value,
    )


_XYZ: Schema = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
END_EFFECTOR: Value = (
    _end_effector,
    {
        "anyOf": [
            {"type": "string", "minLength": 1},
            {
                "type": "object",
                "properties": {"link": {"type": "string"}, "xyz": _XYZ, "name": {"type": "string"}},
                "required": ["link"],
                "additionalProperties": False,
            },
        ]
    },
)


def _base_inertia(value: object, where: str) -> float | tuple[float, ...]:
    """A floating base's inertia [kg m^2]: one number (planar) or a list of 3 or 6 (model/base.py)."""
    if is_number(value):
        return as_float(value, where, lo=0.0, lo_open=True, unit="[kg m^2]")
    values = as_floats(value, where, unit="[kg m^2]")
    if len(values) not in (3, 6):
        raise ParameterError(
            f"{where} must be one number (a planar base) or a list of 3 (principal) or 6 (ixx, ixy, ixz, iyy, iyz, "
            f"izz) [kg m^2], got {len(values)} values",
            name=where,
            value=value,
        )
    return values


BASE_INERTIA: Value = (
    _base_inertia,
    {
        "anyOf": [
            _POSITIVE,
            {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
            {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6},
        ]
    },
)


def _base_actuators(value: object, where: str) -> str | tuple[str, ...]:
    """A free-flying base's actuators: "attitude", "all", a base coordinate or a list of them
    (the names checked against the base's coordinates when the robot is built)."""
    if isinstance(value, str):
        return value
    return as_names(value, where, example='["base_theta"]')


_NAMES: Schema = {"type": "array", "items": {"type": "string"}}
BASE_ACTUATORS: Value = (_base_actuators, {"anyOf": [{"type": "string"}, _NAMES]})


def _strain_station(value: object, where: str) -> object:
    return as_floats(value if isinstance(value, list) else [value], where, lo=0.0, unit="[m]")


STRAIN_STATIONS: Value = per_link(
    (_strain_station, {"anyOf": [_number_schema(0.0, False), {"type": "array", "items": _number_schema(0.0, False)}]}),
    'flexible link -> stations x [m] from its root ([plant] elastic_measurement = "strain")',
    table_only=True,
)

# the JSON Schema of each ControllerConfig setting a scenario gives (check_setting checks it)
_SETTING_SCHEMAS: dict[str, Schema] = {
    "kp": {**_POSITIVE, "description": "[1/s^2] the error dynamics' stiffness (14)"},
    "kv": {**_POSITIVE, "description": "[1/s] the error dynamics' damping (14)"},
    "macro_kp": {**_POSITIVE, "description": "[1/s^2] the macro computed-torque PD"},
    "macro_kd": {**_POSITIVE, "description": "[1/s] the macro computed-torque PD"},
    "constraint_joints": {**_NAMES, "description": "the micro joints (their actuators are the constraint forces C)"},
    "axes": {
        "type": "array",
        "items": {"enum": [0, 1, 2]},
        "minItems": 1,
        "uniqueItems": True,
        "description": "the world axes (0, 1, 2: x, y, z) the end-effector constraint holds",
    },
    "measurement": {"enum": list(MEASUREMENTS)},
    "sag_correction": {"type": "boolean"},
    "singularity_ratio": {"type": "number", "minimum": 0.0, "exclusiveMaximum": 1.0},
    "reference_grid": {"type": "integer", "minimum": 2, "description": "[intervals] of the rigid reference's grid"},
    "rate_hz": {**_POSITIVE, "description": "[Hz] a sampled-data controller's rate"},
    "delay_s": {"type": "number", "minimum": 0.0, "description": "[s] the control delay"},
    "ki": {**_POSITIVE, "description": "[1/s^3] the integral gain (14i)"},
    "adaptive_parameters": {"type": "array", "items": {"enum": ["payload_mass", "payload_com"]}},
    "adaptive_gain": {**_POSITIVE, "description": "gamma of (A3)"},
    "adaptive_filter": {**_POSITIVE, "description": "[1/s] lambda"},
    "adaptive_min_mass": {**_POSITIVE, "description": "[kg]"},
}


def setting(key: str) -> Value:
    """``[controller] key``, a setting of :class:`ControllerConfig` (its own check, its words)."""
    name = CONTROLLER_SETTINGS[key]

    def check(value: object, where: str) -> object:
        try:
            return check_setting(name, value, where)
        except ControlError as e:
            raise ParameterError(str(e), name=where, value=value) from None

    return check, _SETTING_SCHEMAS[key]


def sensor(key: str) -> Value:
    """``[sensors] key``, a setting of :class:`SensorConfig` (its own check, its words)."""

    def check(value: object, where: str) -> object:
        return getattr(SensorConfig.from_value({key: value}, "[sensors]"), key)

    if key in SENSOR_NOISE:
        schema: Schema = {"type": "number", "minimum": 0.0, "description": f"{SENSOR_NOISE[key]} a standard deviation"}
    elif key == "seed":
        schema = {"type": "integer", "minimum": 0}
    elif key == "encoder_counts":
        schema = {"type": "integer", "minimum": 1}
    elif key == "endpoint_rate_hz":
        schema = {**_POSITIVE, "description": "[Hz]"}
    else:
        schema = {"type": "number", "minimum": 0.0, "description": "[s]"}
    return check, schema
