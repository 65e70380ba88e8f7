"""The user-facing scenario: a file's TOML content, its checked :class:`ScenarioSpec`, the builders.

:class:`Scenario` is what :func:`~.procedure.run`, the sweeps and the command line take: ``name``,
``data`` (the file's content as read: saved with the results, hashed by the sweeps) and
``source`` (its path); ``spec`` is ``data`` parsed and checked once, when the scenario is made
(:meth:`Scenario.load`, the constructor, :meth:`Scenario.with_values`). A scenario is frozen:
derive another with :meth:`~Scenario.with_values`, :meth:`~Scenario.on_converged_plant`,
:meth:`~Scenario.with_nominal_structure` or a new ``Scenario(name, data, source)``.
"""

from __future__ import annotations

import copy
import importlib.resources
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import InitVar, dataclass, field
from pathlib import Path as FilePath

import numpy as np

from ...control.config import SENSOR_KEYS
from ...control.controller import ConstraintController, ControllerConfig
from ...control.paths import Path
from ...exceptions import MicromacroError, ParameterError, ScenarioError
from ...model.robot import FlexibleRobot
from ...model.urdf import parse_urdf, read_flexible
from . import build
from .spec import CHECKS, STRUCTURES, IntegratorOptions, ScenarioSpec, _in_budget, check_budgets

SAMPLED_PARAMETERS = ("rate_hz", "delay_s")  # sweep parameters of [controller]
SENSOR_PARAMETERS = tuple(k for k in SENSOR_KEYS if k.endswith("_noise"))  # sweep parameters of [sensors]
NAME_MAX = 100  # [characters] of a scenario's name: it becomes the file name of the case's results
NAME_FORM = (
    f"a plain file name of 1-{NAME_MAX} printable characters, no path separator, not '.' or '..', "
    "not starting with a dot (best from A-Z a-z 0-9 . _ + -)"
)


def check_name(name: object, source: object, *, from_file_name: bool = False) -> str:
    """``name`` when it is a valid scenario name (:data:`NAME_FORM`: a case's results are written
    as ``<out>/<name>.npz``, ``.json`` and ``.png``, so a name such as ``../x`` or ``/tmp/x``
    would write outside the output directory).

    Args:
        name: the name to check.
        source: the scenario file, for the message.
        from_file_name: the name is the file's stem (the file has no ``name`` key).

    Raises:
        ScenarioError: one line naming the file, the key ``name`` and the valid form.
    """
    problem = None
    if not isinstance(name, str):
        problem = f"is not a string ({type(name).__name__})"
    elif not name:
        problem = "is empty"
    elif len(name) > NAME_MAX:
        problem = f"is {len(name)} characters long"
    elif not name.isprintable():
        problem = "holds a non-printable character"
    elif "/" in name or "\\" in name:  # both, whatever the platform: a scenario file is portable
        problem = "holds a path separator"
    elif name in (".", ".."):
        problem = "is a directory name"
    elif name.startswith("."):
        problem = "starts with a dot (a hidden file)"
    if problem is None and isinstance(name, str):
        return name
    shown = f"{name[:40]!r}..." if isinstance(name, str) and len(name) > NAME_MAX else repr(name)
    what = f"the name {shown} (the file's own: it has no 'name' key)" if from_file_name else f"name = {shown}"
    raise ScenarioError(
        f"{source}: {what} {problem}; a scenario's name is the file name of its results: use {NAME_FORM}",
        scenario=str(source),
        key="name",
    )


def check_unique_names(scenarios: Iterable[Scenario]) -> None:
    """Refuse two scenarios with one name: their results would overwrite each other's files
    (names that differ only in case count as one: they are one file on macOS and Windows).

    Raises:
        ScenarioError: one line naming the name and both scenario files.
    """
    seen: dict[str, Scenario] = {}
    for sc in scenarios:
        key = sc.name.casefold()
        if key not in seen:
            seen[key] = sc
            continue
        first = seen[key]
        where = (
            f"scenario {sc.name!r} ({sc.source}) is given twice"
            if first.source == sc.source and first.name == sc.name
            else f"two scenarios are named {first.name!r}"
            + ("" if first.name == sc.name else f" and {sc.name!r}")
            + f": {first.source} and {sc.source}"
        )
        raise ScenarioError(
            f"{where}; each case's results are written to <out>/<name>.npz, so every name must be unique "
            "(names that differ only in case count as one)",
            scenario=str(sc.source),
            key="name",
        )


def models_dir() -> FilePath:
    """The shipped models directory (installed as the package ``micromacro.models``)."""
    return FilePath(str(importlib.resources.files("micromacro.models")))


def available_cases() -> list[str]:
    return sorted(p.stem for p in models_dir().glob("*.toml"))


def _read(p: FilePath) -> dict[str, object]:
    """The TOML content of the scenario file ``p`` (one-line ScenarioError when it cannot be)."""
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ScenarioError(
            f"scenario file {p} cannot be read ({e.strerror or type(e).__name__}); give a readable .toml file",
            scenario=str(p),
        ) from None
    raw = raw.removeprefix(b"\xef\xbb\xbf")  # a byte-order mark is let through
    try:
        text = raw.decode("utf-8")  # TOML is UTF-8, whatever the locale
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ScenarioError(
            f"scenario file {p} is not UTF-8 text (byte 0x{raw[e.start]:02x} on line {line}); a TOML file is "
            "UTF-8: save it with that encoding",
            scenario=str(p),
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"scenario file {p} is malformed: {e}", scenario=str(p)) from None


@dataclass(frozen=True)
class Scenario:
    """A scenario: ``data`` is its TOML content, ``source`` its path, ``spec`` the content parsed
    and checked (when the scenario is made: one-line :class:`ScenarioError` naming the key).

    ``sampled=False``: do not yet refuse ``[sensors]`` without ``[controller] rate_hz`` nor check
    the controller's settings together (:meth:`with_values` ``check_sampled``).
    """

    name: str
    data: dict[str, object]
    source: FilePath
    sampled: InitVar[bool] = True
    spec: ScenarioSpec = field(init=False, repr=False, compare=False)

    def __post_init__(self, sampled: bool) -> None:
        check_name(self.name, self.source)  # it becomes the results' file name
        object.__setattr__(self, "spec", build.checked(self.data, FilePath(self.source), sampled=sampled))

    # -------------------------------------------------------------- construction
    @classmethod
    def load(cls, case: str) -> Scenario:
        """A shipped case by name, or a scenario file by path."""
        p = FilePath(case)
        if not (p.suffix == ".toml" and p.is_file()):
            p = models_dir() / f"{case}.toml"
            if not p.is_file():
                raise ScenarioError(
                    f"unknown case {case!r}; available: {', '.join(available_cases())} (or a .toml path)",
                    scenario=case,
                )
        data = _read(p)
        name = check_name(data.get("name", p.stem), p, from_file_name="name" not in data)
        return cls(name=name, data=data, source=p)

    def _validate(self) -> None:
        """The file's checks again (they ran when the scenario was made)."""
        build.checked(self.data, self.source)

    def _check_values(self) -> None:
        """Every value of the file checked by :data:`CHECKS` (as when the scenario was made)."""
        build.checked(self.data, self.source, sampled=False)

    def _check_controller(self) -> None:
        build.check_controller(self.spec)

    def _check_budgets(self) -> None:
        check_budgets(self.spec)

    def _derive(self, data: dict[str, object], *, sampled: bool = True) -> Scenario:
        """A scenario of this class with ``data`` (the same name and source)."""
        return type(self)(name=self.name, data=data, source=self.source, sampled=sampled)

    # -------------------------------------------------------------- the spec's values
    def value(self, section: str, key: str, default: object = None) -> object:
        """The value of ``key`` in ``[section]`` ("" the top level), checked and normalised as
        :data:`CHECKS` says (``default`` when absent)."""
        return self.spec.value(section, key, default)

    def section(self, name: str) -> dict[str, object]:
        """``[name]`` of the file as read (empty when absent)."""
        value = self.data.get(name)
        return dict(value) if isinstance(value, dict) else {}

    def budget(self, key: str) -> int:
        """The work budget ``key`` of :data:`BUDGETS`: ``[budget] key``, else its default."""
        return self.spec.budget_of(key)

    def motion_time(self) -> float:
        """The path's motion time [s]: pi / w with w = pi ``[path] w_over_pi``."""
        return self.spec.motion_time()

    def _w(self) -> float:
        return self.spec.w

    def run_duration(self) -> float:
        """How long one run simulates [s] (:meth:`ScenarioSpec.run_duration`)."""
        return self.spec.run_duration()

    def output_dt(self) -> float:
        return self.spec.output_dt()

    def output_samples(self) -> int:
        return self.spec.output_samples()

    @property
    def kind(self) -> str:
        """``[controller] kind``: "constraint" (the paper's controller, the default) or another
        controller of :mod:`micromacro.studies.open_scenarios`."""
        return self.spec.kind

    @property
    def robot_path(self) -> FilePath:
        return build.robot_path(self.spec)

    @property
    def payload_link(self) -> str:
        """The link ``payload_mass`` sets: ``[plant] payload_link`` (default ``payload``)."""
        return build.payload_link(self.spec)

    def frames(self) -> list[str]:
        """``[output] frames``: the frames recorded in the result (none by default)."""
        return list(self.spec.output.frames or ())

    def integrator(self) -> IntegratorOptions:
        """The ``[integrator]`` keys given (method, rtol, atol), as the simulator takes them."""
        return self.spec.integrator.options()

    # -------------------------------------------------------------- parameters
    def _source_tree(self) -> ET.ElementTree[ET.Element]:
        """The robot's URDF as parsed (an ``example-robot-data:`` robot: the package's file)."""
        r = str(self.robot_path)
        if r.startswith("example-robot-data:"):
            from ...model.example_robots import source_urdf

            r = str(source_urdf(r.split(":", 1)[1]))
        return parse_urdf(r)

    @property
    def parameter_names(self) -> list[str]:
        """The parameters a sweep may vary (see the module docstring of
        :mod:`micromacro.studies.scenarios`): ``payload_mass`` only when the robot has the
        payload link, ``<link>_mass`` for every link."""
        root = self._source_tree().getroot()
        parents = {
            parent.get("link")
            for j in root.findall("joint")
            if j.get("type") != "fixed" and (parent := j.find("parent")) is not None
        }
        all_links = [lk.get("name", "") for lk in root.findall("link")]
        links = [lk for lk in all_links if lk in parents]
        flex = list(read_flexible(ET.ElementTree(root)))
        names = ["payload_mass"] if self.payload_link in all_links else []
        names += ["damping", "kp", "kv", "macro_kp", "macro_kd", "motion_time", "torque_scale"]
        names += [*SAMPLED_PARAMETERS, *SENSOR_PARAMETERS, "armature"]
        names += [f"{lk}_length" for lk in links] + [f"{lk}_EI" for lk in flex]
        names += [f"{lk}_mass" for lk in all_links]
        return names

    def with_values(self, values: dict[str, float], *, check_sampled: bool = True) -> Scenario:
        """A copy with the named parameters set (:attr:`parameter_names`). ``check_sampled``:
        refuse sensor noise without ``rate_hz`` (a sweep checks each range alone without it,
        then all of them together)."""
        valid = self.parameter_names
        data = copy.deepcopy(self.data)

        def table(name: str) -> dict[str, object]:
            out = data.setdefault(name, {})
            if not isinstance(out, dict):  # the spec has it as a section
                raise ScenarioError(f"{self.source}: {name!r} must be a [{name}] section", key=name)
            return out

        if self.kind == "constraint":  # the sections a point writes, there as before
            for name in ("plant", "controller", "path"):
                table(name)
        for name, given in values.items():
            if name not in valid:
                hint = ""
                if name == "payload_mass":
                    hint = (
                        f" (the robot has no link {self.payload_link!r}: set [plant] payload_link, or vary <link>_mass)"
                    )
                raise ScenarioError(
                    f"unknown parameter {name!r}{hint}; valid: {', '.join(valid)}", scenario=self.name, key=name
                )
            value = float(given)
            positive = {"motion_time": "[s]", "torque_scale": "[-]"}
            if name in positive and not value > 0:
                raise ScenarioError(f"{name} must be > 0 {positive[name]}, got {value}", scenario=self.name, key=name)
            if name in ("payload_mass", "damping"):
                table("plant")[name] = value
            elif name in ("kp", "kv", "macro_kp", "macro_kd"):
                table("controller")[name] = value
            elif name == "motion_time":
                table("path")["w_over_pi"] = 1.0 / value
            elif name == "torque_scale":
                table("limits")["torque_scale"] = value
            elif name in SAMPLED_PARAMETERS or name in SENSOR_PARAMETERS:
                section = "controller" if name in SAMPLED_PARAMETERS else "sensors"
                try:
                    table(section)[name] = CHECKS[(section, name)](value, name)
                except ParameterError as e:
                    raise ScenarioError(str(e), scenario=self.name, key=name) from None
            elif name == "armature":
                if not value >= 0:
                    raise ScenarioError(
                        f"armature must be >= 0 [kg m^2], got {value}", scenario=self.name, key="armature"
                    )
                joints = self._rigid_joints()
                for section in ("nominal", "plant"):  # the controller's model knows the rotor inertia
                    table(section)["armature"] = dict.fromkeys(joints, value)
            else:
                if name.endswith("_mass") and not value > 0:
                    raise ScenarioError(f"{name} must be > 0 [kg], got {value}", scenario=self.name, key=name)
                link, _, what = name.rpartition("_")
                sub = table("plant").setdefault({"length": "lengths", "EI": "EI", "mass": "masses"}[what], {})
                if isinstance(sub, dict):
                    sub[link] = value
        if check_sampled and data.get("sensors") and "rate_hz" not in table("controller"):
            raise ScenarioError(
                f"{self.name}: sensor noise needs a sampled-data controller: set [controller] rate_hz in the "
                "scenario or vary rate_hz too",
                scenario=self.name,
                key="sensors",
            )
        return self._derive(data, sampled=check_sampled)  # the values set are checked as a file's are

    def on_converged_plant(self) -> Scenario:
        """A copy whose ``[plant]`` has ``structure = "converged"`` (the same parametric error;
        the controller keeps ``[nominal]``'s model; the same name: results overwrite)."""
        return self._with_structure("plant", "converged")

    def with_nominal_structure(self, structure: str) -> Scenario:
        """A copy whose ``[nominal]`` (the controller's model) has ``structure`` ("converged": 2
        clamped-mass modes on the default segments, as :meth:`on_converged_plant` gives the plant;
        "nominal": the robot file's own links). For ``micromacro reproduce --nominal converged``."""
        return self._with_structure("nominal", structure)

    def _with_structure(self, section: str, structure: str) -> Scenario:
        if structure not in STRUCTURES:
            raise ScenarioError(
                f"{section} structure must be one of {', '.join(STRUCTURES)}, got {structure!r}",
                scenario=self.name,
                key=f"{section}.structure",
            )
        data = copy.deepcopy(self.data)
        table = data.setdefault(section, {})
        if isinstance(table, dict):
            table["structure"] = structure
        return self._derive(data)

    def _rigid_joints(self) -> list[str]:
        """The nominal robot's rigid joints (the coordinates q[:n_rigid]), which carry an armature."""
        robot = self.nominal_robot()
        return list(robot.coordinate_names[: robot.n_rigid])

    # -------------------------------------------------------------- building (.build)
    def nominal_robot(self) -> FlexibleRobot:
        """The controller's model (:func:`.build.nominal_robot`)."""
        return build.nominal_robot(self.spec)

    def plant_robot(self, nominal: FlexibleRobot) -> FlexibleRobot:
        """The actual robot (:func:`.build.plant_robot`)."""
        return build.plant_robot(self.spec, nominal)

    def _error(self, message: str, key: str) -> ScenarioError:
        return self.spec.error(message, key)

    def output_bytes(self, plant: FlexibleRobot) -> int:
        """About how many bytes the case's files take (``.npz``, ``.json`` and ``.png`` of its
        final run, :func:`~micromacro.results.schema.estimated_bytes`) for its first run's
        :meth:`output_samples` on ``plant``: what ``micromacro reproduce`` and ``run`` check the
        output's free space against before any run."""
        from ...results.plots import PNG_BYTES
        from ...results.schema import estimated_bytes

        axes = len(self.controller_config().axes) if self.kind == "constraint" else 0
        metadata = 2 * len(plant.source_xml) + len(str(self.data)) + 4096  # the two robots' URDFs, the file
        return estimated_bytes(self.output_samples(), plant.nq, len(plant.actuator_names), axes, metadata) + PNG_BYTES

    def preflight(self) -> FlexibleRobot:
        """Check before any run what only the robot can tell: the robot file, every link, joint
        and frame the file names, the derived controller settings, the start pose and the path.
        It builds the nominal and plant robots (a fraction of a second for the shipped robots),
        not the controller's reference: ``micromacro run``, ``reproduce``, ``compare`` and
        ``sweep`` call it before their work.

        Returns:
            the plant robot it built (for :meth:`output_bytes`).

        Raises:
            ScenarioError: one line naming the file and the key (``key``) and what is valid.
        """
        key = "robot"
        try:
            try:
                nominal = self.nominal_robot()
            except MicromacroError as e:
                key = build.nominal_key(self.spec, e)
                raise
            key = "plant"
            build.check_plant_names(self.spec, nominal)
            plant = self.plant_robot(nominal)
            key = "controller"
            if self.kind == "constraint":
                cfg = self.controller_config(nominal)  # constraint joints, the torque table, the sensors' rate
                self.start_pose(nominal, cfg)  # initial_deg's joints, the joint limits
                key = "path"
                self.path(nominal)
            else:
                from ..open_scenarios import controller, start_state

                start_state(self, plant, controller(self, plant))
            key = "output.frames"
            for frame in self.frames():
                plant.frame_id(frame)
            return plant
        except ScenarioError as e:
            if str(e).startswith(f"{self.source}:"):
                raise
            raise self._error(str(e), e.key or key) from None
        except MicromacroError as e:
            where = "robot = " + repr(self.data.get("robot")) if key == "robot" else _where(key)
            raise self._error(f"{where}: {_in_budget(str(e), 'max_segment_joints')}", key) from None

    def _nominal_key(self, error: MicromacroError) -> str:
        return build.nominal_key(self.spec, error)

    def _check_plant_names(self, nominal: FlexibleRobot) -> None:
        build.check_plant_names(self.spec, nominal)

    def start_pose(self, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
        """The rigid joint angles [rad] the motion starts from (:func:`.build.start_pose`)."""
        return build.start_pose(self.spec, nominal, config)

    def start_position(self, nominal: FlexibleRobot, config: ControllerConfig | None = None) -> np.ndarray:
        """The end-effector's position [m] at :meth:`start_pose` (:func:`.build.start_position`)."""
        return build.start_position(self.spec, nominal, config)

    def path(self, nominal: FlexibleRobot | None = None) -> Path:
        """The desired path of ``[path]`` (:func:`.build.path`)."""
        return build.path(self.spec, nominal)

    def torque_limits(self, nominal: FlexibleRobot) -> tuple[float, ...] | None:
        """The actuators' torque limits [N m] of ``[limits]`` (:func:`.build.torque_limits`)."""
        return build.torque_limits(self.spec, nominal)

    def controller_config(self, nominal: FlexibleRobot | None = None) -> ControllerConfig:
        """The controller's settings (:func:`.build.controller_config`)."""
        return build.controller_config(self.spec, nominal)

    def _derived(self, nominal: FlexibleRobot, cfg: ControllerConfig) -> ControllerConfig:
        return build.derived(self.spec, nominal, cfg)

    def build(self) -> tuple[FlexibleRobot, FlexibleRobot, ConstraintController]:
        """(plant, nominal, controller)."""
        nominal = self.nominal_robot()
        plant = self.plant_robot(nominal)
        return plant, nominal, self.controller(nominal)

    def controller(self, nominal: FlexibleRobot) -> ConstraintController:
        """The controller of ``[controller]`` and ``[path]`` on the nominal model (:func:`.build.controller`)."""
        return build.controller(self.spec, nominal)


def _where(key: str) -> str:
    """A scenario key as the messages write it: "plant.masses" -> "[plant] masses", "plant" -> "[plant]"."""
    section, _, name = key.partition(".")
    return f"[{section}] {name}" if name else f"[{section}]"
