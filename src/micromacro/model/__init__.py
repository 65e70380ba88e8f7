"""The robot model: URDF ``<flexible>`` descriptions, assumed modes, the expansion into rigid
segments, parameter edits, the assumed-mode robot on Pinocchio, example-robot-data arms."""

from .robot import FlexibleRobot, load_robot
from .urdf import FlexibleLink, flexify

__all__ = ["FlexibleLink", "FlexibleRobot", "flexify", "load_robot"]
