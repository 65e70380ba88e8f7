"""The closed loop and its integration: constants and right-hand side (``loop``), the compiled
kernels, the rest state (``equilibrium``) and ``simulate`` (``integrate``)."""

from .equilibrium import closed_loop_equilibrium
from .integrate import initial_state, simulate
from .loop import ClosedLoop, loop_constants

__all__ = ["ClosedLoop", "closed_loop_equilibrium", "initial_state", "loop_constants", "simulate"]
