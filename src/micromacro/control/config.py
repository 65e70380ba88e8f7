"""What the controller is built from: the gains and the settings, frozen values saved with each result.

:class:`ControllerConfig` is built from validated input: :meth:`ControllerConfig.from_dict` (and
:meth:`ControllerConfig.replace`) check every key and normalise the sequences to tuples before
constructing it; it never changes afterwards.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..exceptions import ControlError, ParameterError
from ..validate import as_bool, as_choice, as_float, as_floats, as_int, as_names, shown

MEASUREMENTS = ("endpoint", "nominal-kinematics")
AXES = (0, 1, 2)  # the world axes x, y, z an end-effector constraint may hold
ESTIMABLE = ("payload_mass", "payload_com")  # what adaptive_parameters may name (micromacro.control.adaptive)
GAINS = ("error_gains.kp", "error_gains.kv", "macro_gains.kp", "macro_gains.kd")  # each a float > 0


def _gain(value: object, where: str, setting: str) -> float:
    """A gain [1/s^2 or 1/s] as a float > 0, or ControlError naming it (``where``)."""
    try:
        return as_float(value, where, lo=0.0, lo_open=True)
    except ParameterError as e:
        raise ControlError(str(e), setting=setting, value=value) from None


@dataclass(frozen=True)
class ErrorGains:
    """Gains of the designed error dynamics delta'' + kv delta' + kp delta = 0 (14).

    Attributes:
        kp: [1/s^2]; kv: [1/s]. Time constant of the slowest root: 2 / (kv - sqrt(kv^2 - 4 kp))
        when over-damped, 2 / kv otherwise.
    """

    kp: float = 100.0
    kv: float = 20.0

    def __post_init__(self) -> None:
        for name in ("kp", "kv"):
            value = _gain(getattr(self, name), f"error-dynamics gain {name}", f"error_gains.{name}")
            object.__setattr__(self, name, value)

    @property
    def time_constant(self) -> float:
        """Time constant [s] of the slowest pole of (14)."""
        disc = self.kv**2 - 4 * self.kp
        if disc <= 0:
            return 2.0 / self.kv
        return 2.0 / (self.kv - math.sqrt(disc))


@dataclass(frozen=True)
class MacroGains:
    """PD gains of the macro joints' computed torque.

    Attributes:
        kp: stiffness [1/s^2] (acceleration per rad of joint error).
        kd: damping [1/s].
    """

    kp: float = 25.0
    kd: float = 10.0

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            value = _gain(getattr(self, name), f"macro gain {name}", f"macro_gains.{name}")
            object.__setattr__(self, name, value)


SENSOR_NOISE = {  # SensorConfig's noise settings: standard deviations of zero-mean Gaussian noise
    "encoder_noise": "[rad]",  # the rigid joints' angles (joint encoders)
    "rate_noise": "[rad/s]",  # the rigid joints' rates
    "elastic_noise": "[m]",  # the elastic coordinates (the elastic measurement, e.g. strain gauges)
    "elastic_rate_noise": "[m/s]",  # their rates
    "endpoint_noise": "[m]",  # the end-effector position of the endpoint sensor, per world axis
    "endpoint_rate_noise": "[m/s]",  # its velocity, per world axis
}
SENSOR_KEYS = (*SENSOR_NOISE, "seed", "encoder_counts", "endpoint_rate_hz", "endpoint_latency_s")


@dataclass(frozen=True)
class SensorConfig:
    """The measurement model of a sampled-data controller (:mod:`micromacro.simulation.sensors`).

    Attributes:
        encoder_noise, rate_noise, elastic_noise, elastic_rate_noise, endpoint_noise,
            endpoint_rate_noise: standard deviations (each >= 0; units in :data:`SENSOR_NOISE`)
            of the Gaussian noise drawn at every sample of that sensor.
        seed: the noise generator's seed (an integer >= 0): the same seed gives the same run bit
            for bit.
        encoder_counts: counts per revolution of the joint encoders (the angle is quantised to
            2 pi / counts [rad]); ``None``: not quantised.
        endpoint_rate_hz: the endpoint sensor's own sample rate [Hz]: the control rate divided by a
            whole number (its samples are control samples); ``None``: the control rate.
        endpoint_latency_s: the endpoint measurement's age when the controller reads it [s], a
            whole number of control periods >= 0.
    """

    encoder_noise: float = 0.0
    rate_noise: float = 0.0
    elastic_noise: float = 0.0
    elastic_rate_noise: float = 0.0
    endpoint_noise: float = 0.0
    endpoint_rate_noise: float = 0.0
    seed: int = 0
    encoder_counts: int | None = None
    endpoint_rate_hz: float | None = None
    endpoint_latency_s: float = 0.0

    @property
    def noisy(self) -> bool:
        """Some noise standard deviation is > 0."""
        return any(getattr(self, k) > 0 for k in SENSOR_NOISE)

    @property
    def ideal(self) -> bool:
        """The measurement is the true state: no noise, no quantisation, the endpoint sensor at
        the control rate without latency."""
        return (
            not self.noisy
            and self.encoder_counts is None
            and self.endpoint_latency_s == 0.0
            and (self.endpoint_rate_hz is None)
        )

    def endpoint_steps(self, rate_hz: float) -> tuple[int, int]:
        """(control samples per endpoint sample, the latency in control samples) at the control
        rate ``rate_hz`` [Hz] (checked by :meth:`check_rate`)."""
        every = 1 if self.endpoint_rate_hz is None else round(rate_hz / self.endpoint_rate_hz)
        return every, round(self.endpoint_latency_s * rate_hz)

    def check_rate(self, rate_hz: float) -> None:
        """Raise ControlError (one line) unless the endpoint rate divides ``rate_hz`` [Hz] and the
        latency is a whole number of control periods."""
        if self.endpoint_rate_hz is not None:
            ratio = rate_hz / self.endpoint_rate_hz
            if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ControlError(
                    f"sensor setting endpoint_rate_hz = {self.endpoint_rate_hz:g} Hz must be the control rate "
                    f"rate_hz = {rate_hz:g} Hz divided by a whole number (its samples are control samples)",
                    setting="sensors.endpoint_rate_hz",
                    value=self.endpoint_rate_hz,
                )
        samples = self.endpoint_latency_s * rate_hz
        if abs(samples - round(samples)) > 1e-9 * max(1.0, samples):
            raise ControlError(
                f"sensor setting endpoint_latency_s = {self.endpoint_latency_s:g} s is {samples:.6g} control periods "
                f"at rate_hz = {rate_hz:g}: it must be a whole number of them",
                setting="sensors.endpoint_latency_s",
                value=self.endpoint_latency_s,
            )

    def to_dict(self) -> dict[str, object]:
        """The settings as plain JSON values; :meth:`from_value` inverts it."""
        return {k: getattr(self, k) for k in SENSOR_KEYS}

    @classmethod
    def from_value(cls, value: object, where: str = "controller setting sensors") -> SensorConfig:
        """A SensorConfig, or one from a mapping of :data:`SENSOR_KEYS` (any subset), checked.

        Raises:
            ParameterError: one line naming ``where`` and the key: an unknown key, a negative
                noise, a seed or count that is not a whole number, a rate <= 0, a latency < 0."""
        if isinstance(value, SensorConfig):
            return value
        if not isinstance(value, Mapping):
            raise ParameterError(f"{where} must be a table of {', '.join(SENSOR_KEYS)}, got {shown(value)}")
        out: dict[str, Any] = {}  # Any: each value checked to its field's type below (the key is dynamic)
        for k, v in value.items():
            w = f"{where} {k}" if where.startswith("[") else f"{where}.{k}"
            if k in SENSOR_NOISE:
                out[k] = as_float(v, w, lo=0.0, unit=f"{SENSOR_NOISE[k]} (a standard deviation)")
            elif k == "seed":
                out[k] = as_int(v, w, lo=0)
            elif k == "encoder_counts":
                out[k] = None if v is None else as_int(v, w, lo=1)
            elif k == "endpoint_rate_hz":
                out[k] = None if v is None else as_float(v, w, lo=0.0, lo_open=True, unit="[Hz]")
            elif k == "endpoint_latency_s":
                out[k] = as_float(v, w, lo=0.0, unit="[s]")
            else:
                raise ParameterError(f"unknown key {k!r} in {where}; valid: {', '.join(SENSOR_KEYS)}")
        return cls(**out)


def delay_split(rate_hz: float, delay_s: float) -> tuple[int, float]:
    """(d, f): ``delay_s`` [s] = d / ``rate_hz`` [Hz] + f with d whole samples and 0 <= f < 1 / rate_hz
    [s] (a delay within 1e-9 of a whole number of samples is whole)."""
    samples = delay_s * rate_hz
    whole = round(samples)
    if abs(samples - whole) <= 1e-9 * max(1.0, samples):
        return int(whole), 0.0
    d = math.floor(samples)
    return int(d), (samples - d) / rate_hz


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller is built from (saved with each result).

    Attributes:
        constraint_joints: joints whose actuators act as constraint forces C (the micro joints).
        micro_angles: fixed relative angles [rad] of the micro joints in the rigid reference.
        error_gains: kp, kv of eq. (14).
        macro_gains: PD of the macro computed torque.
        axes: constrained world axes of the end-effector position (p = len(axes)).
        measurement: ``endpoint`` (true end-effector position and velocity are measured) or
            ``nominal-kinematics`` (delta from q through the nominal kinematics).
        G: the gravity-compensation term of eq. (17) [N m], shape (p,); zero when ``None``.
        sag_correction: correct the reference for the nominal static sag (default: with gravity).
        singularity_ratio: stop when sigma_min of the micro arm's end-effector mobility falls
            below this fraction of its value on the reference at t = 0.
        reach_ratio: stop when the desired end-effector point is farther from the macro tip than
            this fraction of the micro arm's reach (the sum of its link lengths).
        reference_grid: grid intervals of the rigid reference.
        torque_limits: the actuators' torque limits [N m], one per actuator (column of B, in
            actuator order), each > 0 (``math.inf``: that actuator unlimited); tau = [U; C] is
            clamped to +-them after the law (:func:`micromacro.control.law.saturate`). ``None``:
            no limits.
        rate_hz: sampled-data control: tau = [U; C] computed at the sample instants
            t_k = t0 + k / rate_hz [s] from the state measured there and held between them
            (zero-order hold) [Hz], > 0. ``None``: the continuous law.
        delay_s: the torque computed at t_k is applied from t_k + delay_s [s] (a pure
            measurement-to-actuation delay, any value >= 0: with the hold, the applied torque
            switches inside a hold interval when it is not a whole number of samples); only
            with ``rate_hz``.
        sensors: the measurement model (:class:`SensorConfig`: noise, encoder quantisation, the
            endpoint sensor's rate and latency); ``None``: ideal sensors. Only with ``rate_hz``.
        integral_gain: ki [1/s^3] of the integral action on the path error (14i),
            w = -kv delta' - kp delta - ki z, z' = delta; > 0. ``None``: no integral action.
        adaptive_parameters: the inertial parameters the adaptive gravity compensation estimates
            online (:mod:`micromacro.control.adaptive`): ``"payload_mass"``, ``"payload_com"``,
            ``"<link>_mass"`` (a rigid link's mass, its centre of mass held). ``None``: no
            adaptation.
        adaptive_gain: gamma of the adaptation law theta_hat' = gamma b^T s [SI: parameter units
            squared per (N m s ... ), see docs/method.md], > 0.
        adaptive_filter: lambda [1/s] of the filtered error s = delta' + lambda delta, 0 < lambda < kv
            (``None``: kv / 2).
        adaptive_min_mass: the projection's floor [kg] of every estimated mass, > 0.
    """

    constraint_joints: tuple[str, ...] = ("joint3", "joint4")
    micro_angles: tuple[float, ...] = (math.radians(-70.0), math.radians(110.0))
    error_gains: ErrorGains = field(default_factory=ErrorGains)
    macro_gains: MacroGains = field(default_factory=MacroGains)
    axes: tuple[int, ...] = (0, 1)
    measurement: str = "endpoint"
    G: tuple[float, ...] | None = None
    sag_correction: bool | None = None
    singularity_ratio: float = 0.05
    reach_ratio: float = 0.97
    reference_grid: int = 200
    torque_limits: tuple[float, ...] | None = None
    rate_hz: float | None = None
    delay_s: float = 0.0
    integral_gain: float | None = None
    adaptive_parameters: tuple[str, ...] | None = None
    adaptive_gain: float = 1.0
    adaptive_filter: float | None = None
    adaptive_min_mass: float = 0.1
    sensors: SensorConfig | None = None

    def __post_init__(self) -> None:
        lam = self.adaptive_filter
        if lam is not None and not lam < self.error_gains.kv:
            raise ControlError(
                f"controller setting adaptive_filter = {lam:g} 1/s must be below kv = {self.error_gains.kv:g} 1/s "
                "(0 < lambda < kv: the filtered error's transfer function is then strictly positive real)",
                setting="adaptive_filter",
                value=lam,
            )
        if self.rate_hz is not None and (self.integral_gain is not None or self.adaptive_parameters is not None):
            raise ControlError(
                "controller settings integral_gain / adaptive_parameters need the continuous law: "
                "sampled-data control (rate_hz) of the augmented loop is not implemented",
                setting="rate_hz",
                value=self.rate_hz,
            )
        self._check_sampling()

    @property
    def augmented(self) -> bool:
        """Whether the closed loop's state carries controller states (integral action, estimates)."""
        return self.integral_gain is not None or self.adaptive_parameters is not None

    @property
    def filter_rate(self) -> float:
        """lambda [1/s] of the adaptation's filtered error s = delta' + lambda delta."""
        return self.error_gains.kv / 2.0 if self.adaptive_filter is None else self.adaptive_filter

    def _check_sampling(self) -> None:
        """delay_s and sensors only with rate_hz, the endpoint sensor's timing within the control rate
        (ControlError otherwise)."""
        if self.rate_hz is None:
            if self.delay_s != 0.0:
                raise ControlError(
                    f"controller setting delay_s = {self.delay_s:g} s needs rate_hz (a delay of the sampled-data law)",
                    setting="delay_s",
                    value=self.delay_s,
                )
            if self.sensors is not None:
                raise ControlError(
                    "controller setting sensors needs rate_hz: the measurement model (noise, quantisation, the "
                    "endpoint sensor's rate and latency) acts at the sample instants of a sampled-data controller",
                    setting="sensors",
                )
            return
        if self.sensors is not None:
            self.sensors.check_rate(self.rate_hz)

    @property
    def delay_samples(self) -> int:
        """The whole samples d of the delay: delay_s = (d + f) / rate_hz with 0 <= f < 1 (0 when
        continuous)."""
        return self.delay_split[0]

    @property
    def delay_split(self) -> tuple[int, float]:
        """(d, f): delay_s = d / rate_hz + f [s] with d whole samples and 0 <= f < 1 / rate_hz [s]
        the fraction of a sample (a delay within 1e-9 of a whole number of samples is whole);
        (0, 0.0) when continuous."""
        return (0, 0.0) if self.rate_hz is None else delay_split(self.rate_hz, self.delay_s)

    def to_dict(self) -> dict[str, object]:
        """The settings as plain JSON values (lists, dicts); :meth:`from_dict` inverts it."""
        return {
            "constraint_joints": list(self.constraint_joints),
            "micro_angles": list(self.micro_angles),
            "error_gains": {"kp": self.error_gains.kp, "kv": self.error_gains.kv},
            "macro_gains": {"kp": self.macro_gains.kp, "kd": self.macro_gains.kd},
            "axes": list(self.axes),
            "measurement": self.measurement,
            "G": None if self.G is None else list(self.G),
            "sag_correction": self.sag_correction,
            "singularity_ratio": self.singularity_ratio,
            "reach_ratio": self.reach_ratio,
            "reference_grid": self.reference_grid,
            "torque_limits": None
            if self.torque_limits is None
            else [None if math.isinf(v) else v for v in self.torque_limits],  # JSON has no inf: null
            # sampled-data control: written only when set, so that continuous results are unchanged
            **({} if self.rate_hz is None else {"rate_hz": self.rate_hz, "delay_s": self.delay_s}),
            # integral action and adaptation: written only when set (results without them unchanged)
            **({} if self.integral_gain is None else {"integral_gain": self.integral_gain}),
            **(
                {}
                if self.adaptive_parameters is None
                else {
                    "adaptive_parameters": list(self.adaptive_parameters),
                    "adaptive_gain": self.adaptive_gain,
                    "adaptive_filter": self.adaptive_filter,
                    "adaptive_min_mass": self.adaptive_min_mass,
                }
            ),
            **({} if self.sensors is None else {"sensors": self.sensors.to_dict()}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> ControllerConfig:
        """The config of ``d`` (keys as :meth:`to_dict` writes them, any subset; the rest default).

        ``error_gains`` / ``macro_gains`` may be dicts ({"kp", "kv"} / {"kp", "kd"}) or gain
        objects; sequences become tuples. Raises :class:`ControlError` on an unknown key."""
        return cls(**_validated(d))

    def replace(self, **changes: object) -> ControllerConfig:
        """A copy with ``changes`` (validated and normalised as in :meth:`from_dict`)."""
        return dataclasses.replace(self, **_validated(changes))


_FIELDS = {f.name for f in dataclasses.fields(ControllerConfig)}


def check_setting(name: str, value: object, where: str | None = None) -> object:
    """``value`` of the controller setting ``name`` (a field of :class:`ControllerConfig`),
    type-checked and normalised (sequences as tuples, numbers as floats): the one place of the
    settings' types and valid values. ``where`` names the item in the message (default:
    ``controller setting <name>``; a scenario passes ``[controller] <key>``).

    Raises:
        ControlError: one line naming ``where``, the expected type and valid values and the
            value refused (``setting`` = ``name``, ``value`` = ``value``).
    """
    where = where or f"controller setting {name}"
    if name in GAINS:
        return _gain(value, where, name)
    try:
        if name == "constraint_joints":
            return as_names(value, where, example='["joint3", "joint4"] (the micro joints)')
        if name == "micro_angles":
            return as_floats(value, where, unit="[rad]")
        if name == "axes":
            axes = as_floats(value, where)
            if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
                raise ParameterError(
                    f"{where} must be a list of distinct world axes among 0, 1, 2 (x, y, z), got {shown(value)}"
                )
            return tuple(int(a) for a in axes)
        if name == "measurement":
            return as_choice(value, where, MEASUREMENTS)
        if name == "G":
            return None if value is None else as_floats(value, where, unit="[N m]")
        if name == "sag_correction":
            return None if value is None else as_bool(value, where)
        if name == "singularity_ratio":
            return as_float(value, where, lo=0.0, hi=1.0, hi_open=True)
        if name == "reach_ratio":
            return as_float(value, where, lo=0.0, hi=1.0, lo_open=True)
        if name == "reference_grid":
            return as_int(value, where, lo=2)
        if name == "torque_limits":
            return None if value is None else _limits(value, where)
        if name == "rate_hz":
            return None if value is None else as_float(value, where, lo=0.0, lo_open=True, unit="[Hz]")
        if name == "delay_s":
            return as_float(value, where, lo=0.0, unit="[s]")
        if name == "integral_gain":
            return None if value is None else as_float(value, where, lo=0.0, lo_open=True, unit="[1/s^3] (ki)")
        if name == "adaptive_parameters":
            return (
                None if value is None else as_names(value, where, ESTIMABLE, example='["payload_mass", "payload_com"]')
            )
        if name == "adaptive_gain":
            return as_float(value, where, lo=0.0, lo_open=True, unit="(gamma)")
        if name == "adaptive_filter":
            return None if value is None else as_float(value, where, lo=0.0, lo_open=True, unit="[1/s] (lambda)")
        if name == "adaptive_min_mass":
            return as_float(value, where, lo=0.0, lo_open=True, unit="[kg]")
        if name == "sensors":
            return None if value is None else SensorConfig.from_value(value, where)
    except ParameterError as e:
        raise ControlError(str(e), setting=name, value=value) from None
    if name not in _FIELDS:
        raise ControlError(f"unknown controller setting {name!r}; valid: {', '.join(sorted(_FIELDS))}", setting=name)
    return value


def _limits(value: object, where: str) -> tuple[float, ...]:
    """Torque limits [N m] as a tuple of floats > 0 (``inf`` or ``None``: unlimited), or ParameterError."""
    expected = "a list of numbers > 0 [N m], one per actuator (inf or null: unlimited)"
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, list | tuple):
        raise ParameterError(f"{where} must be {expected}, got {shown(value)}")
    out = []
    for v in value:
        v = math.inf if v is None else v
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:  # NaN fails > 0
            raise ParameterError(f"{where} must be {expected}, got {shown(value)}")
        out.append(float(v))
    return tuple(out)


def _validated(d: Mapping[str, object]) -> dict[str, Any]:
    """Constructor arguments of :class:`ControllerConfig` from ``d``: unknown keys refused, gains
    built from their dicts, every other setting checked by :func:`check_setting`.

    Any: each value has its field's type (check_setting is the one place of those types), but
    the key is dynamic, so no static type can say which."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if k not in _FIELDS:
            raise ControlError(f"unknown controller setting {k!r}", setting=k)
        if k in ("error_gains", "macro_gains"):
            cls = ErrorGains if k == "error_gains" else MacroGains
            if not isinstance(v, cls):
                valid = ("kp", "kv") if cls is ErrorGains else ("kp", "kd")
                if v is not None and not isinstance(v, Mapping):
                    raise ControlError(
                        f"controller setting {k} must be a {cls.__name__} or a dict of {', '.join(valid)}"
                    )
                unknown = [g for g in (v or {}) if g not in valid]
                if unknown:
                    raise ControlError(f"unknown {k} key {unknown[0]!r}; valid: {', '.join(valid)}", setting=k)
                v = cls(**(v or {}))
        else:
            v = check_setting(k, v)
        out[k] = v
    return out
