"""Results: the result object and its files, the schema of what a result records of the robots
and the path, and the figures."""

from .result import SimulationResult

__all__ = ["SimulationResult"]
