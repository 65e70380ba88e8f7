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
        delay_s: the torque computed at t_k is applied from t_k + delay_s [s]: a whole number of
            samples, >= 0; only with ``rate_hz``.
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
        """delay_s only with rate_hz, and a whole number of samples (ControlError otherwise)."""
        if self.rate_hz is None:
            if self.delay_s != 0.0:
                raise ControlError(
                    f"controller setting delay_s = {self.delay_s:g} s needs rate_hz (a delay of the sampled-data law)",
                    setting="delay_s",
                    value=self.delay_s,
                )
            return
        samples = self.delay_s * self.rate_hz
        if abs(samples - round(samples)) > 1e-9 * max(1.0, samples):
            raise ControlError(
                f"controller setting delay_s = {self.delay_s:g} s is {samples:.6g} samples at rate_hz = "
                f"{self.rate_hz:g}: only a whole number of samples is supported for now",
                setting="delay_s",
                value=self.delay_s,
            )

    @property
    def delay_samples(self) -> int:
        """The delay as a whole number of samples d (delay_s = d / rate_hz; 0 when continuous)."""
        return 0 if self.rate_hz is None else round(self.delay_s * self.rate_hz)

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
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> ControllerConfig:
        """The config of ``d`` (keys as :meth:`to_dict` writes them, any subset; the rest default).

        ``error_gains`` / ``macro_gains`` may be dicts ({"kp", "kv"} / {"kp", "kd"}) or gain
        objects; sequences become tuples. Raises :class:`ControlError` on an unknown key."""
        return cls(**_validated(d))

    def replace(self, **changes: object) -> ControllerConfig:
        """A copy with ``changes`` (validated and normalised as in :meth:`from_dict`)."""
        return dataclasses.replace(self, **_validated(changes))  # type: ignore[arg-type]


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


def _validated(d: Mapping[str, object]) -> dict[str, object]:
    """Constructor arguments of :class:`ControllerConfig` from ``d``: unknown keys refused, gains
    built from their dicts, every other setting checked by :func:`check_setting`."""
    out: dict[str, object] = {}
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
                v = cls(**(v or {}))  # type: ignore[arg-type]
        else:
            v = check_setting(k, v)
        out[k] = v
    return out
