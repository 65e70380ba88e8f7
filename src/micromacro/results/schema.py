"""What a result file records of the robots and the path, and how they are rebuilt from it: one
schema that the simulator writes and the viewer reads (without importing the simulator)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from ..exceptions import MicromacroError

if TYPE_CHECKING:
    from ..control.paths import Path
    from ..model.robot import FlexibleRobot


def describe_robot(robot: FlexibleRobot) -> dict[str, object]:
    """What rebuilds ``robot``: its URDF (path and full text) and load options."""
    return {
        "urdf": robot.source_path,
        "urdf_xml": robot.source_xml,
        "options": robot.options,
        "end_effector": robot.end_effector_frame,
    }


def describe_path(path: Path) -> dict[str, object]:
    if dataclasses.is_dataclass(path):
        return {"type": type(path).__name__, **dataclasses.asdict(path)}  # type: ignore[call-overload]
    return {"type": type(path).__name__}


def robot_from_description(d: dict[str, object]) -> FlexibleRobot:
    """Rebuild the robot saved by :func:`describe_robot`."""
    from ..model.robot import FlexibleRobot
    from ..model.urdf import parse_urdf

    try:
        tree = parse_urdf(str(d["urdf_xml"]))
        opts = dict(d.get("options", {}))  # type: ignore[call-overload]
        return FlexibleRobot(tree, path=d.get("urdf"), end_effector=d.get("end_effector"), **opts)  # type: ignore[arg-type]
    except KeyError as e:
        raise MicromacroError(f"the result's robot description lacks {e}") from None
