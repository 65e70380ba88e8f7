"""Results: the result object (``result``), the result file format (``schema``: the arrays, the
metadata, how the robots, the path and the controller are described and rebuilt), the run status
(``status``) and the figures (``plots``)."""

from .result import SimulationResult
from .status import Status

__all__ = ["SimulationResult", "Status"]
