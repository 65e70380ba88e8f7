"""The robot model: URDF ``<flexible>`` descriptions, assumed modes, URDF geometry, the expansion
into rigid segments, parameter edits, the immutable assumed-mode robot on Pinocchio and its
mutable workspaces, example-robot-data arms."""

from .robot import FlexibleRobot, load_robot
from .urdf import FlexibleLink, flexify
from .workspace import Workspace

__all__ = ["FlexibleLink", "FlexibleRobot", "Workspace", "flexify", "load_robot"]
