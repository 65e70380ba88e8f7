"""The result file format, defined once: what a result records and how it is read back.

A result is two files, written by :func:`write_result` and read by :func:`read_result`:

``RESULT.npz``
    the arrays :data:`ARRAYS`, each with one row per output time (N rows); see
    :class:`~micromacro.results.result.SimulationResult` for their units and shapes. Also
    :data:`EMBEDDED_METADATA`: a copy of the ``.json``'s text (a 0-d string array), so that the
    ``.npz`` alone is a complete record and names the save it belongs to.
``RESULT.json``
    the metadata, a JSON object (:data:`RUN_ID` identifies the save, see below):

    ========================  =================================================================
    ``micromacro_version``    the version that wrote it
    ``coordinates``           the names of the n coordinates (the columns of ``q`` and ``v``)
    ``plant``, ``nominal``    the robots (:func:`describe_robot`: URDF path and text, load
                              options, end-effector frame)
    ``controller``            the controller settings (``ControllerConfig.to_dict()``)
    ``path``                  the desired path (:func:`describe_path`)
    ``macro_tip_frame``       the frame of the macro tip (the first constraint joint)
    ``end_effector_frame``    the plant's end-effector frame
    ``integrator``            method, tolerances and counts (added by ``simulate``)
    ``wall_s``, ``t_final``   wall time [s] of the integration, its end time [s]
    ``scenario``              ``{name, source, data}`` of the scenario that ran it (if any)
    ``compensation``          the gravity compensation's procedure, delta_st, delta_ss, G1, G2
    ========================  =================================================================

The two files are one unit. Each save draws a new :data:`RUN_ID` and writes it into both. Holding
the directory's lock (:func:`micromacro.files.directory_lock`), a save first removes the
temporaries that a killed save of the same name left, then writes both files in full to
temporaries beside them (``.NAME.npz.<run id>.tmp``, ``.NAME.json.<run id>.tmp``, fsynced), then
renames the ``.npz`` onto its name (the commit: the ``.npz`` holds the arrays and the metadata)
and last the ``.json`` (its view), with an fsync of the directory after each rename. A save
killed at any moment therefore leaves the previous complete pair (before the commit), the new
complete pair (after the last rename), or, between the two renames, the new ``.npz`` with its
``.json`` still in its temporary: :func:`read_result` reads that temporary as the ``.json`` and
moves it onto its name (rolls the save forward) when the directory can be written. Any other pair
whose run ids differ (one file replaced by hand) is refused
(:class:`~micromacro.exceptions.ResultFileError` naming both files). A pair written before run
ids existed (neither file has one) reads as before; readers that predate them ignore the extra
key and the extra array.

The first eight entries are built by :func:`result_metadata`; the robots, the path and the
controller are rebuilt from a result by :func:`robot_from_description`,
:func:`path_from_description` and :func:`controller_from_metadata`. The viewer reads results
through this module and :mod:`micromacro.results.result` only, never through the simulator.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import uuid
import zipfile
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ResultFileError, RobotModelError
from ..files import directory_lock, fsync_dir, remove_stray_temporaries, temporary_path, write_temporary

if TYPE_CHECKING:
    from ..control.controller import ConstraintController, ControllerConfig
    from ..control.paths import Path
    from ..model.robot import FlexibleRobot

# the arrays of the .npz, in the order they are written (each has N rows)
ARRAYS = (
    "t",
    "q",
    "v",
    "U",
    "C",
    "delta",
    "ddelta",
    "ee",
    "desired",
    "macro_tip",
    "macro_tip_rigid",
    "reference_macro_tip",
    "mtilde_sigma_min",
    "mtilde_cond",
    "reach_fraction",
)

FRAME = "frame:"  # the optional arrays of recorded frames: "frame:<name>" (N, 3) [m]
FRAME_VELOCITY = "frame_velocity:"  # and "frame_velocity:<name>" (N, 3) [m/s]

RUN_ID = "run_id"  # the metadata key (in both files) naming the save the pair comes from
EMBEDDED_METADATA = "metadata_json"  # the .npz array holding a copy of the .json's text
WHAT_A_RESULT_IS = "a result file is the .npz written by SimulationResult.save, with its .json beside it"


# ------------------------------------------------------------------------------ the two files
def write_result(
    path: str | os.PathLike[str], arrays: Mapping[str, object], metadata: Mapping[str, object]
) -> FilePath:
    """Write ``path`` (``.npz``, the :data:`ARRAYS` of ``arrays``) and its ``.json`` metadata
    beside it, as one unit (see the module docstring: a new :data:`RUN_ID` in both files, both
    written to temporaries, the ``.npz`` renamed onto its name first, the ``.json`` last; the
    temporaries of an earlier, killed save of this name removed first); returns the ``.npz`` path
    (``.npz`` is appended if missing). ``metadata[RUN_ID]``, if any, is replaced.

    Raises:
        OSError: a file cannot be written (a full disk, no permission): the previous pair, if
            any, is left as it was and this save's temporaries are removed.
    """
    path = FilePath(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    run = uuid.uuid4().hex
    meta = json.dumps({**metadata, RUN_ID: run}, indent=2, sort_keys=True, default=_json_default)
    buf = io.BytesIO()
    payload: dict[str, NDArray[Any]] = {k: np.asanyarray(arrays[k]) for k in ARRAYS}  # as savez reads them
    payload.update({k: np.asanyarray(arrays[k]) for k in arrays if k.startswith((FRAME, FRAME_VELOCITY))})  # frames
    payload[EMBEDDED_METADATA] = np.array(meta)
    np.savez(buf, allow_pickle=True, **payload)  # allow_pickle: savez's default, named so ** cannot fill it
    json_path = path.with_suffix(".json")
    path.parent.mkdir(parents=True, exist_ok=True)
    with directory_lock(path.parent) as locked:
        if locked:  # every other save of this library waits: a temporary found now is a killed save's
            for name in (path, json_path):
                remove_stray_temporaries(name)
        written: list[FilePath] = []
        try:
            written.append(write_temporary(json_path, meta.encode() + b"\n", run))
            written.append(write_temporary(path, buf.getvalue(), run))
        except BaseException:
            for tmp in written:
                tmp.unlink(missing_ok=True)
            raise
        os.replace(written[1], path)  # the commit: the new .npz (arrays and metadata) is the result
        fsync_dir(path.parent)
        os.replace(written[0], json_path)  # its .json view (until then a reader takes the temporary)
        fsync_dir(path.parent)
    return path


def estimated_bytes(samples: int, coordinates: int, actuators: int, axes: int, metadata_chars: int) -> int:
    """About how many bytes :func:`write_result` writes for a run of ``samples`` output samples
    of a robot of ``coordinates`` coordinates and ``actuators`` actuators, ``axes`` of them
    constrained (0 without the paper's controller), with ``metadata_chars`` characters of
    metadata: the :data:`ARRAYS` as float64 (1 + 2 n + m + 2 p + 18 columns), the ``.json`` and
    the ``.npz``'s own copy of it (4 bytes a character)."""
    columns = 1 + 2 * coordinates + actuators + 2 * axes + 18
    return 8 * samples * columns + 5 * metadata_chars


def read_result(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """(arrays, metadata) of a result written by :func:`write_result`.

    The metadata is the ``.json``'s (with its :data:`RUN_ID`), or, after a save killed between its
    two renames, the one in the ``.json``'s temporary (moved onto the ``.json`` when the directory
    can be written: the save rolled forward); it is empty when the ``.json`` is missing. Raises
    :class:`ResultFileError` (``path`` set), in one line, for a missing file, a file that is not a
    result (not an ``.npz`` archive, or without the result's arrays), a corrupt file, a ``.json``
    and ``.npz`` from different saves (both named), or arrays of unequal length.
    """
    path = FilePath(path)
    meta_path = path.with_suffix(".json")
    where = str(path)
    if not path.is_file():
        raise ResultFileError(f"result file not found: {path}", path=where)
    if not zipfile.is_zipfile(path):
        raise ResultFileError(
            f"{path} is not a result file or is corrupt (it is not an .npz archive); {WHAT_A_RESULT_IS}", path=where
        )
    member: str | None = None  # the array being read, for the message
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ARRAYS if k not in z.files]
            if missing:
                raise ResultFileError(
                    f"{path} is not a micromacro result: missing {', '.join(missing)}; {WHAT_A_RESULT_IS}", path=where
                )
            arrays: dict[str, np.ndarray] = {}
            for member in (*ARRAYS, *(k for k in z.files if k.startswith((FRAME, FRAME_VELOCITY)))):
                arrays[member] = np.asarray(z[member])
            member = EMBEDDED_METADATA
            embedded = str(z[member][()]) if member in z.files else None
    except ResultFileError:
        raise
    except Exception:  # numpy and zipfile raise many kinds (pickled objects, bad CRC, truncation, ...)
        what = "its list of arrays" if member is None else f"its array {member!r}"
        raise ResultFileError(
            f"{path} is corrupt: {what} cannot be read (a damaged archive, or Python objects where numbers "
            f"belong); {WHAT_A_RESULT_IS}",
            path=where,
        ) from None
    npz_run = _run_id(_json_object(embedded, f"{path} ({EMBEDDED_METADATA})", where)) if embedded is not None else None
    metadata: dict[str, object] = {}
    if meta_path.is_file():
        metadata = _read_json(meta_path)
    json_run = _run_id(metadata) if meta_path.is_file() else None
    if npz_run is not None and json_run != npz_run:  # a save killed between its two renames?
        pending = _roll_forward(meta_path, npz_run)
        if pending is not None:
            metadata, json_run = pending, npz_run
        elif meta_path.is_file():  # read again: a live save may have renamed its .json meanwhile
            metadata = _read_json(meta_path)
            json_run = _run_id(metadata)
    if meta_path.is_file() or json_run is not None:
        if json_run != npz_run:
            raise ResultFileError(
                f"{meta_path} and {path} are not from the same save (run id {json_run or 'none'} in the .json, "
                f"{npz_run or 'none'} in the .npz): a save was interrupted or one file replaced; save the "
                "result again",
                path=where,
            )
    n = len(arrays["t"])
    bad = [k for k, a in arrays.items() if a.shape[:1] != (n,)]
    if bad:
        raise ResultFileError(f"{path} is inconsistent: {', '.join(bad)} do not have {n} rows", path=where)
    return arrays, metadata


def _read_json(meta_path: FilePath) -> dict[str, object]:
    try:
        text = meta_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ResultFileError(f"{meta_path} cannot be read: {e.__class__.__name__}", path=str(meta_path)) from None
    return _json_object(text, str(meta_path), str(meta_path))


def _roll_forward(meta_path: FilePath, run: str) -> dict[str, object] | None:
    """The metadata of save ``run`` whose ``.npz`` was committed but whose ``.json`` is still in
    its temporary (the save was killed between its two renames), or None when there is no such
    temporary. The temporary is moved onto ``meta_path`` (the save completed) when the directory
    can be locked and written; otherwise it is only read."""
    pending = temporary_path(meta_path, run)
    try:
        metadata = _read_json(pending)
    except ResultFileError:
        return None  # none (or gone: a live save renamed it meanwhile, the caller refuses then)
    if _run_id(metadata) != run:
        return None
    with contextlib.suppress(OSError), directory_lock(meta_path.parent, blocking=False) as locked:
        if locked and pending.is_file():
            os.replace(pending, meta_path)
            fsync_dir(meta_path.parent)
    return metadata


def _json_object(text: str, what: str, where: str) -> dict[str, object]:
    """The JSON object in ``text`` (the metadata of ``what``); :class:`ResultFileError` if it is not one."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise ResultFileError(f"{what} is corrupt: not valid JSON ({e})", path=where) from None
    if not isinstance(value, dict):
        raise ResultFileError(f"{what} is corrupt: it holds a JSON {type(value).__name__}, not an object", path=where)
    return value


def _run_id(metadata: Mapping[str, object]) -> str | None:
    run = metadata.get(RUN_ID)
    return None if run is None else str(run)


def _json_default(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ------------------------------------------------------------------------------ the metadata
def result_metadata(
    plant: FlexibleRobot,
    nominal: FlexibleRobot,
    controller: ControllerConfig | Mapping[str, object],
    path: Path,
    macro_tip_frame: str,
) -> dict[str, object]:
    """The metadata of a run of ``plant`` under a controller built on ``nominal`` with the
    settings ``controller`` (a ``ControllerConfig`` or its ``to_dict()``) along ``path``; the
    macro tip is the frame ``macro_tip_frame``."""
    from ..version import __version__

    settings = dict(controller) if isinstance(controller, Mapping) else controller.to_dict()
    return {
        "micromacro_version": __version__,
        "coordinates": plant.coordinate_names,
        "plant": describe_robot(plant),
        "nominal": describe_robot(nominal),
        "controller": settings,
        "path": describe_path(path),
        "macro_tip_frame": macro_tip_frame,
        "end_effector_frame": plant.end_effector_frame,
    }


def scenario_name(metadata: Mapping[str, object]) -> str | None:
    """The name of the scenario that ran the result (``metadata["scenario"]["name"]``), if any."""
    scenario = metadata.get("scenario")
    name = scenario.get("name") if isinstance(scenario, dict) else None
    return str(name) if name else None


# ------------------------------------------------------------------------------ robots
def describe_robot(robot: FlexibleRobot) -> dict[str, object]:
    """What rebuilds ``robot``: its URDF (path and full text) and load options."""
    return {
        "urdf": robot.source_path,
        "urdf_xml": robot.source_xml,
        "options": robot.options,
        "end_effector": robot.end_effector_frame,
    }


def robot_from_description(
    d: Mapping[str, object], *, robot: str = "plant", path: str | os.PathLike[str] | None = None
) -> FlexibleRobot:
    """Rebuild the robot saved by :func:`describe_robot`: from its URDF text, or, when the text
    was not saved, from its URDF file with the saved load options.

    Args:
        d: the description (``metadata["plant"]`` or ``metadata["nominal"]``).
        robot: which robot it is (``"plant"`` or ``"nominal"``), for the messages.
        path: the result file it was read from (None: a result in memory), for the messages.

    Raises:
        RobotModelError: the robot cannot be rebuilt (bad URDF or options), or neither its URDF
            text nor its URDF file is available.
    """
    from ..exceptions import MicromacroError
    from ..model.robot import FlexibleRobot, load_robot
    from ..model.urdf import parse_urdf

    where = str(path) if path is not None else "the result"
    urdf = d.get("urdf")
    end_effector = d.get("end_effector")
    try:
        if not (isinstance(urdf, str | None) and isinstance(end_effector, str | None)):
            raise TypeError(f"its urdf and end_effector must be names, got {urdf!r} and {end_effector!r}")
        saved = d.get("options", {}) or {}
        if not isinstance(saved, Mapping):
            raise TypeError(f"its load options must be a table, got {saved!r}")
        options: dict[str, Any] = dict(saved)  # Any: the load options as saved (TypeError for an unknown one)
        if d.get("urdf_xml"):
            tree = parse_urdf(str(d["urdf_xml"]))
            return FlexibleRobot(tree, path=urdf, end_effector=end_effector, **options)
        if urdf and FilePath(str(urdf)).is_file():
            return load_robot(str(urdf), end_effector=end_effector, **options)
    except (MicromacroError, TypeError) as e:  # TypeError: unexpected load options
        raise RobotModelError(
            f"the {robot} robot of {where} cannot be rebuilt: {e}",
            path=None if path is None else str(path),
            robot=robot,
        ) from None
    raise RobotModelError(
        f"the {robot} robot model of {where} cannot be found: no URDF text saved and "
        f"the URDF file {urdf!r} does not exist",
        path=None if path is None else str(path),
        robot=robot,
    )


# ------------------------------------------------------------------------------ the path
def describe_path(path: Path) -> dict[str, object]:
    """The path's type and its fields (the dataclass fields of ArcPath, LinePath)."""
    if dataclasses.is_dataclass(path):
        return {"type": type(path).__name__, **dataclasses.asdict(path)}
    return {"type": type(path).__name__}


def path_from_description(d: object) -> Path:
    """The path saved by :func:`describe_path` (ArcPath or LinePath); :class:`ResultFileError`
    when it cannot be rebuilt."""
    from ..control import paths

    if not isinstance(d, Mapping):
        raise ResultFileError(f"cannot rebuild a path from {d!r} (a table of its type and parameters)")
    fields = dict(d)
    kind = fields.pop("type", None)
    cls = {"ArcPath": paths.ArcPath, "LinePath": paths.LinePath}.get(str(kind))
    if cls is None:
        raise ResultFileError(f"cannot rebuild a path of type {kind!r} (known: ArcPath, LinePath)")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    try:
        return cls(**values)
    except TypeError as e:
        raise ResultFileError(f"cannot rebuild the {kind}: {e}") from None


# ------------------------------------------------------------------------------ the controller
def controller_from_metadata(
    metadata: Mapping[str, object], *, path: str | os.PathLike[str] | None = None
) -> ConstraintController:
    """The controller of the run, rebuilt from the saved nominal robot, path and controller
    settings (it solves the same rigid reference as the run's controller did). ``path`` is the
    result file, for the messages. Raises :class:`ResultFileError` when the metadata lacks them."""
    from ..control.controller import ConstraintController, ControllerConfig

    where = str(path) if path is not None else "the result"
    desc, settings, path_desc = metadata.get("nominal"), metadata.get("controller"), metadata.get("path")
    if not (isinstance(desc, dict) and isinstance(settings, dict) and isinstance(path_desc, dict)):
        raise ResultFileError(
            f"{where} lacks the nominal robot, controller or path needed to rebuild the controller",
            path=None if path is None else str(path),
        )
    nominal = robot_from_description(desc, robot="nominal", path=path)
    return ConstraintController(nominal, path_from_description(path_desc), ControllerConfig.from_dict(settings))
